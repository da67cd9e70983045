#!/usr/bin/env bash
# Model 2.2 (issue 30): distils the shipped model (2.1.0, the teacher) into
# a student whose 3x3 convolutions at the 140^2 and 70^2 levels, the last
# decoder level (35^2) and the heads are depthwise-separable. Data: the
# model-2.0 training shards of phases 2 and 3 (every simulated sensor,
# training environments and interiors), regenerated from their seeds if
# missing (a few minutes). CPU only: 10 min layer by layer, then 65 min end
# to end (RUN/phase2), then 14 min more with a quarter of the inputs
# synthetic dense lattice scenes (RUN: the shipped 2.2.0's checkpoint).
# Then training/scripts/finish_distill.sh. Run from the repository root.
set -euo pipefail
RUN=${RUN:-runs/distill/sep4}
MINUTES=${MINUTES:-65}
TEACHER=${TEACHER:-models/unrealnet-v1.onnx}
source training/scripts/distill_prepare.sh
../.venv/bin/python -m unrealnet_train.distill --teacher "../$RUN/teacher.onnx" --data ../data/v2b ../data/v2c \
    --out "../$RUN/phase2" --separable down1,up3,up4,heads --local-minutes 10 --max-minutes "$MINUTES" \
    --val-samples 48 --val-every 200 --no-progress ${EXTRA:-}
../.venv/bin/python -m unrealnet_train.distill --teacher "../$RUN/teacher.onnx" --data ../data/v2b ../data/v2c \
    --out "../$RUN" --init-checkpoint "../$RUN/phase2/checkpoint.pt" --lattice-share 0.25 --lr 1e-4 \
    --warmup-steps 20 --max-minutes 14 --val-samples 48 --val-every 400 --no-progress
