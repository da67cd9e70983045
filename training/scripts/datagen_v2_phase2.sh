#!/usr/bin/env bash
# Model 2.0, phase 2 training data: every simulated sensor (each sample picks
# one from its own rng), sensor heights 0.3-2.0 m, the ground truth whose
# height cap follows the local floor; the 12 training environments' training
# regions. Seeds fix every pose, sensor and all noise.
set -euo pipefail
BIN=${UNREALNET_BIN:-target/release/unrealnet}
OUT=${OUT:-data/v2b}
SENSORS=os1-128,os1-64,os0-128,vlp16,xt32,mid360
for s in $(seq 0 11); do
  "$BIN" datagen --env procedural:$s --samples 150 --seed $((800 + s)) --split train --env-id $s \
      --sensor $SENSORS --columns 1024 --threads 2 --out "$OUT/env$s"
done
