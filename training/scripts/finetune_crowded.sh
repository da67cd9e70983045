#!/usr/bin/env bash
# Model 2.4.0 (issue 28): 2.3.0 fine-tuned on the label NLL with crowded
# interiors added, float32 on this machine's 2-core CPU, in two stages:
#   1. 6 passes over data/v2b, v2c, v2d and v2e (6,240 samples, 29 % crowded),
#      lr 1e-4, warm-up + cosine (18 minutes);
#   2. from stage 1's model, 4 passes with data/v2f added (9,840 samples, 55 %
#      crowded), the same schedule (21 minutes);
# then export, sigma calibration, graph 3 (finish_distill.sh), and the
# traversability map fitted again on data/calib2 weighted to stage 2's
# training mix: construction sites 18 %, interiors 27 %, crowded interiors
# 55 %. Regenerates missing data folders from their seeds. Run from the
# repository root (a git checkout: the warm start is read from its history,
# or give INIT=FILE, relative to the root); writes $RUN/unrealnet-v1.onnx (copy it to models/, then
# evaluate_all.sh).
set -euo pipefail
RUN=${RUN:-runs/crowded}
mkdir -p "$RUN"
# the warm start: model 2.3.0, from the commit before 2.4.0 replaced it
if [ -z "${INIT:-}" ]; then
  INIT=$RUN/unrealnet-2.3.0.onnx
  git show f54500b:models/unrealnet-v1.onnx > "$INIT"
fi
SENSORS=os1-128,os1-64,os0-128,vlp16,xt32,mid360
export UNREALNET_BIN=${UNREALNET_BIN:-target/release/unrealnet}
[ -d data/v2b ] || OUT=data/v2b bash training/scripts/datagen_v2_phase2.sh
[ -d data/v2c ] || OUT=data/v2c bash training/scripts/datagen_v2_phase3.sh
OUT=data/v2e bash training/scripts/datagen_crowded.sh
OUT=data/v2f FIRST=300030 LAST=300053 bash training/scripts/datagen_crowded.sh  # 24 more layouts
[ -d data/calib2/env300011 ] || OUT=data/calib2 bash training/scripts/calibset_v2.sh
for s in $(seq 100012 100019); do  # data/v2d: the layouts of issue 28's second interior fine-tune
  [ -d data/v2d/env$s ] || "$UNREALNET_BIN" datagen --env procedural:$s --samples 150 --seed $((s - 97000)) \
      --split all --env-id $((s - 99800)) --sensor $SENSORS --columns 1024 --threads 2 --out data/v2d/env$s
done
cd training
train() {  # out init epochs data...
  local out=$1 init=$2 epochs=$3; shift 3
  ../.venv/bin/python -m unrealnet_train.train --data "$@" --out "../$out" --init-onnx "../$init" --lr 1e-4 \
      --epochs "$epochs" --batch-size 8 --threads 2 --workers 0 --warmup-steps 50 --max-minutes 26 \
      --seed 0 --no-progress
}
train "$RUN/stage1" "$INIT" 6 ../data/v2b ../data/v2c ../data/v2d ../data/v2e
cd ..
RUN=$RUN/stage1 VERSION=2.4.0 bash training/scripts/finish_distill.sh
cd training
train "$RUN" "$RUN/stage1/unrealnet-v1.onnx" 4 ../data/v2b ../data/v2c ../data/v2d ../data/v2e ../data/v2f
cd ..
RUN=$RUN VERSION=2.4.0 bash training/scripts/finish_distill.sh
# the calibration set's folders by kind (hard links), weighted as stage 2 trained
G=$RUN/calib_groups
bash training/scripts/calib_groups.sh "$G"
cd training
../.venv/bin/python -m unrealnet_train.trav_calibrate --model "../$RUN/unrealnet-v1.onnx" \
    --source "../$G/sites" share=0.18 --source "../$G/interiors" share=0.27 --source "../$G/crowded" share=0.55 \
    --out "../$RUN/trav_calibration.json" --write-metadata --no-progress
