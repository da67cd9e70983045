"""The deploy validator's smoke run (`python deploy/validate.py --smoke`):
the built binary started with the deploy configs (see validate.py's
docstring)."""

from __future__ import annotations

from validate_common import *  # noqa: F403 (the report, paths and modules)

# --------------------------------------------------------------------------
# Smoke test with the real binary


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http_get(port: int, path: str, timeout: float = 2.0) -> tuple[int, str]:
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}",
                                 headers={"Authorization": f"Bearer {STANDIN_ADMIN_TOKEN}"})
    with urllib.request.urlopen(req, timeout=timeout) as r:
        return r.status, r.read().decode()


def wait_ready(proc, port: int, name: str, seconds: float = 90) -> bool:
    end = time.time() + seconds
    while time.time() < end:
        if proc.poll() is not None:
            fail(f"smoke {name}: exited {proc.returncode} before ready:\n{proc.stderr.read()[-2000:]}")
            return False
        try:
            status, body = http_get(port, "/readyz")
            if status == 200 and '"ready":true' in body.replace(" ", ""):
                return True
        except OSError:
            pass
        time.sleep(0.3)
    fail(f"smoke {name}: not ready in {seconds}s")
    return False


def robot_pose_pb(stamp_ns: int) -> bytes:
    """unrealnet.v1.RobotPose{stamp_ns, map_from_sensor: Pose{qw: 1}} (hand-encoded)."""
    def varint(n: int) -> bytes:
        out = b""
        while True:
            b, n = n & 0x7F, n >> 7
            out += bytes([b | (0x80 if n else 0)])
            if not n:
                return out
    pose = b"\x39" + struct.pack("<d", 1.0)  # field 7 (qw), fixed64
    return b"\x10" + varint(stamp_ns) + b"\x1a" + bytes([len(pose)]) + pose


