#!/usr/bin/env python3
"""Checks the deployment files in deploy/ without a container engine or a
cluster.

    python deploy/validate.py             static checks (+ external tools found on PATH)
    python deploy/validate.py --smoke     also run the built binary with these configs

Nothing here reads the Rust source: what the code accepts is asked of the
built binary (`unrealnet`, from $UNREALNET_BIN, else the newer of
target/debug/unrealnet and target/release/unrealnet, else built with
`cargo build --bin unrealnet`), and what the build reads comes from Cargo's
dep-info file next to it.

Static checks (need Python >= 3.11 and PyYAML or ruamel.yaml):
  * the TOML configs parse (tomllib) and every key is one of
    `unrealnet config defaults` (the default Config, every field) with the
    default's TOML type; deploy/unrealnet.toml, the documented example, sets
    every field; `unrealnet config check --config FILE` (the parsing and
    validation `serve` does) accepts each; and again with each Deployment's
    / compose service's UNREALNET_* overrides (`--env KEY=VALUE`); every
    UNREALNET_* variable a deploy file sets is one `unrealnet config env`
    lists or one of NON_CONFIG_ENV (read outside the config);
  * every `unrealnet` invocation (Dockerfile CMD, compose commands, k8s
    args, systemd ExecStart) names a subcommand and flags that
    `unrealnet <cmd> --help` lists;
  * the copies inside the Kubernetes ConfigMaps equal deploy/unrealnet.toml,
    crates/unrealnet-core/profiles/*.toml and deploy/zenoh/router.json5;
  * every Kubernetes object has its required fields; selectors match pod
    labels; probes, Services and volume mounts refer to ports, volumes and
    ConfigMap keys that exist; the HPA targets a Deployment that exists and
    not a fleet group; fleet groups are single-replica, Recreate, with
    pairwise disjoint robot expressions;
  * docker-compose.yml refers to files that exist;
  * secrets: `config check` runs with stand-ins for the secret files
    (a tokens file, and a self-signed certificate made with openssl when it
    is on PATH; without it TLS is checked off) passed as
    UNREALNET_AUTH_TOKENS_FILE / UNREALNET_TLS_CERT_FILE / _KEY_FILE; the
    real paths the configs name (auth.tokens_file, tls.*_file) must lie in a
    Secret volume mount of every unrealnet Deployment, in a compose volume
    of the unrealnet service that git ignores, and, for the robot profile, in
    the systemd unit's credentials directory with a LoadCredential= of the
    same name; with TLS on, the Deployments probe over HTTPS (the kubelet's
    gRPC probe has no TLS), else over gRPC;
  * the Dockerfile's ORT_VERSION equals scripts/setup.sh's (the Rust pin in
    src/model/runtime.rs is not read: setup.sh is the one the project keeps
    in step with it), and every UNREALNET_ORT_LIB names that version's
    library; Dockerfile.dockerignore admits its COPY sources, the workspace
    members' manifests, the declared benches and every file the last build
    read (Cargo's dep-info target/<profile>/unrealnet.d: sources,
    include_str!/include_bytes! targets, build-script inputs such as the
    protos; skipped when there is no build);
  * the Zenoh json5 files load in Zenoh's own config parser (when the
    `zenoh` Python module is importable).
External tools, each run when on PATH (else reported as skipped):
  kubernetes-validate --strict, check-jsonschema (compose-spec), hadolint,
  systemd-analyze verify, docker-compose / docker compose config,
  kubectl kustomize.
--smoke (needs target/release/unrealnet, the ONNX Runtime library, and the
`zenoh` Python module; `grpc` optional): a zenohd-equivalent router from
deploy/zenoh/router.json5 on loopback, two fleet replicas (fleet-a-*,
fleet-b-*) in client mode with deploy/unrealnet.toml and the fleet
Deployments' environment, one Zenoh-off API replica; checks /readyz, the
image's HEALTHCHECK command, grpc.health.v1, that a pose published for
fleet-a-01 / fleet-b-01 reaches only the matching replica, and that SIGINT
stops each replica cleanly. Loopback addresses only. Auth stays on (a
stand-in tokens file with an admin token, sent to /v1/robots); TLS is
turned off (UNREALNET_TLS_ENABLED=false): the smoke's clients speak
plaintext, TLS is tested by tests/it/tls.rs.
"""

from __future__ import annotations

from validate_common import *  # noqa: F403 (the report, paths and modules)
from validate_smoke import smoke

# --------------------------------------------------------------------------
# The code's own answers: the built binary and Cargo's dep-info


