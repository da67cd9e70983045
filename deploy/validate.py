#!/usr/bin/env python3
"""Checks the deployment files in deploy/ without a container engine or a
cluster.

    python deploy/validate.py             static checks (+ external tools found on PATH)
    python deploy/validate.py --smoke     also run the built binary with these configs

Static checks (need Python >= 3.11 and PyYAML or ruamel.yaml):
  * the TOML configs parse (tomllib), every key is one src/config.rs knows,
    with the right type, and the values pass the rules of Config::validate;
    so do they with each Deployment's / compose service's environment
    overrides applied, and every UNREALNET_* variable used is one the code
    reads;
  * the copies inside the Kubernetes ConfigMaps equal deploy/unrealnet.toml,
    profiles/*.toml and deploy/zenoh/router.json5;
  * every Kubernetes object has its required fields; selectors match pod
    labels; probes, Services and volume mounts refer to ports, volumes and
    ConfigMap keys that exist; the HPA targets a Deployment that exists and
    not a fleet group; fleet groups are single-replica, Recreate, with
    pairwise disjoint robot expressions;
  * docker-compose.yml refers to files that exist;
  * the Dockerfile's ORT version equals src/model/runtime.rs and
    scripts/setup.sh, its COPY sources and everything the build reads
    (include_str!, benches, build.rs protos) pass Dockerfile.dockerignore;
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
stops each replica cleanly. Loopback addresses only.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import tomllib
import urllib.request
from pathlib import Path

try:
    import yaml

    YAMLError = yaml.YAMLError
    load_yaml = yaml.safe_load
    load_yaml_all = yaml.safe_load_all
except ImportError:  # the project's .venv has ruamel.yaml, not PyYAML
    try:
        from ruamel.yaml import YAML
        from ruamel.yaml.error import YAMLError
    except ImportError:
        sys.exit("validate.py needs PyYAML or ruamel.yaml")
    _ry = YAML(typ="safe", pure=True)
    load_yaml = _ry.load
    load_yaml_all = lambda text: list(_ry.load_all(text))  # noqa: E731

DEPLOY = Path(__file__).resolve().parent
ROOT = DEPLOY.parent
K8S = DEPLOY / "k8s"

failures: list[str] = []
notes: list[str] = []
warnings: list[str] = []


def warn(msg: str) -> None:
    warnings.append(msg)
    print(f"WARN {msg}")


def fail(msg: str) -> None:
    failures.append(msg)
    print(f"FAIL {msg}")


def import_zenoh():
    """The eclipse-zenoh module, or None. (deploy/zenoh/, beside this script,
    would otherwise import as an empty namespace package.)"""
    try:
        import zenoh
    except ImportError:
        return None
    return zenoh if hasattr(zenoh, "Config") and hasattr(zenoh, "KeyExpr") else None


def ok(msg: str) -> None:
    print(f"ok   {msg}")


def skip(msg: str) -> None:
    notes.append(msg)
    print(f"skip {msg}")


# --------------------------------------------------------------------------
# The config schema, read from src/config.rs


def read_schema() -> tuple[dict[str, dict[str, str]], set[str]]:
    """{section: {field: rust type}} and the UNREALNET_* variables read."""
    text = (ROOT / "src/config.rs").read_text()
    structs: dict[str, dict[str, str]] = {}
    for m in re.finditer(r"pub struct (\w+) \{(.*?)\n\}", text, re.S):
        fields = dict(re.findall(r"^\s*pub (\w+): ([^,\n]+),", m.group(2), re.M))
        structs[m.group(1)] = fields
    top = structs.pop("Config")
    schema = {section: structs[ty] for section, ty in top.items()}
    env = set(re.findall(r'get\("(UNREALNET_\w+)"\)', text))
    runtime = (ROOT / "src/model/runtime.rs").read_text()
    env |= set(re.findall(r'"(UNREALNET_\w+)"', runtime))
    return schema, env


def rust_const(path: str, name: str) -> str:
    m = re.search(rf"{name}[^=]*=\s*([^;]+);", (ROOT / path).read_text())
    if not m:
        raise SystemExit(f"cannot find {name} in {path}")
    return m.group(1).strip()


TYPE_CHECK = {
    "String": lambda v: isinstance(v, str),
    "PathBuf": lambda v: isinstance(v, str),
    "bool": lambda v: isinstance(v, bool),
    "usize": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "f64": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "f32": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "Vec<String>": lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
}

DEFAULTS = {
    "server": {"http_addr": "127.0.0.1:8080", "grpc_addr": "127.0.0.1:50051", "max_message_bytes": 64 << 20},
    "model": {"path": "models/unrealnet-v1.onnx", "intra_threads": 2},
    "limits": {"max_points": 1 << 20, "max_robots": 64, "max_inline_map_cells": 250_000,
               "max_inscribed_radius_cells": 40, "world_box_m": 100_000.0, "world_box_z_m": 10_000.0},
    "fusion": {"cell_size_m": 0.05, "cells_per_side": 200, "max_pose_age_ms": 200.0, "error_correlation": 0.5},
    "zenoh": {
        "enabled": True, "mode": "peer", "listen": [], "connect": [], "multicast_scouting": False,
        "key_prefix": "unrealnet", "robots": "*", "ros": True, "ros_default_robot": "robot",
        "publish_profile": "spot", "publish_risk_tolerance": 0.1,
    },
}


def check_keys(name: str, cfg: dict, schema: dict[str, dict[str, str]]) -> None:
    for section, body in cfg.items():
        if section not in schema:
            fail(f"{name}: unknown section [{section}] (src/config.rs has {sorted(schema)})")
            continue
        if not isinstance(body, dict):
            fail(f"{name}: [{section}] is not a table")
            continue
        for key, value in body.items():
            ty = schema[section].get(key)
            if ty is None:
                fail(f"{name}: unknown key {section}.{key}")
            elif ty not in TYPE_CHECK:
                fail(f"{name}: validate.py does not know the Rust type {ty} of {section}.{key}")
            elif not TYPE_CHECK[ty](value):
                fail(f"{name}: {section}.{key} = {value!r} is not a {ty}")
    for section, fields in schema.items():
        missing = set(fields) - set(cfg.get(section, {}))
        if missing and name.endswith("deploy/unrealnet.toml"):
            fail(f"{name}: the documented example lacks {section}.{sorted(missing)}")
    if set(DEFAULTS) != set(schema) or any(set(DEFAULTS[s]) != set(schema[s]) for s in schema):
        fail("validate.py's DEFAULTS no longer match src/config.rs (update them)")


def merged(cfg: dict) -> dict:
    out = {s: dict(d) for s, d in DEFAULTS.items()}
    for s, body in cfg.items():
        out.setdefault(s, {}).update(body)
    return out


def apply_env(cfg: dict, env: dict[str, str]) -> dict:
    """Config::apply_vars."""
    c = {s: dict(d) for s, d in cfg.items()}
    lst = lambda v: [x.strip() for x in v.split(",") if x.strip()]  # noqa: E731
    simple = {"UNREALNET_HTTP_ADDR": ("server", "http_addr"), "UNREALNET_GRPC_ADDR": ("server", "grpc_addr"),
              "UNREALNET_MODEL": ("model", "path"), "UNREALNET_ZENOH_MODE": ("zenoh", "mode"),
              "UNREALNET_ZENOH_ROBOTS": ("zenoh", "robots")}
    for var, value in env.items():
        if var in simple:
            s, k = simple[var]
            c[s][k] = value
        elif var == "UNREALNET_ZENOH_ENABLED":
            if value not in ("true", "false"):
                raise ValueError(f"UNREALNET_ZENOH_ENABLED=`{value}` is not true or false")
            c["zenoh"]["enabled"] = value == "true"
        elif var == "UNREALNET_ZENOH_LISTEN":
            c["zenoh"]["listen"] = lst(value)
        elif var == "UNREALNET_ZENOH_CONNECT":
            c["zenoh"]["connect"] = lst(value)
    return c


def validate_config(c: dict) -> list[str]:
    """The rules of Config::validate; returns the problems."""
    errs = []
    presets = re.findall(r'"(\w+)"', rust_const("src/core/profile.rs", "PRESETS"))
    max_cells = int(rust_const("src/core/grid.rs", "MAX_CELLS_PER_SIDE"))
    for f in ("http_addr", "grpc_addr"):
        a = c["server"][f]
        host, _, port = a.rpartition(":")
        try:
            ipaddress.ip_address(host.strip("[]"))
            assert 0 <= int(port) <= 65535
        except (ValueError, AssertionError):
            errs.append(f"server.{f} `{a}` is not a socket address like 127.0.0.1:8080")
    if c["server"]["max_message_bytes"] < 1024:
        errs.append("server.max_message_bytes must be at least 1024")
    if c["model"]["intra_threads"] < 1:
        errs.append("model.intra_threads must be at least 1")
    if c["limits"]["max_points"] < 1 or c["limits"]["max_robots"] < 1:
        errs.append("limits: max_points and max_robots must be at least 1")
    for k in ("max_inline_map_cells", "max_inscribed_radius_cells"):
        if c["limits"][k] < 1:
            errs.append(f"limits.{k} must be at least 1")
    for k in ("world_box_m", "world_box_z_m"):
        v = c["limits"][k]
        if not (v > 0 and v != float("inf")):
            errs.append(f"limits.{k} must be a positive number of metres")
    if not c["fusion"]["cell_size_m"] > 0:
        errs.append("fusion.cell_size_m must be positive")
    if not 1 <= c["fusion"]["cells_per_side"] <= max_cells:
        errs.append(f"fusion.cells_per_side must be in 1..={max_cells}")
    if not c["fusion"]["max_pose_age_ms"] >= 0:
        errs.append("fusion.max_pose_age_ms must be >= 0")
    if not 0 <= c["fusion"]["error_correlation"] <= 1:
        errs.append("fusion.error_correlation must lie in [0, 1]")
    z = c["zenoh"]
    if z["mode"] not in ("peer", "client"):
        errs.append(f"zenoh.mode `{z['mode']}` must be peer or client")
    if z["mode"] == "client" and not z["connect"]:
        errs.append("zenoh.connect: client mode needs at least one endpoint")
    for f in ("listen", "connect"):
        for e in z[f]:
            proto, _, addr = e.partition("/")
            if not proto or not addr:
                errs.append(f"zenoh.{f}: `{e}` is not an endpoint like tcp/127.0.0.1:7447")
    seg_ok = lambda s: (s != "" and not any(ch in s for ch in "/?#$")) or s == "*"  # noqa: E731
    if not seg_ok(z["key_prefix"]) or "*" in z["key_prefix"]:
        errs.append("zenoh.key_prefix must be one key segment without wildcards")
    if not seg_ok(z["robots"]):
        errs.append(f"zenoh.robots `{z['robots']}` must be one key-expression segment")
    if z["publish_profile"] not in presets:
        errs.append(f"zenoh.publish_profile `{z['publish_profile']}` is not one of {presets}")
    if not 0 < z["publish_risk_tolerance"] <= 1:
        errs.append("zenoh.publish_risk_tolerance must be in (0, 1]")
    if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", z["ros_default_robot"]):
        errs.append("zenoh.ros_default_robot must be 1-64 of A-Z a-z 0-9 _ -")
    return errs


def check_robots_keyexpr(name: str, c: dict) -> None:
    """The service declares `{key_prefix}/robots/{robots}/cloud` with
    zenoh.robots as written. Zenoh allows `*` only as a whole chunk (`*`);
    inside a chunk it must be `$*` (`fleet-a-$*`), which Config::validate
    refuses (`$`). Until the service translates `*` -> `$*` (detected as a
    `$*` in src/api/zenoh.rs), a partial wildcard makes it exit at start."""
    z = c["zenoh"]
    if not z["enabled"] or z["robots"] == "*" or "*" not in z["robots"]:
        return
    if "$*" in (ROOT / "src/api/zenoh.rs").read_text():
        return
    zenoh = import_zenoh()
    if zenoh is None:
        return
    try:
        zenoh.KeyExpr(f"{z['key_prefix']}/robots/{z['robots']}/cloud")
    except Exception as e:  # noqa: BLE001
        warn(f"{name}: zenoh.robots `{z['robots']}` is not a valid Zenoh key expression as the service uses it "
             f"(Zenoh spells it `{zenoh_chunk(z['robots'])}`, which Config::validate refuses): the replica "
             f"exits at start until src/api/zenoh.rs translates it ({str(e).split(' at ')[0]})")


def check_tomls(schema, known_env) -> dict[str, dict]:
    out = {}
    for rel in ("deploy/unrealnet.toml", "deploy/unrealnet-robot.toml"):
        try:
            cfg = tomllib.loads((ROOT / rel).read_text())
        except tomllib.TOMLDecodeError as e:
            fail(f"{rel}: {e}")
            continue
        n = len(failures)
        check_keys(rel, cfg, schema)
        errs = validate_config(merged(cfg))
        for e in errs:
            fail(f"{rel}: {e}")
        if len(failures) == n:
            ok(f"{rel}: parses, {sum(len(v) for v in cfg.values())} keys known to src/config.rs, values valid")
        out[rel] = merged(cfg)
    return out


def check_env_overrides(name: str, env: dict[str, str], base: dict, known_env: set[str]) -> None:
    unknown = [k for k in env if k.startswith("UNREALNET_") and k not in known_env]
    if unknown:
        fail(f"{name}: environment variables the code does not read: {unknown}")
    try:
        c = apply_env(base, env)
    except ValueError as e:
        fail(f"{name}: {e}")
        return
    errs = validate_config(c)
    for e in errs:
        fail(f"{name}: with its environment: {e}")
    check_robots_keyexpr(name, c)
    if not errs and not unknown:
        z = c["zenoh"]
        desc = f"zenoh {'off' if not z['enabled'] else z['mode'] + ' robots=' + z['robots']}"
        ok(f"{name}: environment overrides valid ({desc})")


# --------------------------------------------------------------------------
# Kubernetes


REQUIRED = {
    "Namespace": [],
    "ConfigMap": ["data"],
    "Deployment": ["spec.selector.matchLabels", "spec.template.metadata.labels", "spec.template.spec.containers"],
    "Service": ["spec.ports", "spec.selector"],
    "HorizontalPodAutoscaler": ["spec.scaleTargetRef", "spec.maxReplicas", "spec.metrics"],
}


def dig(obj, dotted: str):
    for part in dotted.split("."):
        if not isinstance(obj, dict) or part not in obj:
            return None
        obj = obj[part]
    return obj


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


def check_k8s(docs, tomls, known_env, schema) -> None:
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
        ("unrealnet-profiles", "spot.toml", ROOT / "profiles/spot.toml"),
        ("unrealnet-profiles", "aliengo.toml", ROOT / "profiles/aliengo.toml"),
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
    profiles_dir = sorted(p.name for p in (ROOT / "profiles").glob("*.toml"))
    if sorted(dig(cms.get("unrealnet-profiles", {}), "data") or {}) != profiles_dir:
        fail(f"ConfigMap unrealnet-profiles does not hold exactly profiles/{profiles_dir}")

    deps = by_kind.get("Deployment", {})
    base = tomls.get("deploy/unrealnet.toml")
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
                if "grpc" not in (c.get("readinessProbe") or {}) or "grpc" not in (c.get("livenessProbe") or {}):
                    fail(f"{where}: readiness/liveness are not gRPC probes")
                if dig(c, "startupProbe.httpGet.path") != "/readyz":
                    fail(f"{where}: startupProbe is not GET /readyz")
                lim = dig(c, "resources.limits") or {}
                if not lim.get("cpu") or not lim.get("memory"):
                    fail(f"{where}: no CPU/memory limits")
                env = {e["name"]: e.get("value", "") for e in c.get("env", [])}
                if base:
                    check_env_overrides(f"Deployment/{name}", env, base, known_env)
                if dig(d, "spec.template.metadata.labels")["app.kubernetes.io/component"] == "fleet":
                    fleet_exprs[name] = env.get("UNREALNET_ZENOH_ROBOTS", "*")
                    if spec.get("replicas") != 1:
                        fail(f"Deployment/{name}: a fleet group must have replicas: 1")
                    if dig(spec, "strategy.type") != "Recreate":
                        fail(f"Deployment/{name}: a fleet group must use strategy Recreate")
                    if env.get("UNREALNET_ZENOH_CONNECT", "").split(":")[0] != "tcp/zenohd":
                        fail(f"Deployment/{name}: does not connect to the zenohd Service")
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


def check_compose(tomls, known_env) -> None:
    rel = "deploy/docker-compose.yml"
    try:
        comp = load_yaml((DEPLOY / "docker-compose.yml").read_text())
    except YAMLError as e:
        fail(f"{rel}: {e}")
        return
    services = comp.get("services", {})
    for want in ("zenohd", "unrealnet", "robot"):
        if want not in services:
            fail(f"{rel}: no service {want}")
    for name, s in services.items():
        for v in s.get("volumes", []):
            src = v.split(":")[0]
            if src.startswith(".") and not (DEPLOY / src).exists():
                fail(f"{rel}: {name} mounts missing {src}")
        b = s.get("build")
        if b:
            ctx = (DEPLOY / b["context"]).resolve()
            if not (ctx / b["dockerfile"]).is_file():
                fail(f"{rel}: {name} builds missing {b['dockerfile']}")
        for dep, cond in (s.get("depends_on") or {}).items():
            if dep not in services:
                fail(f"{rel}: {name} depends on unknown {dep}")
            if cond.get("condition") == "service_healthy" and not services[dep].get("healthcheck"):
                fail(f"{rel}: {name} waits for {dep} to be healthy but it has no healthcheck")
        env = {k: str(v) for k, v in (s.get("environment") or {}).items()}
        if name == "unrealnet" and "deploy/unrealnet.toml" in tomls:
            check_env_overrides(f"compose service {name}", env, tomls["deploy/unrealnet.toml"], known_env)
    # The flags of the subcommands the services run exist in src/cli/.
    for name, s in services.items():
        cmd = s.get("command") or []
        if cmd and (ROOT / f"src/cli/{cmd[0]}.rs").exists():
            src = (ROOT / f"src/cli/{cmd[0]}.rs").read_text()
            flags = {"--" + f.replace("_", "-") for f in re.findall(r"#\[arg\(long[^\]]*\)\]\s*pub (\w+):", src)}
            bad = [c for c in cmd[1:] if c.startswith("--") and c.split("=")[0] not in flags]
            if bad:
                fail(f"{rel}: {name} runs `unrealnet {cmd[0]}` with flags src/cli/{cmd[0]}.rs lacks: {bad} (has {sorted(flags)})")
            else:
                ok(f"{rel}: {name}'s `unrealnet {' '.join(cmd)}` flags exist in src/cli/{cmd[0]}.rs")
        elif cmd and name != "zenohd":
            fail(f"{rel}: {name} runs `unrealnet {cmd[0]}`, which has no src/cli/{cmd[0]}.rs")
    hc = dig(services.get("unrealnet", {}), "healthcheck.test") or []
    image_hc = json.loads(re.search(r"HEALTHCHECK .*?CMD (\[.*?\])\n", (DEPLOY / "Dockerfile").read_text(), re.S).group(1))
    if hc[:1] != ["CMD"] or hc[1:] != image_hc:
        fail(f"{rel}: the unrealnet healthcheck differs from the Dockerfile's HEALTHCHECK")
    ok(f"{rel}: services {sorted(services)}, mounted files and build context exist, healthcheck = image's")


def dockerignore_allows(path: str, patterns: list[str]) -> bool:
    allowed = True
    for pat in patterns:
        neg = pat.startswith("!")
        p = pat[1:] if neg else pat
        p = p.rstrip("/")
        if p == "*" or path == p or path.startswith(p + "/"):
            allowed = neg
    return allowed


def check_dockerfile() -> None:
    text = (DEPLOY / "Dockerfile").read_text()
    versions = set(re.findall(r"ARG ORT_VERSION=(\S+)", text))
    code = rust_const("src/model/runtime.rs", "ORT_VERSION").strip('"')
    setup = re.search(r"^ORT_VERSION=(\S+)", (ROOT / "scripts/setup.sh").read_text(), re.M).group(1)
    if versions != {code} or setup != code:
        fail(f"ORT versions differ: Dockerfile {versions}, runtime.rs {code}, setup.sh {setup}")
    else:
        ok(f"Dockerfile ORT_VERSION {code} = src/model/runtime.rs = scripts/setup.sh")
    patterns = [ln.strip() for ln in (DEPLOY / "Dockerfile.dockerignore").read_text().splitlines()
                if ln.strip() and not ln.strip().startswith("#")]
    needed = set()
    for m in re.finditer(r"^COPY (?!--from)(\S+) ", text, re.M):
        if m.group(1) != ".":
            needed.add(m.group(1).rstrip("/"))
    needed |= {"Cargo.toml", "Cargo.lock", "build.rs", "src/lib.rs", "src/bin/unrealnet.rs"}
    for rs in (ROOT / "src").rglob("*.rs"):
        for inc in re.findall(r'include_(?:str|bytes)!\("([^"]+)"\)', rs.read_text()):
            needed.add(os.path.relpath((rs.parent / inc).resolve(), ROOT))
    cargo = tomllib.loads((ROOT / "Cargo.toml").read_text())
    for b in cargo.get("bench", []):
        needed.add(b.get("path", f"benches/{b['name']}.rs"))
    needed |= set(re.findall(r'"(proto/[^"]+\.proto)"', (ROOT / "build.rs").read_text()))
    bad = sorted(p for p in needed if not dockerignore_allows(p, patterns))
    missing = sorted(p for p in needed if not (ROOT / p).exists())
    if bad:
        fail(f"Dockerfile.dockerignore excludes what the build needs: {bad}")
    if missing:
        fail(f"the build needs files that do not exist: {missing}")
    for p in ("target", ".venv", "vendor/onnxruntime", ".git", "out", "training"):
        if dockerignore_allows(p, patterns):
            fail(f"Dockerfile.dockerignore lets {p} into the context")
    if not bad and not missing:
        ok(f"Dockerfile.dockerignore admits the {len(needed)} paths the build reads, keeps target/.venv/vendor/.git out")
    expose = set(re.search(r"^EXPOSE (.+)$", text, re.M).group(1).split())
    if expose != {"8080", "50051", "7447"}:
        fail(f"Dockerfile EXPOSE {expose}")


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
# Smoke test with the real binary


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http_get(port: int, path: str, timeout: float = 2.0) -> tuple[int, str]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=timeout) as r:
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
    lib = os.environ.get("UNREALNET_ORT_LIB") or str(ROOT / "vendor/onnxruntime/libonnxruntime.so.1.31.1")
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
    procs = []
    try:
        for name, manifest in (("unrealnet-fleet-a", "fleet.yaml"), ("unrealnet-fleet-b", "fleet.yaml"), ("unrealnet", "deployment.yaml")):
            env = env_of(manifest, name)
            if fleet_exprs and name.startswith("unrealnet-fleet-"):
                env["UNREALNET_ZENOH_ROBOTS"] = fleet_exprs[0 if name.endswith("-a") else 1]
            hp, gp = free_port(), free_port()
            env.update({
                "UNREALNET_HTTP_ADDR": f"127.0.0.1:{hp}", "UNREALNET_GRPC_ADDR": f"127.0.0.1:{gp}",
                "UNREALNET_ORT_LIB": lib, "UNREALNET_MODEL": str(ROOT / "models/unrealnet-v1.onnx"),
            })
            if env.get("UNREALNET_ZENOH_CONNECT"):
                env["UNREALNET_ZENOH_CONNECT"] = f"tcp/127.0.0.1:{zport}"  # the zenohd Service, here
            p = subprocess.Popen([str(binary), "serve", "--config", str(DEPLOY / "unrealnet.toml")],
                                 env={**os.environ, **env}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            procs.append(p)
            replicas[name] = (p, hp, gp)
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
            r = subprocess.run(["bash", "-c", health_cmd.replace("/8080", f"/{hp}")], capture_output=True, timeout=5)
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
            r = subprocess.run(["bash", "-c", health_cmd.replace("/8080", f"/{hp}")], capture_output=True, timeout=5)
            if r.returncode == 0:
                fail(f"smoke {name}: the HEALTHCHECK command passes with the service stopped")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        router.close()


# --------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--smoke", action="store_true", help="also run target/release/unrealnet with these configs")
    ap.add_argument("--no-tools", action="store_true", help="skip the external tools")
    ap.add_argument("--fleet-exprs", nargs=2, metavar=("A", "B"),
                    help="smoke: UNREALNET_ZENOH_ROBOTS of fleet-a and fleet-b instead of the manifests' values")
    a = ap.parse_args()
    schema, known_env = read_schema()
    tomls = check_tomls(schema, known_env)
    check_k8s(load_k8s(), tomls, known_env, schema)
    check_compose(tomls, known_env)
    check_dockerfile()
    check_zenoh_json5()
    if not a.no_tools:
        external_tools()
    if a.smoke:
        smoke(a.fleet_exprs)
    print()
    print(f"{len(failures)} failed, {len(notes)} skipped, {len(warnings)} warnings")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
