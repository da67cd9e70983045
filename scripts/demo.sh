#!/usr/bin/env bash
# The main job on embedded defaults: fetch the ONNX Runtime library (from the
# PyPI wheel), build unrealnet, and run `unrealnet demo`: the server with the
# shipped model, a simulated robot publishing clouds and poses over Zenoh at
# 10 Hz, and a planner asking for cost maps. Open http://127.0.0.1:8080/ while
# it runs. DURATION (seconds, default 60; 0 = until Ctrl-C).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --quiet
DURATION="${DURATION:-60}"
if [ "$DURATION" = "0" ]; then
  exec target/release/unrealnet demo "$@"
fi
exec target/release/unrealnet demo --duration "$DURATION" "$@"