def find_binary(build: bool) -> Path | None:
    """$UNREALNET_BIN, else the newer of target/{debug,release}/unrealnet,
    else `cargo build --bin unrealnet` (when `build` and cargo is on PATH)."""
    if os.environ.get("UNREALNET_BIN"):
        p = Path(os.environ["UNREALNET_BIN"])
        if p.is_file():
            return p
        fail(f"UNREALNET_BIN={p} is not a file")
        return None
    have = [p for p in (ROOT / "target/debug/unrealnet", ROOT / "target/release/unrealnet") if p.is_file()]
    if have:
        return max(have, key=lambda p: p.stat().st_mtime)
    if not build or not shutil.which("cargo"):
        return None
    print("...  no unrealnet binary: cargo build --bin unrealnet (a first build takes minutes)", flush=True)
    env = {"CARGO_PROFILE_DEV_DEBUG": "line-tables-only", "CARGO_INCREMENTAL": "0", **os.environ}
    r = subprocess.run(["cargo", "build", "--bin", "unrealnet"], cwd=ROOT, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        fail(f"cargo build --bin unrealnet exited {r.returncode}:\n{r.stderr[-2000:]}")
        return None
    p = ROOT / "target/debug/unrealnet"
    return p if p.is_file() else None


def read_dep_info(path: Path) -> set[str]:
    """The inputs a Cargo dep-info file (Makefile syntax, `out: in in ...`)
    lists, as paths relative to the repository; generated files under
    target/ and files outside the repository (the registry) left out."""
    text = path.read_text().replace("\\\n", " ")
    out = set()
    for line in text.splitlines():
        if line.startswith("#") or ":" not in line:
            continue
        # `out: deps`; a Windows drive letter or a path with ':' is not expected here.
        _, _, deps = line.partition(": ")
        for dep in re.split(r"(?<!\\)\s+", deps.strip()):
            if not dep:
                continue
            p = Path(dep.replace("\\ ", " "))
            p = p if p.is_absolute() else ROOT / p
            try:
                r = p.resolve().relative_to(ROOT)
            except ValueError:
                continue
            if r.parts and r.parts[0] != "target":
                out.add(str(r))
    return out


def dep_info_for(exe: Path | None) -> Path | None:
    """The dep-info file of `exe` (Cargo writes target/<profile>/unrealnet.d
    next to the binary), else the newest of target/{debug,release}/unrealnet.d."""
    if exe is not None:
        d = exe.with_name(exe.name + ".d")
        if d.is_file():
            return d
    have = [p for p in (ROOT / "target/debug/unrealnet.d", ROOT / "target/release/unrealnet.d") if p.is_file()]
    return max(have, key=lambda p: p.stat().st_mtime) if have else None


class Code:
    """`unrealnet config defaults|env|check` and `unrealnet <cmd> --help`."""

    def __init__(self, exe: Path):
        self.exe = exe
        # The answers must not depend on this process's environment.
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("UNREALNET_")}
        self._help: dict[str, set[str] | None] = {}

    def run(self, *args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(self.exe), *args], cwd=ROOT, env=self.env, capture_output=True, text=True, timeout=60)

    def answer(self, *args: str) -> str:
        r = self.run(*args)
        if r.returncode != 0:
            raise SystemExit(f"`unrealnet {' '.join(args)}` exited {r.returncode}: {r.stderr.strip()[-2000:]}")
        return r.stdout

    def defaults(self) -> dict:
        """The default Config, every section and key: the schema."""
        return tomllib.loads(self.answer("config", "defaults"))

    def env_vars(self) -> set[str]:
        return {ln.strip() for ln in self.answer("config", "env").splitlines() if ln.strip()}

    def check(self, path: Path, env: dict[str, str] | None = None) -> tuple[bool, str]:
        """`unrealnet config check`: (accepted, the binary's message), with
        the secret files replaced by stand-ins (make_standins)."""
        args = ["config", "check", "--config", str(path)]
        env = dict(env or {})
        env.update(standins)
        for k, v in env.items():
            args += ["--env", f"{k}={v}"]
        r = self.run(*args)
        msg = (r.stdout + r.stderr).strip()
        if r.returncode == 0 and r.stdout.strip() == f"ok: {path}":
            return True, msg
        return False, msg or f"exit status {r.returncode}"

    def flags(self, cmd: str) -> set[str] | None:
        """The long flags `unrealnet CMD --help` lists; None: no such subcommand."""
        if cmd not in self._help:
            r = self.run(cmd, "--help")
            self._help[cmd] = (set(re.findall(r"^\s*(?:-\w,\s*)?(--[\w-]+)", r.stdout, re.M))
                               if r.returncode == 0 else None)
        return self._help[cmd]


def make_standins(tmp: Path) -> None:
    """Stand-in secrets in `tmp`: a tokens file (one admin token) and, with
    openssl on PATH, a self-signed certificate and key; without openssl,
    TLS is checked off (and said so)."""
    import hashlib

    tokens = tmp / "tokens.toml"
    digest = hashlib.sha256(STANDIN_ADMIN_TOKEN.encode()).hexdigest()
    tokens.write_text(f'[[tokens]]\nname = "validate-admin"\nsha256 = "{digest}"\nrole = "admin"\n')
    standins["UNREALNET_AUTH_TOKENS_FILE"] = str(tokens)
    # the profiles' Zenoh listener login (/etc/unrealnet/zenoh-listener.json5,
    # from deploy/zenoh/listener-login.json5) with a stand-in dictionary
    login = (DEPLOY / "zenoh/listener-login.json5").read_text()
    dictionary = tmp / "zenoh-credentials.txt"
    dictionary.write_text("robot:validate-py-stand-in\n")
    login = login.replace('"/run/secrets/unrealnet/zenoh-credentials.txt"', json.dumps(str(dictionary)))
    (tmp / "zenoh-listener.json5").write_text(login)
    standins["UNREALNET_ZENOH_CONFIG_FILE"] = str(tmp / "zenoh-listener.json5")
    crt, key = tmp / "tls.crt", tmp / "tls.key"
    if shutil.which("openssl"):
        r = subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                            "-nodes", "-days", "1", "-subj", "/CN=localhost", "-keyout", str(key), "-out", str(crt)],
                           capture_output=True, text=True)
        if r.returncode == 0:
            standins["UNREALNET_TLS_CERT_FILE"], standins["UNREALNET_TLS_KEY_FILE"] = str(crt), str(key)
            return
        warn(f"openssl req failed ({r.stderr.strip()[-300:]}): TLS sections checked with tls.enabled = false")
    else:
        skip("TLS files: openssl not on PATH, TLS sections checked with tls.enabled = false")
    standins["UNREALNET_TLS_ENABLED"] = "false"


def secret_paths(cfg: dict, env: dict[str, str]) -> dict[str, str]:
    """The secret files a config (with `env`'s overrides) reads:
    {field: path} of auth.tokens_file and tls.cert_file / key_file /
    client_ca_file, for the sections that are enabled."""
    def on(section: str, var: str) -> bool:
        v = env.get(var)
        return v == "true" if v is not None else bool(cfg.get(section, {}).get("enabled", False))
    out = {}
    if on("auth", "UNREALNET_AUTH_ENABLED"):
        out["auth.tokens_file"] = env.get("UNREALNET_AUTH_TOKENS_FILE", cfg.get("auth", {}).get("tokens_file", ""))
    if on("tls", "UNREALNET_TLS_ENABLED"):
        for f in ("cert_file", "key_file", "client_ca_file"):
            out[f"tls.{f}"] = env.get(f"UNREALNET_TLS_{f.upper()}", cfg.get("tls", {}).get(f, ""))
    return {k: v for k, v in out.items() if v}


def tls_on(cfg: dict, env: dict[str, str]) -> bool:
    v = env.get("UNREALNET_TLS_ENABLED")
    return v == "true" if v is not None else bool(cfg.get("tls", {}).get("enabled", False))


def under(path: str, mount: str) -> bool:
    return path == mount or path.startswith(mount.rstrip("/") + "/")


def check_freshness(exe: Path, dep_info: Path | None) -> None:
    """The binary's answers are those of the sources it was built from: warn
    when a file its build read changed since."""
    if dep_info is None:
        return
    t = exe.stat().st_mtime
    newer = sorted(p for p in read_dep_info(dep_info) if (ROOT / p).exists() and (ROOT / p).stat().st_mtime > t)
    if newer:
        shown = ", ".join(newer[:5]) + (f" and {len(newer) - 5} more" if len(newer) > 5 else "")
        warn(f"{rel(exe)} is older than {shown}: its answers may be stale (cargo build --bin unrealnet)")


