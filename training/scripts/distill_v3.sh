#!/usr/bin/env bash
# Model 2.3 (issue 30): distils the shipped model 2.2.0 (the teacher) into a
# student whose every UNet convolution is depthwise-separable: 2.2.0's
# separable layers (down1, up3, up4, heads) are copied, the five full 3x3
# convolutions left (down2, down3, down4 at 35^2 .. 8^2, up1, up2) start as
# their rank-1 factors. Data: the model-2.0 training shards of phases 2 and
# 3, regenerated from their seeds if missing (a few minutes). CPU only: 10
# min layer by layer, then 60 min end to end with a quarter of the inputs
# synthetic dense lattice scenes from the start (2.2.0 needed a separate
# phase for them). Then training/scripts/finish_distill.sh with
# RUN=runs/distill/sep9 VERSION=2.3.0. Run from the repository root.
set -euo pipefail
RUN=${RUN:-runs/distill/sep9}
MINUTES=${MINUTES:-60}
TEACHER=${TEACHER:-models/unrealnet-v1.onnx}
source training/scripts/distill_prepare.sh
../.venv/bin/python -m unrealnet_train.distill --teacher "../$RUN/teacher.onnx" --data ../data/v2b ../data/v2c \
    --out "../$RUN" --separable down1,down2,down3,down4,up1,up2,up3,up4,heads --local-minutes 10 \
    --max-minutes "$MINUTES" --lattice-share 0.25 --val-samples 48 --val-every 400 --no-progress ${EXTRA:-}
