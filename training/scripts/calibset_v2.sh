#!/usr/bin/env bash
# Model 2.0 calibration set (the validation data the sigma scales are fitted
# on): new poses of the training distribution that no run trains on: the 12
# training environments' training regions, the 12 training interiors and
# the 12 crowded ones, every simulated sensor, heights 0.3-2.0 m.
set -euo pipefail
BIN=${UNREALNET_BIN:-target/release/unrealnet}
OUT=${OUT:-data/calib2}
SENSORS=os1-128,os1-64,os0-128,vlp16,xt32,mid360
for s in $(seq 0 11); do
  "$BIN" datagen --env procedural:$s --samples 16 --seed $((900 + s)) --split train --env-id $s \
      --sensor $SENSORS --columns 1024 --threads 2 --out "$OUT/env$s"
done
for s in $(seq 100000 100011); do
  "$BIN" datagen --env procedural:$s --samples 8 --seed $((s - 98500)) --split all --env-id $((s - 99800)) \
      --sensor $SENSORS --columns 1024 --threads 2 --out "$OUT/env$s"
done
# the crowded interiors of datagen_crowded.sh (issue 28)
for s in $(seq 300000 300011); do
  "$BIN" datagen --env procedural:$s --samples 8 --seed $((s - 293500)) --split all --env-id $((s - 299700)) \
      --sensor $SENSORS --columns 1024 --threads 2 --out "$OUT/env$s"
done
