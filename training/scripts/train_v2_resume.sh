#!/usr/bin/env bash
# Model 2.0: resume runs/v2 with more data folders (the checkpoint's first,
# then the added ones join the training split), a new warm-up + cosine cycle
# from $LR over $MINUTES minutes, float32 (this CPU has no AMX: bfloat16
# convolutions fall to PyTorch's slow path, 4x slower than float32).
set -euo pipefail
RUN=${RUN:-runs/v2}
MINUTES=${MINUTES:-40}
LR=${LR:-4e-4}
DATA=${DATA:-"data/v2a/env{0..11} data/v2a/env{18..41}"}
eval ".venv/bin/python -m unrealnet_train.train --data $DATA --out $RUN --epochs 60 --batch-size 8 \
    --threads 1 --workers 1 --resume --restart-lr $LR --warmup-steps 50 --max-minutes $MINUTES --no-progress"
