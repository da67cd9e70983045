"""Starts a real `unrealnet serve` for the session and points the tests at it.

The binary: $UNREALNET_BIN, else <repo>/target/debug/unrealnet, else
<repo>/target/release/unrealnet. It runs with cwd = the repository root so
that it finds models/unrealnet-v1.onnx and vendor/onnxruntime itself.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
import urllib.request
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
OUSTER = REPO.parent / "shared" / "data" / "real" / "ouster_os1_128_seq"
#: The Ouster frames span tens of metres; scaled by this, thousands of
#: points fall on the model's 7 m grid.
OUSTER_SCALE = 0.25
READY_TIMEOUT_S = 90.0


def find_binary() -> Path | None:
    env = os.environ.get("UNREALNET_BIN")
    if env:
        return Path(env)
    for profile in ("debug", "release"):
        p = REPO / "target" / profile / "unrealnet"
        if p.is_file():
            return p
    return None


def free_ports(n: int) -> list[int]:
    """n distinct free TCP ports on 127.0.0.1 (bound together, then closed)."""
    with ExitStack() as stack:
        socks = [stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) for _ in range(n)]
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]


@dataclass
class Server:
    grpc_addr: str
    http_url: str
    zenoh_endpoint: str
    log_path: Path

    def log_tail(self, n: int = 4000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-n:]
        except OSError:
            return ""


def _ready(url: str) -> bool:
    try:
        with urllib.request.urlopen(url + "/readyz", timeout=1.0) as r:
            return r.status == 200
    except OSError:
        return False


@contextmanager
def run_server(srv: Server, args: list[str], describe: str = ""):
    """`unrealnet <args>` (cwd = the repository) logging to srv.log_path,
    until /readyz answers; stopped on exit. `describe` goes into a failure
    message (e.g. the config file's text)."""
    binary = find_binary()
    if binary is None or not binary.is_file():
        pytest.skip(f"no unrealnet binary (set UNREALNET_BIN or build {REPO / 'target/debug/unrealnet'})")
    cmd = [str(binary), *args]
    with open(srv.log_path, "wb") as log:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not _ready(srv.http_url):
            if proc.poll() is not None:
                pytest.fail(f"`{' '.join(cmd)}` exited with {proc.returncode}{describe}:\n{srv.log_tail()}")
            if time.monotonic() > deadline:
                pytest.fail(f"the server was not ready after {READY_TIMEOUT_S} s:\n{srv.log_tail()}")
            time.sleep(0.1)
        yield srv
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory):
    http_port, grpc_port, zenoh_port = free_ports(3)
    log_path = tmp_path_factory.mktemp("unrealnet") / "serve.log"
    srv = Server(f"127.0.0.1:{grpc_port}", f"http://127.0.0.1:{http_port}", f"tcp/127.0.0.1:{zenoh_port}", log_path)
    args = [
        "serve",
        "--http-addr", f"127.0.0.1:{http_port}",
        "--grpc-addr", srv.grpc_addr,
        "--zenoh-listen", srv.zenoh_endpoint,
    ]
    with run_server(srv, args) as running:
        yield running


@pytest.fixture
def client(server: Server):
    from unrealnet_client import Client

    with Client(server.grpc_addr, timeout=60.0) as c:
        c.wait_ready(10)
        yield c


def _ouster_frame(i: int = 0) -> np.ndarray:
    path = OUSTER / f"frame{i}.bin"
    if not path.is_file():
        pytest.skip(f"missing test data {path}")
    raw = np.fromfile(path, dtype=np.float32).reshape(-1, 4)  # x, y, z, intensity
    return np.ascontiguousarray(raw[:, :3] * OUSTER_SCALE)


@pytest.fixture(scope="session")
def ouster():
    """``ouster(i)``: frame i of the real Ouster OS1-128 sequence, float32
    ``[n, 3]``, xyz scaled by OUSTER_SCALE."""
    cache: dict = {}

    def frame(i: int = 0) -> np.ndarray:
        if i not in cache:
            cache[i] = _ouster_frame(i)
        return cache[i].copy()

    return frame


def _wait_for(pred, timeout: float = 15.0, interval: float = 0.05):
    end = time.monotonic() + timeout
    value = pred()
    while not value and time.monotonic() < end:
        time.sleep(interval)
        value = pred()
    return value


@pytest.fixture(scope="session")
def wait_for():
    """``wait_for(pred, timeout)``: polls pred() until it returns something
    truthy; returns that (or the last value)."""
    return _wait_for
