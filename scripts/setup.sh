#!/usr/bin/env bash
# Fetches what unrealnet needs at run time, from the package registries only:
#  * the ONNX Runtime shared library, from the PyPI wheel onnxruntime==1.31.1
#    (the version the `ort` crate is pinned to), into vendor/onnxruntime/;
#  * with --python: a virtual environment .venv with the training package and
#    the Python client (torch, onnxruntime, grpcio, eclipse-zenoh, ...).
# Safe to re-run: finished steps are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
ORT_VERSION=1.31.1
LIB=vendor/onnxruntime/libonnxruntime.so.$ORT_VERSION
PY=${PYTHON:-python3}

if [ ! -f "$LIB" ]; then
  echo "== ONNX Runtime $ORT_VERSION (from the PyPI wheel)"
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  "$PY" -m pip download --quiet --no-deps --only-binary=:all: --dest "$tmp" "onnxruntime==$ORT_VERSION"
  wheel=$(ls "$tmp"/onnxruntime-*.whl)
  mkdir -p vendor/onnxruntime
  "$PY" - "$wheel" "$LIB" <<'PYEOF'
import sys, zipfile, shutil
wheel, dest = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(wheel) as z:
    name = next(n for n in z.namelist() if n.endswith("capi/" + dest.rsplit("/", 1)[1]))
    with z.open(name) as src, open(dest, "wb") as out:
        shutil.copyfileobj(src, out)
PYEOF
  echo "   -> $LIB"
fi

if [ "${1:-}" = "--python" ]; then
  echo "== Python environment .venv"
  [ -d .venv ] || "$PY" -m venv .venv
  .venv/bin/pip install --quiet --upgrade pip
  .venv/bin/pip install --quiet -e "training[test]"
  [ -d clients/python ] && .venv/bin/pip install --quiet -e "clients/python[test]"
  echo "   -> .venv"
fi
