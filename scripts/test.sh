#!/usr/bin/env bash
# The README's test command: sets up what the tests need (ONNX Runtime library,
# .venv with the training package and the Python client), then runs the Rust
# tests and the Python tests (training package incl. the Rust/Python parity
# tests, and the client against a real server).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --python
# the layers: no import circle in any crate or Python package, no file over
# 1,000 lines, the top crate small (issue 26)
python3 scripts/check_layers.py
cargo test --workspace --all-targets
# the Python tests drive the debug binary that cargo test just built
export UNREALNET_BIN="$PWD/target/debug/unrealnet"
PYTESTS=(training/tests)
[ -d clients/python/tests ] && PYTESTS+=(clients/python/tests)
.venv/bin/python -m pytest -q "${PYTESTS[@]}"
# the web view in headless Chromium against a running demo (.ci/run installs
# Debian's chromium; elsewhere: apt-get install chromium)
if command -v chromium >/dev/null; then
  bash scripts/webview_check.sh target/debug/unrealnet out/web_view.png
else
  echo "note: web view check not run: chromium is not installed (apt-get install chromium)"
fi
