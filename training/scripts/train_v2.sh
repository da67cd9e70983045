#!/usr/bin/env bash
# Model 2.0: a fresh run warm-started from the committed 1.x model (its ONNX
# initializers hold every weight; see unrealnet_train.warmstart), on the
# phase-1 data. Later phases resume it with added data (docs/training.md).
set -euo pipefail
RUN=${RUN:-runs/v2}
MINUTES=${MINUTES:-45}
.venv/bin/python -m unrealnet_train.train --data data/v2a/env{0..11} --out "$RUN" --epochs 40 --batch-size 8 \
    --threads 1 --workers 1 --bf16 --lr 5e-4 --warmup-steps 100 --max-minutes "$MINUTES" \
    --init-onnx models/unrealnet-v1.onnx --no-progress
