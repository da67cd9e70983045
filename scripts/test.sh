#!/usr/bin/env bash
# The README's test command: sets up what the tests need (ONNX Runtime library,
# .venv with the training package and the Python client), then runs the Rust
# tests and the Python tests (training package incl. the Rust/Python parity
# tests, and the client against a real server).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --python
cargo test --all-targets
# the Python tests drive the debug binary that cargo test just built
export UNREALNET_BIN="$PWD/target/debug/unrealnet"
PYTESTS=(training/tests)
[ -d clients/python/tests ] && PYTESTS+=(clients/python/tests)
.venv/bin/python -m pytest -q "${PYTESTS[@]}"
