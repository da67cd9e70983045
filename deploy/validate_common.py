"""What every part of the deploy validator shares (deploy/validate.py is the
entry point): the YAML loader, the repository's paths, the facts kept by
hand, and the report (ok / FAIL / skip / WARN lines and their counts)."""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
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

# UNREALNET_* variables the binary reads outside the Config, so
# `unrealnet config env` does not list them (and `config check --env`
# refuses them): the ONNX Runtime library's path (src/model/runtime.rs) and
# JSON log lines (src/logging.rs). Kept here by hand.
NON_CONFIG_ENV = {"UNREALNET_ORT_LIB", "UNREALNET_LOG_FORMAT"}

# Optional fields whose default is "not set" (`Option::None` in
# src/config.rs), so `unrealnet config defaults` cannot print them: their
# TOML type, kept here by hand. `config check` still parses and validates
# the files that set them.
OPTIONAL_KEYS = {
    ("state", "dir"): "/var/lib/unrealnet",
    ("model", "sha256"): "0" * 64,
    ("robot_defaults", "base_frame"): "base_link",
    ("robot_defaults", "sensor_frame"): "lidar",
    ("robot_defaults", "base_from_sensor"): {"translation_m": [0.0, 0.0, 0.0]},
    ("zenoh", "config_file"): "/etc/unrealnet/zenoh-listener.json5",
}

# Secret files the configs name (auth.tokens_file, tls.*_file): not in the
# repository, so `config check` runs with stand-ins made at start
# (make_standins) passed as these variables.
SECRET_ENV = ("UNREALNET_AUTH_TOKENS_FILE", "UNREALNET_TLS_CERT_FILE", "UNREALNET_TLS_KEY_FILE")
STANDIN_ADMIN_TOKEN = "validate-py-admin-token"
standins: dict[str, str] = {}

failures: list[str] = []
notes: list[str] = []
warnings: list[str] = []
passes = [0]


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
    passes[0] += 1
    print(f"ok   {msg}")


def skip(msg: str) -> None:
    notes.append(msg)
    print(f"skip {msg}")


def rel(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def setup_ort_version() -> str | None:
    m = re.search(r"^ORT_VERSION=(\S+)", (ROOT / "scripts/setup.sh").read_text(), re.M)
    return m.group(1) if m else None
