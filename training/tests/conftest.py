"""Shared fixtures: the `unrealnet` binary, tiny datagen shards, a tiny run.

Torch uses one thread in tests (the reference machine has two cores).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[2]


def find_unrealnet_bin() -> Path | None:
    """`$UNREALNET_BIN`, else target/release/unrealnet, else target/debug/unrealnet
    (relative to the repository root)."""
    env = os.environ.get("UNREALNET_BIN")
    if env:
        return Path(env)
    for p in (REPO_ROOT / "target" / "release" / "unrealnet", REPO_ROOT / "target" / "debug" / "unrealnet"):
        if p.is_file() and os.access(p, os.X_OK):
            return p
    return None


def find_shared(*parts: str) -> Path | None:
    """A file of the shared data folder (`../shared` next to the repository,
    or `shared/` inside it)."""
    for base in (REPO_ROOT.parent / "shared", REPO_ROOT / "shared"):
        p = base.joinpath(*parts)
        if p.exists():
            return p
    return None


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def unrealnet_bin() -> Path:
    b = find_unrealnet_bin()
    if b is None or not b.is_file():
        pytest.skip("the unrealnet binary is missing: build it (cargo build --release) or set UNREALNET_BIN")
    return b


def run_datagen(binary: Path, out: Path, *extra: str, seed: int = 1, samples: int = 4, env: str = "procedural:3"):
    cmd = [str(binary), "datagen", "--env", env, "--samples", str(samples), "--seed", str(seed), "--out", str(out),
           "--env-size-m", "10", "--threads", "1", *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
    return out


@pytest.fixture(scope="session")
def tiny_data(unrealnet_bin, tmp_path_factory) -> Path:
    """4 samples of a 10 m procedural environment (`procedural:3`), one shard."""
    return run_datagen(unrealnet_bin, tmp_path_factory.mktemp("tiny") / "env0")


@pytest.fixture(scope="session")
def tiny_dataset(tiny_data):
    from unrealnet_train.data import load_shards

    return load_shards([tiny_data])


@pytest.fixture(scope="session")
def tiny_run(tiny_data, tmp_path_factory) -> Path:
    """A run folder trained for 2 steps on the tiny data (checkpoint + summary)."""
    from unrealnet_train import train

    run = tmp_path_factory.mktemp("run")
    train.main(["--data", str(tiny_data), "--out", str(run), "--epochs", "1", "--batch-size", "2",
                "--threads", "1", "--val-fraction", "0.25", "--log-every", "1", "--no-progress",
                "--warmup-steps", "1"])
    return run
