#!/usr/bin/env bash
# Model 2.0: export the run, fit the sigma calibration on the calibration
# set, export again with it as models/unrealnet-v1.onnx, fit the
# traversability calibration into it, evaluate every test set (results and
# reliability diagrams) and the real Ouster frames, regenerate docs/results.md.
set -euo pipefail
RUN=${RUN:-runs/v2}
VERSION=${VERSION:-2.0.0}
PY=../.venv/bin/python
T=data/test2
REAL=../../shared/data/real
export UNREALNET_BIN=${UNREALNET_BIN:-target/release/unrealnet}
cd training
$PY -m unrealnet_train.export --checkpoint ../$RUN/checkpoint.pt --out ../$RUN/raw.onnx --model-version $VERSION \
    --name unrealnet-v1
$PY -m unrealnet_train.calibrate --model ../$RUN/raw.onnx --data ../data/calib2 --out ../$RUN/calib.json --no-progress
$PY -m unrealnet_train.export --checkpoint ../$RUN/checkpoint.pt --out ../models/unrealnet-v1.onnx \
    --model-version $VERSION --name unrealnet-v1 --sigma-scale ../$RUN/calib.json
# the traversability probability's isotonic map, fitted on the same calibration set with the
# scales applied, into the metadata (trav_calibration; weights untouched)
$PY -m unrealnet_train.trav_calibrate --model ../models/unrealnet-v1.onnx --data ../data/calib2 \
    --out ../docs/results/trav_calibration.json --write-metadata --no-progress
cd ..
RUN=$RUN training/scripts/evaluate_all.sh
