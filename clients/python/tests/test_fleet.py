"""The fleet topology of deploy/k8s, run on one machine (issue 29, item 4).

What ``deploy/k8s/zenohd.yaml`` and ``deploy/k8s/fleet.yaml`` describe, with
the real binary: a Zenoh router from ``deploy/zenoh/router.json5`` (its
listen endpoint moved to a free loopback port, in this process), and the two
fleet groups ``unrealnet-fleet-a`` and ``unrealnet-fleet-b`` started from
``deploy/unrealnet.toml`` with the ``env`` of their Deployments, read from
the manifest (as ``deploy/validate_smoke.py`` does). What a cluster would
give differently is replaced, and only that: the router's address (the
``zenohd`` Service), loopback ports from the OS, a state dir per group (the
``state`` volume), the model and ONNX Runtime paths of this checkout, TLS and
token auth off (the test's clients are plaintext), and a 1 s checkpoint
interval (the file's 30 s would make the test wait). Robots, a planner and a
ROS 2 subscriber are Zenoh clients of the router with
``deploy/zenoh/client.json5``; multicast scouting is off everywhere.

Then, in order:

1. ``fleet-a-01`` and ``fleet-b-01`` publish real Ouster clouds through the
   router; each is fused only by its own group, and ``fleet-c-01`` (matched
   by no group) by nobody.
2. A planner's Zenoh query on ``unrealnet/query/costmap`` for ``fleet-b-01``
   gets exactly one reply, group B's cost map: group A does not serve the
   robot (``zenoh.robots``) and stays silent.
3. A ROS 2 subscriber on the rmw_zenoh key of ``/fleet-a-01/traversability/
   occupancy`` receives group A's OccupancyGrid (the publisher's liveliness
   token names A's session).
4. Group A checkpoints ``fleet-a-01``; ``kill -9``. While it is down, group
   B answers HTTP (polled every 0.2 s throughout) and Zenoh queries and fuses
   a new cloud.
5. Group A restarts with the same state dir: ``fleet-a-01`` is listed at
   once with the checkpointed map (sequence, stamp, observed cells), served
   over Zenoh before any new cloud, and a new cloud fuses on top (sequence
   + 1) and goes out on the ROS 2 topic again. Group B is the same process
   throughout, its counters grown.

Timings (kill to ready, kill to Zenoh data path back) are printed (``-s``)
and quoted in docs/reliability.md. About 5-10 s with the debug binary on 2 cores.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import threading
import time
import urllib.request
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("rosbags.typesys")

from unrealnet_client import RobotPublisher, ZenohNode  # noqa: E402
from unrealnet_client._pb.unrealnet.v1 import unrealnet_pb2 as pb  # noqa: E402
from unrealnet_client.types import traversability_request  # noqa: E402

from .conftest import REPO, find_binary, free_ports  # noqa: E402
from .ros2_scene import OCC_TOPIC, OCCUPANCY, TS, rmw_key  # noqa: E402

DEPLOY = REPO / "deploy"
GROUPS = {"a": "unrealnet-fleet-a", "b": "unrealnet-fleet-b"}
ROBOTS = {"a": "fleet-a-01", "b": "fleet-b-01"}
STRAY = "fleet-c-01"  # matches neither group's expression
CHECKPOINT_INTERVAL_S = 1.0
#: Every wait is bounded by this (a loaded CI machine); the test takes far less.
WAIT_S = 60.0
POSE = ((0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0))


# ---------------------------------------------------------------------------
# The deploy files


def load_yaml_all(text: str) -> list:
    try:
        import yaml

        return list(yaml.safe_load_all(text))
    except ImportError:
        pass
    try:
        from ruamel.yaml import YAML  # a dependency of rosbags, in the test extras
    except ImportError:
        pytest.skip("reading deploy/k8s needs PyYAML or ruamel.yaml")
    return list(YAML(typ="safe", pure=True).load_all(text))


def deployment_env(name: str) -> dict[str, str]:
    """The `env` of Deployment `name`'s container in deploy/k8s/fleet.yaml."""
    for d in load_yaml_all((DEPLOY / "k8s/fleet.yaml").read_text()):
        if d and d.get("kind") == "Deployment" and d["metadata"]["name"] == name:
            return {e["name"]: str(e.get("value", "")) for e in d["spec"]["template"]["spec"]["containers"][0]["env"]}
    raise KeyError(f"no Deployment {name} in deploy/k8s/fleet.yaml")