# --------------------------------------------------------------------------
# Service configs


def toml_type(v) -> str:
    for ty, name in ((bool, "boolean"), (int, "integer"), (float, "float"), (str, "string"),
                     (list, "array"), (dict, "table")):
        if isinstance(v, ty):
            return name
    return type(v).__name__


def type_ok(value, default) -> bool:
    want, got = toml_type(default), toml_type(value)
    if want == "float":
        return got in ("float", "integer")  # serde reads a TOML integer into an f64
    if want == "array":
        if got != "array":
            return False
        elem = {toml_type(x) for x in default}
        return not elem or all(toml_type(x) in elem for x in value)
    return want == got


def check_keys(name: str, cfg: dict, schema: dict) -> None:
    """Sections, keys and TOML types against `unrealnet config defaults`
    (all problems at once; `config check` stops at the first)."""
    for section, body in cfg.items():
        if section not in schema:
            fail(f"{name}: unknown section [{section}] (`unrealnet config defaults` has {sorted(schema)})")
            continue
        if not isinstance(body, dict):
            fail(f"{name}: [{section}] is not a table")
            continue
        if section == "robots":
            # [robots.NAME]: a robot id, then [robot_defaults]' optional keys
            for robot, setup in body.items():
                if not isinstance(setup, dict):
                    fail(f"{name}: [robots.{robot}] is not a table")
                    continue
                for key, value in setup.items():
                    want = OPTIONAL_KEYS.get(("robot_defaults", key))
                    if want is None:
                        fail(f"{name}: unknown key robots.{robot}.{key}")
                    elif not type_ok(value, want):
                        fail(f"{name}: robots.{robot}.{key} = {value!r} is not a TOML {toml_type(want)}")
            continue
        for key, value in body.items():
            if key not in schema[section] and (section, key) in OPTIONAL_KEYS:
                if not type_ok(value, OPTIONAL_KEYS[(section, key)]):
                    fail(f"{name}: {section}.{key} = {value!r} is not a TOML {toml_type(OPTIONAL_KEYS[(section, key)])}")
            elif key not in schema[section]:
                fail(f"{name}: unknown key {section}.{key}")
            elif not type_ok(value, schema[section][key]):
                d = schema[section][key]
                fail(f"{name}: {section}.{key} = {value!r} is of TOML type {toml_type(value)}, "
                     f"the default {d!r} of type {toml_type(d)}")
    if name == "deploy/unrealnet.toml":
        for section, fields in schema.items():
            missing = set(fields) - set(cfg.get(section, {}))
            if missing:
                fail(f"{name}: the documented example lacks {section}.{sorted(missing)}")


def check_tomls(code: Code | None, schema: dict | None, extra: list[Path]) -> set[str]:
    """The configs that parse (as given: repository-relative or not)."""
    out = set()
    for path in [ROOT / "deploy/unrealnet.toml", ROOT / "deploy/unrealnet-robot.toml", *extra]:
        name = rel(path)
        try:
            cfg = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            fail(f"{name}: {e}")
            continue
        out.add(name)
        if code is None:
            continue
        n = len(failures)
        check_keys(name, cfg, schema)
        good, msg = code.check(path)
        if not good:
            fail(f"{name}: unrealnet config check: {msg}")
        if len(failures) == n:
            ok(f"{name}: {sum(len(v) for v in cfg.values())} keys of `unrealnet config defaults`, "
               f"types match; `unrealnet config check` accepts it")
    if code is None:
        skip("TOML configs against the code: no unrealnet binary (set UNREALNET_BIN or cargo build --bin unrealnet)")
    return out


def check_env_overrides(code: Code | None, name: str, env: dict[str, str], base: str, known_env: set[str] | None) -> None:
    """`unrealnet config check --config BASE --env K=V...` with the object's
    UNREALNET_* variables (those the config reads; NON_CONFIG_ENV by name)."""
    if code is None or known_env is None:
        return  # reported once by check_tomls
    ours = {k: v for k, v in env.items() if k.startswith("UNREALNET_")}
    unknown = sorted(k for k in ours if k not in known_env | NON_CONFIG_ENV)
    if unknown:
        fail(f"{name}: environment variables the code does not read: {unknown} "
             f"(`unrealnet config env` lists {sorted(known_env)}; NON_CONFIG_ENV {sorted(NON_CONFIG_ENV)})")
    overrides = {k: v for k, v in ours.items() if k in known_env}
    good, msg = code.check(ROOT / base, overrides)
    if not good:
        fail(f"{name}: unrealnet config check --config {base} with its environment: {msg}")
    elif not unknown:
        desc = " ".join(f"{k.removeprefix('UNREALNET_')}={v!r}" for k, v in overrides.items()) or "none"
        ok(f"{name}: `unrealnet config check` accepts {base} with its overrides ({desc})")


def check_invocation(code: Code | None, where: str, argv: list[str]) -> None:
    """`unrealnet ARGV...`: the subcommand and its long flags exist."""
    if code is None:
        skip(f"{where}: `unrealnet {' '.join(argv)}` not checked (no unrealnet binary)")
        return
    if not argv:
        return
    flags = code.flags(argv[0])
    if flags is None:
        fail(f"{where}: runs `unrealnet {argv[0]}`, which `unrealnet --help` does not list")
        return
    bad = [a for a in argv[1:] if a.startswith("--") and a.split("=")[0] not in flags]
    if bad:
        fail(f"{where}: `unrealnet {' '.join(argv)}`: flags `unrealnet {argv[0]} --help` lacks: {bad} (has {sorted(flags)})")
    else:
        ok(f"{where}: `unrealnet {' '.join(argv)}`: flags listed by `unrealnet {argv[0]} --help`")


# --------------------------------------------------------------------------
# Kubernetes


REQUIRED = {
    "Namespace": [],
    "ConfigMap": ["data"],
    "Secret": [],
    "Deployment": ["spec.selector.matchLabels", "spec.template.metadata.labels", "spec.template.spec.containers"],
    "Service": ["spec.ports", "spec.selector"],
    "HorizontalPodAutoscaler": ["spec.scaleTargetRef", "spec.maxReplicas", "spec.metrics"],
    "PersistentVolumeClaim": ["spec.accessModes", "spec.resources.requests.storage"],
}