def smoke(fleet_exprs: list[str] | None = None) -> None:
    zenoh = import_zenoh()
    if zenoh is None:
        fail("smoke: the `zenoh` Python module is needed (use /work/main/.venv/bin/python)")
        return
    binary = ROOT / "target/release/unrealnet"
    lib = os.environ.get("UNREALNET_ORT_LIB") or str(ROOT / f"vendor/onnxruntime/libonnxruntime.so.{setup_ort_version()}")
    if not binary.exists() or not Path(lib).exists():
        fail(f"smoke: needs {binary} (cargo build --release) and {lib} (bash scripts/setup.sh)")
        return
    # The exec form is a JSON array, as Docker reads it.
    health = json.loads(re.search(r"HEALTHCHECK .*?CMD (\[.*?\])\n", (DEPLOY / "Dockerfile").read_text(), re.S).group(1))
    if health[:2] != ["bash", "-c"]:
        fail(f"smoke: HEALTHCHECK is not bash -c: {health}")
        return
    health_cmd = health[2]

    # The router, from deploy/zenoh/router.json5 with a loopback port.
    zport = free_port()
    rconf = zenoh.Config.from_file(str(DEPLOY / "zenoh/router.json5"))
    rconf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{zport}"]')
    router = zenoh.open(rconf)

    def env_of(manifest: str, name: str) -> dict[str, str]:
        for d in load_yaml_all((K8S / manifest).read_text()):
            if d and d["kind"] == "Deployment" and d["metadata"]["name"] == name:
                return {e["name"]: e.get("value", "") for e in d["spec"]["template"]["spec"]["containers"][0]["env"]}
        raise KeyError(name)

    replicas = {}
    health_ports = {}
    procs = []
    try:
        for name, manifest in (("unrealnet-fleet-a", "fleet.yaml"), ("unrealnet-fleet-b", "fleet.yaml"), ("unrealnet", "deployment.yaml")):
            env = env_of(manifest, name)
            if fleet_exprs and name.startswith("unrealnet-fleet-"):
                env["UNREALNET_ZENOH_ROBOTS"] = fleet_exprs[0 if name.endswith("-a") else 1]
            hp, gp, healthp = free_port(), free_port(), free_port()
            env.update(standins)
            env["UNREALNET_TLS_ENABLED"] = "false"  # the smoke's clients are plaintext
            env.update({
                "UNREALNET_HTTP_ADDR": f"127.0.0.1:{hp}", "UNREALNET_GRPC_ADDR": f"127.0.0.1:{gp}",
                "UNREALNET_HEALTH_ADDR": f"127.0.0.1:{healthp}",
                "UNREALNET_ORT_LIB": lib, "UNREALNET_MODEL": str(ROOT / "models/unrealnet-v1.onnx"),
            })
            if env.get("UNREALNET_ZENOH_CONNECT"):
                env["UNREALNET_ZENOH_CONNECT"] = f"tcp/127.0.0.1:{zport}"  # the zenohd Service, here
            p = subprocess.Popen([str(binary), "serve", "--config", str(DEPLOY / "unrealnet.toml")],
                                 env={**os.environ, **env}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            procs.append(p)
            replicas[name] = (p, hp, gp)
            health_ports[name] = healthp
        for name, (p, hp, gp) in replicas.items():
            if not wait_ready(p, hp, name):
                return
        # HTTP and gRPC bind before the Zenoh session opens: a replica whose
        # Zenoh start fails answers /readyz briefly, then exits.
        time.sleep(2)
        for name, (p, hp, gp) in replicas.items():
            if p.poll() is not None:
                fail(f"smoke {name}: exited {p.returncode} after binding:\n{p.stderr.read()[-2000:]}")
                return
            ok(f"smoke {name}: /readyz ready with deploy/unrealnet.toml + its Deployment env, still running")
            r = subprocess.run(["bash", "-c", health_cmd.replace("/8081", f"/{health_ports[name]}")], capture_output=True, timeout=5)
            (ok if r.returncode == 0 else fail)(f"smoke {name}: the image's HEALTHCHECK command (rc {r.returncode})")
            try:
                import grpc

                ch = grpc.insecure_channel(f"127.0.0.1:{gp}")
                check = ch.unary_unary("/grpc.health.v1.Health/Check", request_serializer=lambda b: b, response_deserializer=lambda b: b)
                resp = check(b"", timeout=5)  # HealthCheckRequest{service: ""}
                (ok if resp == b"\x08\x01" else fail)(f"smoke {name}: grpc.health.v1 Check(\"\") -> {resp!r} (SERVING is b'\\x08\\x01')")
                ch.close()
            except ImportError:
                skip("smoke grpc health: the `grpc` Python module is not importable")
            except Exception as e:  # noqa: BLE001 (grpc.RpcError and friends)
                fail(f"smoke {name}: grpc.health.v1 Check failed: {str(e)[:300]}")

        # A robot of each fleet publishes a pose through the router.
        cconf = zenoh.Config.from_file(str(DEPLOY / "zenoh/client.json5"))
        cconf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{zport}"]')
        robot = zenoh.open(cconf)
        want = {"unrealnet-fleet-a": "fleet-a-01", "unrealnet-fleet-b": "fleet-b-01", "unrealnet": None}
        seen: dict[str, str] = {}
        end = time.time() + 20
        while time.time() < end:
            for rid in ("fleet-a-01", "fleet-b-01"):
                robot.put(f"unrealnet/robots/{rid}/pose", robot_pose_pb(time.time_ns()))
            time.sleep(0.5)
            seen = {n: http_get(hp, "/v1/robots")[1] for n, (_, hp, _) in replicas.items()}
            if all(want[n] in seen[n] for n in want if want[n]):
                break
        robot.close()
        for n, rid in want.items():
            others = [r for r in ("fleet-a-01", "fleet-b-01") if r != rid]
            if rid and rid not in seen.get(n, ""):
                fail(f"smoke {n}: did not receive {rid}'s pose through the router: {seen.get(n)}")
            elif any(o in seen.get(n, "") for o in others):
                fail(f"smoke {n}: received a robot outside its expression: {seen.get(n)}")
            else:
                ok(f"smoke {n}: serves {rid or 'no robot (Zenoh off)'} only")

        for name, (p, hp, _) in replicas.items():
            p.send_signal(signal.SIGINT)
            try:
                rc = p.wait(timeout=20)
                (ok if rc == 0 else fail)(f"smoke {name}: SIGINT (the image's STOPSIGNAL) -> exit {rc}")
            except subprocess.TimeoutExpired:
                fail(f"smoke {name}: still running 20 s after SIGINT")
            r = subprocess.run(["bash", "-c", health_cmd.replace("/8081", f"/{health_ports[name]}")], capture_output=True, timeout=5)
            if r.returncode == 0:
                fail(f"smoke {name}: the HEALTHCHECK command passes with the service stopped")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        router.close()