def ort_lib() -> Path | None:
    m = re.search(r"^ORT_VERSION=(\S+)", (REPO / "scripts/setup.sh").read_text(), re.M)
    lib = REPO / f"vendor/onnxruntime/libonnxruntime.so.{m.group(1)}" if m else None
    return lib if lib and lib.is_file() else None


def client_config(router: str):
    """A robot's / planner's Zenoh session: deploy/zenoh/client.json5 with
    the router's address."""
    c = zenoh.Config.from_file(str(DEPLOY / "zenoh/client.json5"))
    c.insert_json5("connect/endpoints", json.dumps([router]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


# ---------------------------------------------------------------------------
# A fleet group: one `unrealnet serve` process


@dataclass
class Group:
    name: str
    env: dict
    log_path: Path
    http: int = 0
    proc: object = None
    logs: list = field(default_factory=list)  # earlier processes' logs

    def start(self, binary: Path, config: Path, ports: tuple[int, int, int]) -> None:
        self.http, grpc_port, health = ports
        env = {k: v for k, v in os.environ.items() if not k.startswith("UNREALNET_")}
        env.update(self.env)
        env.update({
            "NO_COLOR": "1",
            "UNREALNET_HTTP_ADDR": f"127.0.0.1:{self.http}",
            "UNREALNET_GRPC_ADDR": f"127.0.0.1:{grpc_port}",
            "UNREALNET_HEALTH_ADDR": f"127.0.0.1:{health}",
        })
        if self.proc is not None:
            self.logs.append(self.log_path)
            self.log_path = self.log_path.with_name(f"{self.log_path.stem}-{len(self.logs)}.log")
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen([str(binary), "serve", "--config", str(config)], cwd=REPO, env=env,
                                         stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def tail(self, n: int = 3000) -> str:
        out = []
        for p in [*self.logs, self.log_path]:
            try:
                text = p.read_text(errors="replace")[-n:]
            except OSError:
                text = "(no log)"
            out.append(f"--- {self.name} log {p.name}:\n{text}")
        return "\n".join(out)

    def get(self, path: str, timeout: float = 5.0):
        with urllib.request.urlopen(f"http://127.0.0.1:{self.http}{path}", timeout=timeout) as r:
            body = r.read().decode()
        return json.loads(body) if path.startswith("/v1/") else body

    def ready(self) -> bool:
        try:
            return '"ready":true' in self.get("/readyz", timeout=1.0).replace(" ", "")
        except (OSError, ValueError):
            return False

    def robots(self) -> dict:
        return {r["robot_id"]: r for r in self.get("/v1/robots")["robots"]}

    def fmap(self, robot: str) -> dict:
        return self.get(f"/v1/robots/{robot}/map")

    def metric(self, name: str, labels: str = "") -> float:
        total = 0.0
        for line in self.get("/metrics").splitlines():
            m = re.match(rf"^{name}(\{{[^}}]*\}})? (\S+)$", line)
            if m and labels in (m.group(1) or ""):
                total += float(m.group(2))
        return total

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


# ---------------------------------------------------------------------------
# The test


def test_fleet_topology_kill_one_group_and_restore(tmp_path, ouster):
    binary = find_binary()
    if binary is None or not binary.is_file():
        pytest.skip("no unrealnet binary (UNREALNET_BIN or target/debug/unrealnet)")
    lib = ort_lib()
    groups: dict[str, Group] = {}

    def diag() -> str:
        return "\n" + "\n".join(g.tail() for g in groups.values())

    def check(cond, msg: str):
        if not cond:
            pytest.fail(f"{msg}{diag()}", pytrace=True)
        return cond

    def wait_for(pred, what: str, timeout: float = WAIT_S, interval: float = 0.1):
        end = time.monotonic() + timeout
        while True:
            try:
                value = pred()
            except (OSError, ValueError, KeyError):
                value = None
            if value:
                return value
            for g in groups.values():
                if g.proc is not None and g.proc.poll() is not None and g.proc.returncode not in (-9,):
                    pytest.fail(f"{g.name} exited with {g.proc.returncode} while waiting for {what}{diag()}")
            if time.monotonic() > end:
                pytest.fail(f"timed out after {timeout} s waiting for {what}{diag()}")
            time.sleep(interval)

    # The service config: deploy/unrealnet.toml, checkpoints every second.
    toml = (DEPLOY / "unrealnet.toml").read_text()
    toml, n = re.subn(r"(?m)^checkpoint_interval_s = .*$", f"checkpoint_interval_s = {CHECKPOINT_INTERVAL_S}", toml)
    assert n == 1, "deploy/unrealnet.toml has no checkpoint_interval_s line"
    assert re.search(r"(?ms)^\[ros2\].*?^publish = true$", toml), "deploy/unrealnet.toml no longer publishes ROS 2 maps"
    config = tmp_path / "unrealnet.toml"
    config.write_text(toml)

    ports = free_ports(10)
    router_ep = f"tcp/127.0.0.1:{ports[0]}"

    with ExitStack() as stack:
        # 1. The router (zenohd.yaml's router.json5, on loopback).
        rconf = zenoh.Config.from_file(str(DEPLOY / "zenoh/router.json5"))
        rconf.insert_json5("listen/endpoints", json.dumps([router_ep]))
        rconf.insert_json5("scouting/multicast/enabled", "false")
        router = zenoh.open(rconf)
        stack.callback(router.close)

        # 2. The two groups, each from its Deployment's env.
        for g, name in GROUPS.items():
            env = deployment_env(name)
            assert env.get("UNREALNET_ZENOH_MODE") == "client" and env.get("UNREALNET_ZENOH_CONNECT"), env
            env["UNREALNET_ZENOH_CONNECT"] = router_ep  # the zenohd Service, here
            state = tmp_path / f"state-{g}"
            state.mkdir()
            env.update({
                "UNREALNET_STATE_DIR": str(state),  # the `state` volume
                "UNREALNET_MODEL": str(REPO / "models/unrealnet-v1.onnx"),
                "UNREALNET_AUTH_ENABLED": "false",
                "UNREALNET_TLS_ENABLED": "false",
            })
            if lib is not None:
                env["UNREALNET_ORT_LIB"] = str(lib)
            else:
                env.pop("UNREALNET_ORT_LIB", None)  # the binary looks in vendor/ itself
            groups[g] = Group(name, env, tmp_path / f"{name}.log")
            stack.callback(groups[g].stop)
        exprs = {g: grp.env["UNREALNET_ZENOH_ROBOTS"] for g, grp in groups.items()}
        assert exprs["a"] != exprs["b"], f"the groups' zenoh.robots are not disjoint: {exprs}"
        t0 = time.monotonic()
        groups["a"].start(binary, config, tuple(ports[1:4]))
        groups["b"].start(binary, config, tuple(ports[4:7]))
        for grp in groups.values():
            wait_for(grp.ready, f"{grp.name} /readyz")
        startup_s = time.monotonic() - t0
        a, b = groups["a"], groups["b"]
        b_pid = b.proc.pid

        # Robots, a planner and a ROS 2 node: Zenoh clients of the router.
        robot_session = zenoh.open(client_config(router_ep))
        stack.callback(robot_session.close)
        block = {"congestion_control": zenoh.CongestionControl.BLOCK}
        pubs = {g: RobotPublisher(rid, session=robot_session, **block) for g, rid in ROBOTS.items()}
        stray = RobotPublisher(STRAY, session=robot_session, **block)
        for p in [*pubs.values(), stray]:
            stack.callback(p.close)
        planner_session = zenoh.open(client_config(router_ep))
        stack.callback(planner_session.close)
        planner = ZenohNode(session=planner_session)
        ros_session = zenoh.open(client_config(router_ep))
        stack.callback(ros_session.close)
        occ_key = rmw_key(f"{ROBOTS['a']}/{OCC_TOPIC}", OCCUPANCY)
        ros_sub = ros_session.declare_subscriber(occ_key, zenoh.handlers.FifoChannel(64))
        ros_rx: list = []

        def ros_drain() -> list:
            while (s := ros_sub.try_recv()) is not None:
                ros_rx.append(s.payload.to_bytes())
            return ros_rx

        # Each robot's data path is up once the router knows a subscriber.
        for g, p in pubs.items():
            wait_for(lambda p=p: p._cloud.matching_status.matching, f"{ROBOTS[g]}'s cloud reaching {groups[g].name}")

        stamps: dict = {}

        def send(g: str, frame: int, x: float) -> int:
            stamp = time.time_ns()
            stamps[g] = stamp
            pubs[g].publish_cloud(ouster(frame), stamp, ((x, 0.0, 0.5), POSE[1]))
            return stamp

        def fused(g: str, n: int):
            def pred():
                r = groups[g].robots().get(ROBOTS[g])
                return r if r and r["scans_fused"] >= n and r["queued"] == 0 else None
            return wait_for(pred, f"{ROBOTS[g]} fused {n} scan(s) on {groups[g].name}")

        # 3. Clouds through the router: each fused by its own group only.
        send("a", 0, 0.0)
        send("b", 0, 0.0)
        stray.publish_cloud(ouster(0), time.time_ns(), POSE)
        fused("a", 1)
        fused("b", 1)
        # Group A's checkpoints: sequence 0 is never written and a map only
        # when its sequence changed, so write 1 is of sequence 1 and write 2
        # (waited for below) of sequence 2, whatever the timing.
        wait_for(lambda: a.metric("unrealnet_checkpoints_written_total") >= 1, "group A's first checkpoint")
        send("a", 1, 0.3)
        fused("a", 2)
        listed = {g: set(grp.robots()) for g, grp in groups.items()}
        check(listed == {"a": {ROBOTS["a"]}, "b": {ROBOTS["b"]}},
              f"each group must serve exactly its own robot (and nobody {STRAY}): {listed}")
        a_status = a.robots()[ROBOTS["a"]]
        a_map = a.fmap(ROBOTS["a"])
        check(a_status["scans_fused"] == 2 and a_map["sequence"] == a_status["sequence"], f"{a_status} {a_map}")
        check(a_map["observed_cells"] > 1000, f"fleet-a-01's map is nearly empty: {a_map}")
        check(not stray._cloud.matching_status.matching, f"a group subscribes to {STRAY}'s clouds")

        # Which Zenoh session is which group: the rmw_zenoh liveliness token
        # of each robot's OccupancyGrid publisher names its session's zid
        # (@ros2_lv/<domain>/<zid>/<node id>/<entity id>/MP/...).
        def owners() -> dict:
            found = {}
            for reply in planner_session.liveliness().get("@ros2_lv/**", timeout=5):
                if reply.ok is None:
                    continue
                key = str(reply.ok.key_expr)
                for g, rid in ROBOTS.items():
                    if f"/MP/%/%/unrealnet/%{rid}%traversability%occupancy/" in key:
                        found[g] = key.split("/")[2]
            return found if len(found) == 2 else None

        zid = wait_for(owners, "both groups' ROS 2 publisher tokens")
        check(zid["a"] != zid["b"], f"both robots' tokens name one session: {zid}")

        class Replies(list):
            """(replier zid, response or None, error JSON or None) per reply; short repr."""

            def __repr__(self) -> str:
                return repr([(z, f"{m.robot_id} sequence {m.sequence}" if m is not None else e) for z, m, e in self])

        def query(robot: str) -> Replies:
            """Every reply to one cost-map query."""
            req = traversability_request(robot, profile="spot").SerializeToString()
            out = Replies()
            for reply in planner_session.get("unrealnet/query/costmap", payload=req, timeout=10):
                rid = str(reply.replier_id.zid) if reply.replier_id is not None else "?"
                if reply.ok is not None:
                    out.append((rid, pb.TraversabilityResponse.FromString(reply.ok.payload.to_bytes()), None))
                else:
                    out.append((rid, None, json.loads(reply.err.payload.to_bytes())))
            return out

        # 4. The planner's query, answered by the owner only.
        replies = query(ROBOTS["b"])
        good = [(r, m) for r, m, _ in replies if m is not None]
        errs = [(r, e) for r, _, e in replies if e is not None]
        check(len(good) == 1 and good[0][0] == zid["b"],
              f"one cost map for {ROBOTS['b']}, from group B ({zid['b']}): {replies}")
        m = good[0][1]
        check(m.robot_id == ROBOTS["b"] and m.sequence == b.fmap(ROBOTS["b"])["sequence"], f"{m.robot_id} {m.sequence}")
        # the non-owner is silent: no NOT_FOUND from group A (which would
        # hide "owner down" and listed A's own robots)
        check(errs == [], f"group A answered a query about group B's robot: {errs}")
        check(a.metric("unrealnet_requests_total", 'frontend="zenoh",outcome="not_served"') >= 1,
              "group A counted the query it left to the owner")
        check(planner.query_costmap(ROBOTS["b"], profile="spot").robot_id == ROBOTS["b"], "ZenohNode.query_costmap")

        # ... and the ROS 2 subscriber gets group A's map of fleet-a-01.
        def occupancy_of(stamp: int):
            for payload in reversed(ros_drain()):
                msg = TS.deserialize_cdr(payload, OCCUPANCY)
                if msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamp:
                    return msg
            return None

        occ = wait_for(lambda: occupancy_of(stamps["a"]), f"the OccupancyGrid of {ROBOTS['a']}'s second cloud on `{occ_key}`")
        check(occ.header.frame_id == "map" and occ.info.width == occ.info.height == 200, f"{occ.header} {occ.info}")
        check(int(np.count_nonzero(np.asarray(occ.data) != -1)) > 1000, "the OccupancyGrid is all unknown")
        check(a.metric("unrealnet_ros_published_total", 'kind="occupancy_grid"') >= 1
              and b.metric("unrealnet_ros_published_total") == 0,
              "only group A published ROS 2 maps (nobody reads fleet-b-01's)")

        # 5. Group A's checkpoint of sequence 2 (its second write, above).
        ckpt = Path(a.env["UNREALNET_STATE_DIR"]) / f"{ROBOTS['a']}.unrealnet-map"
        wait_for(lambda: a.metric("unrealnet_checkpoints_written_total") >= 2, "group A's checkpoint of sequence 2")
        check(sorted(p.name for p in ckpt.parent.iterdir()) == [ckpt.name], f"group A's state dir: {list(ckpt.parent.iterdir())}")
        check(a.metric("unrealnet_checkpoint_write_failures_total") == 0, "checkpoint write failures")
        check(a_map == a.fmap(ROBOTS["a"]) | {"age_ms": a_map["age_ms"]}, "fleet-a-01's map changed before the kill")

        # Group B is polled over HTTP from now until the end.
        poll = {"ok": [], "fail": [], "stop": False}

        def poller():
            while not poll["stop"]:
                try:
                    b.fmap(ROBOTS["b"])
                    poll["ok"].append(time.monotonic())
                except (OSError, ValueError) as e:
                    poll["fail"].append(f"{time.monotonic():.1f}: {e}")
                time.sleep(0.1)

        th = threading.Thread(target=poller, daemon=True)
        th.start()
        stack.callback(lambda: poll.update(stop=True))
        b_before = b.robots()[ROBOTS["b"]]
        b_requests = b.metric("unrealnet_requests_total", 'frontend="zenoh",outcome="ok"')

        # kill -9 of group A.
        t_kill = time.monotonic()
        a.proc.kill()
        check(a.proc.wait(timeout=10) == -9, "group A died of SIGKILL")
        wait_for(lambda: not pubs["a"]._cloud.matching_status.matching, "the router noticing group A is gone", timeout=20)

        # While A is down: B answers queries, fuses, and knows nothing of A's robot.
        replies = query(ROBOTS["b"])
        check([(r, m is not None) for r, m, _ in replies] == [(zid["b"], True)],
              f"during A's downtime one reply for {ROBOTS['b']}, B's cost map: {replies}")
        down_a = query(ROBOTS["a"])
        # the owner is down: no reply at all (B does not serve fleet-a-*), so
        # a planner tells "owner down" from "no such robot" (the owner's NOT_FOUND)
        check(down_a == [], f"a reply about {ROBOTS['a']} while its group is down: {down_a}")
        send("b", 1, 0.3)
        fused("b", 2)

        # Restart group A with the same state dir (new ports, as a new pod).
        t_spawn = time.monotonic()
        a.start(binary, config, tuple(ports[7:10]))
        wait_for(a.ready, "group A's restart /readyz")
        t_ready = time.monotonic()
        # before any new cloud: the checkpointed map is back
        restored = a.robots()
        check(set(restored) == {ROBOTS["a"]}, f"restarted group A lists {sorted(restored)}")
        r = restored[ROBOTS["a"]]
        check((r["scans_fused"], r["sequence"], r["stamp_ns"]) == (a_status["scans_fused"], a_status["sequence"], a_status["stamp_ns"]),
              f"restored status {r} vs checkpointed {a_status}")
        m2 = a.fmap(ROBOTS["a"])
        for k in ("sequence", "stamp_ns", "observed_cells", "measured_cells", "grid", "map_from_sensor"):
            check(m2[k] == a_map[k], f"restored {k}: {m2[k]} vs {a_map[k]}")
        check(a.metric("unrealnet_checkpoints_restored_total") == 1, "checkpoints restored")
        wait_for(lambda: pubs["a"]._cloud.matching_status.matching, "fleet-a-01's data path through the router again")
        t_zenoh = time.monotonic()

        # the planner gets the restored map over Zenoh, from the new session
        def a_answers():
            got = Replies(r for r in query(ROBOTS["a"]) if r[1] is not None)
            return got or None

        got = wait_for(a_answers, f"a Zenoh cost map of {ROBOTS['a']} from the restarted group A")
        check(len(got) == 1 and got[0][0] not in (zid["a"], zid["b"]) and got[0][1].sequence == a_map["sequence"],
              f"one reply, from the new session, of the restored map (sequence {a_map['sequence']}): {got}")
        t_query = time.monotonic()

        # a new cloud fuses on top of the restored map, and goes out on ROS 2
        send("a", 2, 0.6)
        r3 = fused("a", 3)
        m3 = a.fmap(ROBOTS["a"])
        check(r3["sequence"] == a_map["sequence"] + 1 and m3["observed_cells"] >= a_map["observed_cells"],
              f"after the restart's first cloud: {r3} {m3['observed_cells']} (checkpointed {a_map['observed_cells']})")
        wait_for(lambda: occupancy_of(stamps["a"]), "the restarted group A's OccupancyGrid on the ROS 2 topic")

        # group B never stopped
        poll["stop"] = True
        th.join(timeout=5)
        check(b.proc.poll() is None and b.proc.pid == b_pid, "group B is the process it was")
        n_down = sum(t_kill <= t <= t_zenoh for t in poll["ok"])
        check(not poll["fail"] and poll["ok"], f"group B's HTTP: {len(poll['ok'])} ok, failures {poll['fail']}")
        b_after = b.robots()[ROBOTS["b"]]
        check(b_after["scans_fused"] == b_before["scans_fused"] + 1 and b_after["sequence"] > b_before["sequence"],
              f"group B's counters: {b_before} -> {b_after}")
        check(b.metric("unrealnet_requests_total", 'frontend="zenoh",outcome="ok"') > b_requests, "B's Zenoh answers grew")
        check(set(b.robots()) == {ROBOTS["b"]}, "group B still serves only its robot")

        print(f"\nfleet: both groups ready {startup_s:.1f} s after start; group A killed; "
              f"restarted process ready {t_ready - t_kill:.1f} s after the kill ({t_ready - t_spawn:.1f} s after its start), "
              f"fleet-a-01 restored (sequence {a_map['sequence']}, {a_map['observed_cells']} observed cells) at ready; "
              f"data path through the router back {t_zenoh - t_kill:.1f} s after the kill, Zenoh query answered "
              f"{t_query - t_kill:.1f} s after; group B: {len(poll['ok'])} HTTP reads ({n_down} while A was down), "
              f"0 failures, 1 Zenoh query answered and 1 cloud fused while A was down, same pid, "
              f"scans_fused {b_before['scans_fused']} -> {b_after['scans_fused']}")