# Bytes of one world tile file (the tile and its checksummed envelope) and
# of one robot's window checkpoint at the default grid, upper bounds.
TILE_FILE_BYTES = 83_200
CHECKPOINT_BYTES = 2 << 20


def quantity_bytes(q: str) -> float:
    """A Kubernetes storage quantity (`24Gi`, `500M`, `1e9`) in bytes."""
    units = {"Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "Ti": 2**40, "k": 1e3, "M": 1e6, "G": 1e9, "T": 1e12}
    for u, f in sorted(units.items(), key=lambda kv: -len(kv[0])):
        if q.endswith(u):
            return float(q[: -len(u)]) * f
    return float(q)


def dig(obj, dotted: str):
    for part in dotted.split("."):
        if not isinstance(obj, dict) or part not in obj:
            return None
        obj = obj[part]
    return obj


def check_fleet_state(name: str, volumes: dict, by_kind: dict, cfg: dict) -> None:
    """A fleet group's `state` volume is a ReadWriteOnce claim big enough
    for every robot's tile files and checkpoint (an emptyDir with a size
    limit would get the pod evicted as the tiles grow, and loses the maps
    with the pod)."""
    claim = dig(volumes.get("state") or {}, "persistentVolumeClaim.claimName")
    if claim is None:
        fail(f"Deployment/{name}: a fleet group's `state` volume is not a PersistentVolumeClaim")
        return
    pvc = by_kind.get("PersistentVolumeClaim", {}).get(claim)
    if pvc is None:
        fail(f"Deployment/{name}: claim {claim} is not defined")
        return
    if "ReadWriteOnce" not in (dig(pvc, "spec.accessModes") or []):
        fail(f"PersistentVolumeClaim/{claim}: not ReadWriteOnce")
    robots = dig(cfg, "limits.max_robots") or 64
    # the spilled files, plus the tiles held in memory that checkpoints write
    files = (dig(cfg, "fusion.tile_files_per_robot") or 4096) + (dig(cfg, "fusion.tiles_in_memory") or 128)
    need = robots * (files * TILE_FILE_BYTES + CHECKPOINT_BYTES)
    have = quantity_bytes(str(dig(pvc, "spec.resources.requests.storage")))
    if have < need:
        fail(f"PersistentVolumeClaim/{claim}: {have / 2**30:.1f} GiB, under the {need / 2**30:.1f} GiB "
             f"that limits.max_robots = {robots} robots with {files} tile files each (tile_files_per_robot + "
             "tiles_in_memory) can write")
    else:
        ok(f"PersistentVolumeClaim/{claim}: {have / 2**30:.1f} GiB covers {robots} robots' tiles and checkpoints ({need / 2**30:.1f} GiB)")


def load_k8s() -> list[tuple[str, dict]]:
    docs = []
    for f in sorted(K8S.glob("*.yaml")):
        if f.name == "kustomization.yaml":
            continue
        try:
            for d in load_yaml_all(f.read_text()):
                if d:
                    docs.append((f.name, d))
        except YAMLError as e:
            fail(f"k8s/{f.name}: {e}")
    return docs


def check_k8s(docs, code: Code | None, tomls: set[str], known_env: set[str] | None) -> None:
    by_kind: dict[str, dict[str, dict]] = {}
    for fname, d in docs:
        kind, name = d.get("kind"), dig(d, "metadata.name")
        where = f"k8s/{fname} {kind}/{name}"
        if not d.get("apiVersion") or not kind or not name:
            fail(f"k8s/{fname}: an object lacks apiVersion, kind or metadata.name")
            continue
        if kind not in REQUIRED:
            fail(f"{where}: validate.py does not know kind {kind}")
            continue
        if kind != "Namespace" and dig(d, "metadata.namespace") != "unrealnet":
            fail(f"{where}: not in namespace unrealnet")
        for req in REQUIRED[kind]:
            if dig(d, req) in (None, [], {}):
                fail(f"{where}: lacks {req}")
        if name in by_kind.setdefault(kind, {}):
            fail(f"{where}: defined twice")
        by_kind[kind][name] = d

    cms = by_kind.get("ConfigMap", {})
    # the copies
    copies = [
        ("unrealnet-config", "unrealnet.toml", ROOT / "deploy/unrealnet.toml"),
        ("unrealnet-profiles", "spot.toml", ROOT / "crates/unrealnet-core/profiles/spot.toml"),
        ("unrealnet-profiles", "aliengo.toml", ROOT / "crates/unrealnet-core/profiles/aliengo.toml"),
        ("zenohd-config", "router.json5", DEPLOY / "zenoh/router.json5"),
    ]
    for cm, key, src in copies:
        have = (dig(cms.get(cm, {}), "data") or {}).get(key)
        if have is None:
            fail(f"ConfigMap {cm} lacks {key}")
        elif have != src.read_text():
            fail(f"ConfigMap {cm} key {key} differs from {src.relative_to(ROOT)}")
        else:
            ok(f"ConfigMap {cm}/{key} is a verbatim copy of {src.relative_to(ROOT)}")
    profiles_dir = sorted(p.name for p in (ROOT / "crates/unrealnet-core/profiles").glob("*.toml"))
    if sorted(dig(cms.get("unrealnet-profiles", {}), "data") or {}) != profiles_dir:
        fail(f"ConfigMap unrealnet-profiles does not hold exactly crates/unrealnet-core/profiles/{profiles_dir}")

    deps = by_kind.get("Deployment", {})
    base = "deploy/unrealnet.toml" if "deploy/unrealnet.toml" in tomls else None
    fleet_exprs: dict[str, str] = {}
    for name, d in deps.items():
        spec = d["spec"]
        sel = spec["selector"]["matchLabels"]
        labels = spec["template"]["metadata"]["labels"]
        if any(labels.get(k) != v for k, v in sel.items()):
            fail(f"Deployment/{name}: selector {sel} does not match the pod labels {labels}")
        pod = spec["template"]["spec"]
        volumes = {v["name"]: v for v in pod.get("volumes", [])}
        for c in pod["containers"]:
            where = f"Deployment/{name} container {c.get('name')}"
            if not c.get("image"):
                fail(f"{where}: no image")
            ports = {p.get("name"): p["containerPort"] for p in c.get("ports", [])}
            for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
                pr = c.get(probe)
                if not pr:
                    if probe != "startupProbe" or name.startswith("unrealnet"):
                        fail(f"{where}: no {probe}")
                    continue
                for mech in ("httpGet", "tcpSocket", "grpc"):
                    if mech in pr:
                        port = pr[mech]["port"]
                        if port not in ports and port not in ports.values():
                            fail(f"{where}: {probe} port {port} is not a container port")
            if name.startswith("unrealnet"):
                if dig(c, "securityContext.readOnlyRootFilesystem") is not True:
                    fail(f"{where}: root file system not read-only")
                if pod.get("securityContext", {}).get("runAsNonRoot") is not True:
                    fail(f"{where}: runAsNonRoot is not set")
                env_here = {e["name"]: e.get("value", "") for e in c.get("env", [])}
                base_cfg = tomllib.loads((ROOT / base).read_text()) if base else {}
                health = env_here.get("UNREALNET_HEALTH_ADDR", dig(base_cfg, "server.health_addr") or "")
                if health:
                    # the health listener: plain HTTP, its own limits
                    hport = int(health.rsplit(":", 1)[1])
                    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
                        pport = dig(c, f"{probe}.httpGet.port")
                        if ports.get(pport, pport) != hport or dig(c, f"{probe}.httpGet.scheme") not in (None, "HTTP"):
                            fail(f"{where}: server.health_addr is {health} but {probe} is not an HTTP httpGet on port {hport}")
                elif tls_on(base_cfg, env_here):
                    # the kubelet's gRPC probe speaks plaintext only
                    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
                        if dig(c, f"{probe}.httpGet.scheme") != "HTTPS":
                            fail(f"{where}: TLS is on but {probe} is not an HTTPS httpGet")
                elif "grpc" not in (c.get("readinessProbe") or {}) or "grpc" not in (c.get("livenessProbe") or {}):
                    fail(f"{where}: readiness/liveness are not gRPC probes")
                if dig(c, "startupProbe.httpGet.path") != "/readyz":
                    fail(f"{where}: startupProbe is not GET /readyz")
                # the secret files the config reads are in Secret volumes
                secret_mounts = []
                for m in c.get("volumeMounts", []):
                    v = volumes.get(m["name"]) or {}
                    if "secret" in v or any("secret" in src for src in dig(v, "projected.sources") or []):
                        secret_mounts.append(m["mountPath"])
                for field, path in secret_paths(base_cfg, env_here).items():
                    if not any(under(path, mp) for mp in secret_mounts):
                        fail(f"{where}: {field} = {path} is not in a Secret volume mount ({secret_mounts})")
                lim = dig(c, "resources.limits") or {}
                if not lim.get("cpu") or not lim.get("memory"):
                    fail(f"{where}: no CPU/memory limits")
                env = {e["name"]: e.get("value", "") for e in c.get("env", [])}
                if base:
                    check_env_overrides(code, f"Deployment/{name}", env, base, known_env)
                check_invocation(code, f"Deployment/{name}", [*c.get("command", [])[1:], *c.get("args", [])])
                if dig(d, "spec.template.metadata.labels")["app.kubernetes.io/component"] == "fleet":
                    fleet_exprs[name] = env.get("UNREALNET_ZENOH_ROBOTS", "*")
                    if spec.get("replicas") != 1:
                        fail(f"Deployment/{name}: a fleet group must have replicas: 1")
                    if dig(spec, "strategy.type") != "Recreate":
                        fail(f"Deployment/{name}: a fleet group must use strategy Recreate")
                    if env.get("UNREALNET_ZENOH_CONNECT", "").split(":")[0] != "tcp/zenohd":
                        fail(f"Deployment/{name}: does not connect to the zenohd Service")
                    check_fleet_state(name, volumes, by_kind, base_cfg)
            for m in c.get("volumeMounts", []):
                v = volumes.get(m["name"])
                if v is None:
                    fail(f"{where}: mounts undefined volume {m['name']}")
                    continue
                srcs = [s["configMap"] for s in dig(v, "projected.sources") or [] if "configMap" in s]
                if "configMap" in v:
                    srcs.append(v["configMap"])
                for s in srcs:
                    cm = cms.get(s["name"])
                    if cm is None:
                        fail(f"{where}: volume {m['name']} uses missing ConfigMap {s['name']}")
                        continue
                    for item in s.get("items", []):
                        if item["key"] not in cm.get("data", {}):
                            fail(f"{where}: ConfigMap {s['name']} has no key {item['key']}")
        if f"Deployment/{name}" not in " ".join(failures):
            ok(f"Deployment/{name}: selector, probes, ports, mounts consistent")

    # fleet expressions pairwise disjoint
    names = sorted(fleet_exprs)
    if len(names) < 2:
        fail("fewer than two fleet groups")
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if expr_intersect(fleet_exprs[a], fleet_exprs[b]):
                fail(f"fleet groups {a} ({fleet_exprs[a]}) and {b} ({fleet_exprs[b]}) overlap: robots would be served twice")
    if len(names) >= 2:
        ok(f"fleet groups disjoint: {', '.join(f'{n}={fleet_exprs[n]}' for n in names)}")

    for name, s in by_kind.get("Service", {}).items():
        sel = s["spec"]["selector"]
        pods = [d for d in deps.values() if all(d["spec"]["template"]["metadata"]["labels"].get(k) == v for k, v in sel.items())]
        if not pods:
            fail(f"Service/{name}: selector {sel} matches no Deployment")
            continue
        for p in s["spec"]["ports"]:
            tp = p.get("targetPort", p["port"])
            for d in pods:
                cports = [cp for c in d["spec"]["template"]["spec"]["containers"] for cp in c.get("ports", [])]
                if tp not in [cp.get("name") for cp in cports] and tp not in [cp["containerPort"] for cp in cports]:
                    fail(f"Service/{name}: targetPort {tp} not in Deployment/{d['metadata']['name']}")
        ok(f"Service/{name}: selects {', '.join(d['metadata']['name'] for d in pods)}")

    for name, h in by_kind.get("HorizontalPodAutoscaler", {}).items():
        t = h["spec"]["scaleTargetRef"]
        target = deps.get(t["name"])
        if t.get("kind") != "Deployment" or target is None:
            fail(f"HPA/{name}: targets {t}, not an existing Deployment")
        elif target["spec"]["template"]["metadata"]["labels"].get("app.kubernetes.io/component") == "fleet":
            fail(f"HPA/{name}: autoscales fleet group {t['name']} (would double-serve robots)")
        else:
            env = {e["name"]: e.get("value") for c in target["spec"]["template"]["spec"]["containers"] for e in c.get("env", [])}
            if env.get("UNREALNET_ZENOH_ENABLED") != "false":
                fail(f"HPA/{name}: its target {t['name']} has Zenoh on (scaled replicas would double-serve robots)")
            else:
                ok(f"HPA/{name}: scales the stateless Deployment/{t['name']} (Zenoh off)")

    kust = load_yaml((K8S / "kustomization.yaml").read_text())
    listed = set(kust.get("resources", []))
    present = {f.name for f in K8S.glob("*.yaml")} - {"kustomization.yaml"}
    if listed != present:
        fail(f"kustomization.yaml resources {sorted(listed)} != files {sorted(present)}")
    else:
        ok("kustomization.yaml lists every manifest")


def zenoh_chunk(expr: str) -> str:
    """The Zenoh form of a one-segment robot expression: Zenoh accepts `*`
    only as a whole segment; inside one it is spelled `$*` (`fleet-a-$*`)."""
    return expr if expr == "*" else re.sub(r"(?<!\$)\*", "$*", expr)


def expr_intersect(a: str, b: str) -> bool:
    """Do two one-segment robot expressions intersect (as Zenoh matches)?"""
    zenoh = import_zenoh()
    if zenoh is not None:
        return zenoh.KeyExpr(zenoh_chunk(a)).intersects(zenoh.KeyExpr(zenoh_chunk(b)))
    # Without zenoh: compare the literal prefixes before the first wildcard.
    pa, pb = a.split("*")[0], b.split("*")[0]
    return pa.startswith(pb) or pb.startswith(pa)


# --------------------------------------------------------------------------
# Compose, Dockerfile, Zenoh


def check_compose(code: Code | None, tomls: set[str], known_env: set[str] | None) -> None:
    cf = "deploy/docker-compose.yml"
    try:
        comp = load_yaml((DEPLOY / "docker-compose.yml").read_text())
    except YAMLError as e:
        fail(f"{cf}: {e}")
        return
    services = comp.get("services", {})
    for want in ("zenohd", "unrealnet", "robot"):
        if want not in services:
            fail(f"{cf}: no service {want}")
    for name, s in services.items():
        for v in s.get("volumes", []):
            src = v.split(":")[0]
            if src.startswith(".") and not (DEPLOY / src).exists():
                fail(f"{cf}: {name} mounts missing {src}")
        b = s.get("build")
        if b:
            ctx = (DEPLOY / b["context"]).resolve()
            if not (ctx / b["dockerfile"]).is_file():
                fail(f"{cf}: {name} builds missing {b['dockerfile']}")
        for dep, cond in (s.get("depends_on") or {}).items():
            if dep not in services:
                fail(f"{cf}: {name} depends on unknown {dep}")
            if cond.get("condition") == "service_healthy" and not services[dep].get("healthcheck"):
                fail(f"{cf}: {name} waits for {dep} to be healthy but it has no healthcheck")
        env = {k: str(v) for k, v in (s.get("environment") or {}).items()}
        if name == "unrealnet" and "deploy/unrealnet.toml" in tomls:
            check_env_overrides(code, f"compose service {name}", env, "deploy/unrealnet.toml", known_env)
            cfg = tomllib.loads((DEPLOY / "unrealnet.toml").read_text())
            mounts = [(v.split(":")[0], v.split(":")[1]) for v in s.get("volumes", []) if isinstance(v, str)]
            for field, path in secret_paths(cfg, env).items():
                src = next((src for src, target in mounts if under(path, target)), None)
                if src is None:
                    fail(f"{cf}: {name}: {field} = {path} is not in a mounted volume")
                    continue
                host = (DEPLOY / src).resolve()
                r = subprocess.run(["git", "check-ignore", "-q", str(host / "tokens.toml")], cwd=ROOT, capture_output=True)
                if shutil.which("git") and r.returncode == 1:
                    fail(f"{cf}: {name}: {field} comes from {src}, which git does not ignore (secrets would be committed)")
    # The subcommands and flags the services run exist (`unrealnet CMD --help`).
    for name, s in services.items():
        cmd = s.get("command") or []
        if cmd and name != "zenohd":
            if isinstance(cmd, str):
                cmd = shlex.split(cmd)
            check_invocation(code, f"compose service {name}", cmd)
    hc = dig(services.get("unrealnet", {}), "healthcheck.test") or []
    image_hc = json.loads(re.search(r"HEALTHCHECK .*?CMD (\[.*?\])\n", (DEPLOY / "Dockerfile").read_text(), re.S).group(1))
    if hc[:1] != ["CMD"] or hc[1:] != image_hc:
        fail(f"{cf}: the unrealnet healthcheck differs from the Dockerfile's HEALTHCHECK")
    ok(f"{cf}: services {sorted(services)}, mounted files and build context exist, healthcheck = image's")




def check_ort(docs) -> None:
    """The Dockerfile's ORT_VERSION = scripts/setup.sh's, and every
    UNREALNET_ORT_LIB a deploy file sets names that version's library. (The
    `ort` crate's pin, src/model/runtime.rs, is Rust source and not read:
    setup.sh is what the project keeps in step with it.)"""
    text = (DEPLOY / "Dockerfile").read_text()
    versions = set(re.findall(r"^ARG ORT_VERSION=(\S+)", text, re.M))
    setup = setup_ort_version()
    if setup is None or versions != {setup}:
        fail(f"ORT versions differ: Dockerfile ARG ORT_VERSION {sorted(versions)}, scripts/setup.sh {setup}")
        return
    ok(f"Dockerfile ORT_VERSION {setup} = scripts/setup.sh")
    libs = [("Dockerfile ENV", v.replace("${ORT_VERSION}", setup))
            for v in re.findall(r"^ENV UNREALNET_ORT_LIB=(\S+)", text, re.M)]
    for fname, d in docs:
        if d.get("kind") == "Deployment":
            for c in dig(d, "spec.template.spec.containers") or []:
                libs += [(f"k8s/{fname} Deployment/{d['metadata']['name']}", e.get("value", ""))
                         for e in c.get("env", []) if e.get("name") == "UNREALNET_ORT_LIB"]
    unit = (DEPLOY / "systemd/unrealnet.service").read_text()
    libs += [("systemd/unrealnet.service", v) for v in re.findall(r"^Environment=UNREALNET_ORT_LIB=(\S+)", unit, re.M)]
    want = f"libonnxruntime.so.{setup}"
    bad = [f"{w}: {v}" for w, v in libs if Path(v).name != want]
    if bad:
        fail(f"UNREALNET_ORT_LIB does not name {want}: {bad}")
    else:
        ok(f"UNREALNET_ORT_LIB names {want} in {len(libs)} places (Dockerfile, k8s, systemd)")


def check_malloc_arenas(docs) -> None:
    """The image and the systemd unit set MALLOC_ARENA_MAX (glibc reads it at
    start; crates/unrealnet-service/src/malloc.rs), and no Deployment
    overrides it with something else."""
    want = "2"
    text = (DEPLOY / "Dockerfile").read_text()
    unit = (DEPLOY / "systemd/unrealnet.service").read_text()
    found = {"Dockerfile ENV": re.findall(r"^ENV MALLOC_ARENA_MAX=(\S+)", text, re.M),
             "systemd/unrealnet.service": re.findall(r"^Environment=MALLOC_ARENA_MAX=(\S+)", unit, re.M)}
    for fname, d in docs:
        if d.get("kind") == "Deployment":
            for c in dig(d, "spec.template.spec.containers") or []:
                vals = [e.get("value", "") for e in c.get("env", []) if e.get("name") == "MALLOC_ARENA_MAX"]
                if vals:
                    found[f"k8s/{fname} Deployment/{d['metadata']['name']}"] = vals
    bad = {w: v for w, v in found.items() if v != [want] and not (w.startswith("k8s/") and v == [want])}
    missing = [w for w in ("Dockerfile ENV", "systemd/unrealnet.service") if not found[w]]
    if missing or bad:
        fail(f"MALLOC_ARENA_MAX={want} is not set (or is overridden): missing in {missing}, other values {bad}")
    else:
        ok(f"MALLOC_ARENA_MAX={want} in the image and the systemd unit")


def dockerignore_allows(path: str, patterns: list[str]) -> bool:
    allowed = True
    for pat in patterns:
        neg = pat.startswith("!")
        p = pat[1:] if neg else pat
        p = p.rstrip("/")
        if p == "*" or path == p or path.startswith(p + "/"):
            allowed = neg
    return allowed


def workspace_inputs() -> set[str]:
    """What Cargo reads to load the workspace, from the manifests (tomllib):
    the root and every [workspace].members manifest, their build scripts
    (`package.build`, else a build.rs beside the manifest) and declared
    bench/test/example targets (Cargo refuses a manifest whose declared
    target file is missing)."""
    root = tomllib.loads((ROOT / "Cargo.toml").read_text())
    members = root.get("workspace", {}).get("members", ["."])
    dirs = []
    for m in members:
        dirs += sorted(p for p in ROOT.glob(m) if (p / "Cargo.toml").is_file()) if any(ch in m for ch in "*?[") else [ROOT / m]
    out = {"Cargo.toml", "Cargo.lock"}
    for d in dirs:
        manifest = d / "Cargo.toml"
        out.add(rel(manifest))
        if not manifest.is_file():
            continue
        pkg = tomllib.loads(manifest.read_text())
        build = pkg.get("package", {}).get("build")
        if isinstance(build, str):
            out.add(rel(d / build))
        elif build is None and (d / "build.rs").is_file():
            out.add(rel(d / "build.rs"))
        for kind, folder in (("bench", "benches"), ("test", "tests"), ("example", "examples")):
            for t in pkg.get(kind, []):
                out.add(rel(d / t.get("path", f"{folder}/{t['name']}.rs")))
    return out


def check_dockerfile(code: Code | None, exe: Path | None) -> None:
    text = (DEPLOY / "Dockerfile").read_text()
    patterns = [ln.strip() for ln in (DEPLOY / "Dockerfile.dockerignore").read_text().splitlines()
                if ln.strip() and not ln.strip().startswith("#")]
    needed = set()
    for m in re.finditer(r"^COPY (?!--from)(\S+) ", text, re.M):
        if m.group(1) != ".":
            needed.add(m.group(1).rstrip("/"))
    needed |= workspace_inputs()
    dep_info = dep_info_for(exe)
    built = read_dep_info(dep_info) if dep_info else set()
    if dep_info is None:
        skip("build inputs: no Cargo dep-info (target/debug/unrealnet.d appears after cargo build --bin unrealnet): "
             "only COPY sources and manifests checked against Dockerfile.dockerignore")
    needed |= built
    bad = sorted(p for p in needed if not dockerignore_allows(p, patterns))
    missing = sorted(p for p in needed if not (ROOT / p).exists())
    if bad:
        fail(f"Dockerfile.dockerignore excludes what the build needs: {bad}")
    if missing:
        fail(f"the build needs files that do not exist: {missing}")
    for p in ("target", ".venv", "vendor", ".git", "out", "training", "clients/python"):
        if dockerignore_allows(p, patterns):
            fail(f"Dockerfile.dockerignore lets {p} into the context")
    if not bad and not missing:
        src = f", {len(built)} inputs of the last build ({rel(dep_info)})" if dep_info else ""
        ok(f"Dockerfile.dockerignore admits the {len(needed)} paths the build reads (COPY sources, "
           f"workspace manifests, build scripts, benches{src}); keeps target/.venv/vendor/.git/training out")
    expose = set(re.search(r"^EXPOSE (.+)$", text, re.M).group(1).split())
    if expose != {"8080", "8081", "50051", "7447"}:
        fail(f"Dockerfile EXPOSE {expose}")
    cmd = re.search(r"^CMD (\[.*\])$", text, re.M)
    entry = re.search(r"^ENTRYPOINT (\[.*\])$", text, re.M)
    if not cmd or not entry or json.loads(entry.group(1)) != ["unrealnet"]:
        fail("Dockerfile: ENTRYPOINT is not [\"unrealnet\"] with an exec-form CMD")
    else:
        check_invocation(code, "Dockerfile CMD", json.loads(cmd.group(1)))


def check_systemd(code: Code | None, known_env: set[str] | None) -> None:
    """The unit's ExecStart subcommand and flags, its UNREALNET_* names, and
    its config (deploy/unrealnet-robot.toml, installed as the file it names)
    with its overrides."""
    unit = (DEPLOY / "systemd/unrealnet.service").read_text()
    m = re.search(r"^ExecStart=/usr/local/bin/unrealnet (.*)$", unit, re.M)
    if not m:
        fail("systemd/unrealnet.service: ExecStart does not run /usr/local/bin/unrealnet")
        return
    check_invocation(code, "systemd/unrealnet.service ExecStart", shlex.split(m.group(1)))
    env = {}
    for line in re.findall(r"^Environment=(.*)$", unit, re.M):
        for kv in shlex.split(line):
            k, _, v = kv.partition("=")
            env[k] = v
    check_env_overrides(code, "systemd/unrealnet.service", env, "deploy/unrealnet-robot.toml", known_env)
    creds = set(re.findall(r"^LoadCredential=([^:\s]+):", unit, re.M))
    cfg = tomllib.loads((DEPLOY / "unrealnet-robot.toml").read_text())
    credir = "/run/credentials/unrealnet.service/"
    bad = [f"{f} = {p}" for f, p in secret_paths(cfg, env).items()
           if not (p.startswith(credir) and p[len(credir):] in creds)]
    if bad:
        fail(f"systemd/unrealnet.service: deploy/unrealnet-robot.toml reads secrets that are not "
             f"LoadCredential= files in {credir}: {bad} (credentials: {sorted(creds)})")
    else:
        ok(f"systemd/unrealnet.service: the robot profile's secrets are its credentials {sorted(creds)}")


def check_zenoh_json5() -> None:
    zenoh = import_zenoh()
    if zenoh is None:
        skip("zenoh json5 files: the `zenoh` Python module is not importable (use /work/main/.venv/bin/python)")
        return
    for f, mode in (("router.json5", "router"), ("client.json5", "client")):
        try:
            c = zenoh.Config.from_file(str(DEPLOY / "zenoh" / f))
        except Exception as e:  # noqa: BLE001
            fail(f"deploy/zenoh/{f}: rejected by Zenoh's config parser: {e}")
            continue
        got = c.get_json("mode").strip('"')
        mc = c.get_json("scouting/multicast/enabled")
        if got != mode or mc != "false":
            fail(f"deploy/zenoh/{f}: mode {got}, multicast {mc}")
        else:
            ok(f"deploy/zenoh/{f}: loads in Zenoh's config parser, mode {mode}, multicast off")


# --------------------------------------------------------------------------
# External tools


def run_tool(label: str, cmd: list[str], cwd: Path = ROOT) -> None:
    exe = shutil.which(cmd[0])
    if not exe:
        skip(f"{label}: `{cmd[0]}` not on PATH")
        return
    r = subprocess.run([exe, *cmd[1:]], cwd=cwd, capture_output=True, text=True)
    out = (r.stdout + r.stderr).strip()
    if r.returncode == 0:
        ok(f"{label}: {' '.join(cmd)}")
    else:
        fail(f"{label}: {' '.join(cmd)} exited {r.returncode}:\n{out[-2000:]}")


def external_tools() -> None:
    manifests = sorted(str(p.relative_to(ROOT)) for p in K8S.glob("*.yaml") if p.name != "kustomization.yaml")
    run_tool("kubernetes schema (strict)", ["kubernetes-validate", "--strict", "--quiet", *manifests])
    run_tool("compose-spec schema", ["check-jsonschema", "--builtin-schema", "vendor.compose-spec", "deploy/docker-compose.yml"])
    run_tool("hadolint", ["hadolint", "deploy/Dockerfile"])
    # docker compose v2 plugin, else docker-compose v1
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        run_tool("docker compose config", ["docker", "compose", "-f", "deploy/docker-compose.yml", "config", "-q"])
    else:
        run_tool("docker-compose config", ["docker-compose", "-f", "deploy/docker-compose.yml", "config", "-q"])
    if shutil.which("kubectl"):
        run_tool("kustomize build", ["kubectl", "kustomize", "deploy/k8s"])
    else:
        skip("kustomize build: kubectl not on PATH")
    if shutil.which("systemd-analyze"):
        # The unit names /usr/local/bin/unrealnet, absent here: verify a copy
        # that points at a binary that exists (same directives otherwise).
        unit = (DEPLOY / "systemd/unrealnet.service").read_text()
        binary = ROOT / "target/release/unrealnet"
        exe = str(binary) if binary.exists() else "/bin/true"
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "unrealnet.service"
            p.write_text(unit.replace("ExecStart=/usr/local/bin/unrealnet", f"ExecStart={exe}"))
            r = subprocess.run(["systemd-analyze", "verify", str(p)], capture_output=True, text=True, cwd=d)
            if r.returncode == 0 and not r.stderr.strip():
                ok("systemd-analyze verify deploy/systemd/unrealnet.service (ExecStart binary path substituted)")
            else:
                fail(f"systemd-analyze verify: rc {r.returncode}: {r.stderr.strip()}")
    else:
        skip("systemd-analyze not on PATH")


# --------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--smoke", action="store_true", help="also run target/release/unrealnet with these configs")
    ap.add_argument("--no-tools", action="store_true", help="skip the external tools")
    ap.add_argument("--fleet-exprs", nargs=2, metavar=("A", "B"),
                    help="smoke: UNREALNET_ZENOH_ROBOTS of fleet-a and fleet-b instead of the manifests' values")
    ap.add_argument("--config", action="append", type=Path, default=[], metavar="FILE",
                    help="also check FILE as a service config (schema and `unrealnet config check`)")
    ap.add_argument("--no-build", action="store_true", help="do not run cargo build when no unrealnet binary exists")
    a = ap.parse_args()
    exe = find_binary(build=not a.no_build)
    code = Code(exe) if exe else None
    schema = known_env = None
    if code is not None:
        schema, known_env = code.defaults(), code.env_vars()
        ok(f"{rel(exe)}: `config defaults` ({sum(len(v) for v in schema.values())} keys in {len(schema)} sections), "
           f"`config env` ({len(known_env)} variables)")
        check_freshness(exe, dep_info_for(exe))
    standin_dir = tempfile.TemporaryDirectory(prefix="unrealnet-validate-")
    make_standins(Path(standin_dir.name))
    docs = load_k8s()
    tomls = check_tomls(code, schema, [p.resolve() for p in a.config])
    check_k8s(docs, code, tomls, known_env)
    check_compose(code, tomls, known_env)
    check_systemd(code, known_env)
    check_ort(docs)
    check_malloc_arenas(docs)
    check_dockerfile(code, exe)
    check_zenoh_json5()
    if not a.no_tools:
        external_tools()
    if a.smoke:
        smoke(a.fleet_exprs)
    print()
    print(f"{passes[0]} ok, {len(failures)} failed, {len(notes)} skipped, {len(warnings)} warnings")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
