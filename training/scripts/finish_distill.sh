#!/usr/bin/env bash
# Model 2.2 from a distillation run (training/scripts/distill_v2.sh): export
# (graph 1), fit the sigma calibration on the calibration set, export again
# with it, rebuild as graph 2 (fast_graph, checked against graph 1 on the
# real frames), fit the traversability calibration into it. Writes
# RUN/unrealnet-v1.onnx; it becomes the shipped model only when copied to
# models/ (then training/scripts/evaluate_all.sh regenerates docs/results.md).
set -euo pipefail
RUN=${RUN:-runs/distill/sep4}
VERSION=${VERSION:-2.2.0}
PY=../.venv/bin/python
export UNREALNET_BIN=${UNREALNET_BIN:-target/release/unrealnet}
cd training
$PY -m unrealnet_train.export --checkpoint ../$RUN/checkpoint.pt --out ../$RUN/raw.onnx --model-version $VERSION \
    --name unrealnet-v1 > ../$RUN/export_raw.log
$PY -m unrealnet_train.calibrate --model ../$RUN/raw.onnx --data ../data/calib2 --out ../$RUN/calib.json --no-progress
$PY -m unrealnet_train.export --checkpoint ../$RUN/checkpoint.pt --out ../$RUN/graph1.onnx \
    --model-version $VERSION --name unrealnet-v1 --sigma-scale ../$RUN/calib.json > ../$RUN/export.log
$PY -m unrealnet_train.fast_graph --model ../$RUN/graph1.onnx --out ../$RUN/unrealnet-v1.onnx
$PY -m unrealnet_train.trav_calibrate --model ../$RUN/unrealnet-v1.onnx --data ../data/calib2 \
    --out ../$RUN/trav_calibration.json --write-metadata --no-progress
