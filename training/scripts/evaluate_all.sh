#!/usr/bin/env bash
# Evaluates the shipped models/unrealnet-v1.onnx on every test set (results
# and reliability diagrams into docs/results/) and on the real Ouster frames,
# and regenerates docs/results.md: the end of finish_v2.sh, on its own for a
# model file whose graph changed but whose weights did not (issue 30).
# Run from the repository root; RUN (default runs/eval) keeps the logs.
set -euo pipefail
RUN=${RUN:-runs/eval}
PY=../.venv/bin/python
T=data/test2
REAL=../../shared/data/real
export UNREALNET_BIN=${UNREALNET_BIN:-target/release/unrealnet}
cd training
mkdir -p ../docs/results
evaluate() {  # name data-dir
  $PY -m unrealnet_train.evaluate --model ../models/unrealnet-v1.onnx --data "../$2" --out "../$RUN/eval/$1" \
      --threads 1 --no-progress > "../$RUN/eval_$1.log" 2>&1
  cp "../$RUN/eval/$1/results.json" "../docs/results/$1.json"
  cp "../$RUN/eval/$1/reliability.png" "../docs/results/$1_reliability.png"
}
mkdir -p ../$RUN/eval
for pair in "env0 env1" "env2 env3" "env4 env5" "heldout17 real_room" "interiors crowded"; do
  for name in $pair; do
    evaluate "$name" "$T/$name" &
  done
  wait
done
$PY -m unrealnet_train.real_frames --model ../models/unrealnet-v1.onnx \
    --frames $REAL/ouster_os1_128_seq/frame{0,1,2}.bin --poses $REAL/ouster_os1_128_seq/poses_kitti.txt \
    --out ../$RUN/eval/real_frames
cp ../$RUN/eval/real_frames/real_frames.json ../docs/results/real_frames.json
args=()
for name in env0 env1 env2 env3 env4 env5 heldout17 real_room interiors crowded; do args+=(--results "$name=../docs/results/$name.json"); done
$PY -m unrealnet_train.report "${args[@]}" --real-frames ../docs/results/real_frames.json \
    --notes ../docs/results_notes.md --out ../docs/results.md
