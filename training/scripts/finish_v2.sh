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
mkdir -p ../docs/results
evaluate() {  # name data-dir
  $PY -m unrealnet_train.evaluate --model ../models/unrealnet-v1.onnx --data "../$2" --out "../$RUN/eval/$1" \
      --threads 1 --no-progress > "../$RUN/eval_$1.log" 2>&1
  cp "../$RUN/eval/$1/results.json" "../docs/results/$1.json"
  cp "../$RUN/eval/$1/reliability.png" "../docs/results/$1_reliability.png"
}
mkdir -p ../$RUN/eval
for pair in "env0 env1" "env2 env3" "env4 env5" "heldout17 real_room" "interiors"; do
  for name in $pair; do
    case $name in interiors) dir=$T/interiors ;; *) dir=$T/$name ;; esac
    evaluate "$name" "$dir" &
  done
  wait
done
$PY -m unrealnet_train.real_frames --model ../models/unrealnet-v1.onnx \
    --frames $REAL/ouster_os1_128_seq/frame{0,1,2}.bin --poses $REAL/ouster_os1_128_seq/poses_kitti.txt \
    --out ../$RUN/eval/real_frames
cp ../$RUN/eval/real_frames/real_frames.json ../docs/results/real_frames.json
args=()
for name in env0 env1 env2 env3 env4 env5 heldout17 real_room interiors; do args+=(--results "$name=../docs/results/$name.json"); done
$PY -m unrealnet_train.report "${args[@]}" --real-frames ../docs/results/real_frames.json \
    --notes ../docs/results_notes.md --out ../docs/results.md
