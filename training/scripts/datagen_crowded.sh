#!/usr/bin/env bash
# Crowded interiors (issue 28): twelve layouts of the crowded interior seeds
# (300000-300011: office, apartment, plant room, each with a crowding factor
# drawn from the seed, `unrealnet_sim::env::crowding`), 150 samples each over
# their whole footprint, every simulated sensor, sensor heights 0.3-2.0 m
# under the headroom rule. Seeds 300020-300022 stay held out for testing.
# FIRST and LAST pick other layouts (finetune_crowded.sh: data/v2f, 300030-
# 300053); a layout whose folder exists is skipped.
set -euo pipefail
BIN=${UNREALNET_BIN:-target/release/unrealnet}
OUT=${OUT:-data/v2e}
FIRST=${FIRST:-300000}
LAST=${LAST:-300011}
SENSORS=os1-128,os1-64,os0-128,vlp16,xt32,mid360
for s in $(seq "$FIRST" "$LAST"); do
  [ -d "$OUT/env$s" ] && continue
  "$BIN" datagen --env procedural:$s --samples 150 --seed $((s - 295000)) --split all --env-id $((s - 299700)) \
      --sensor $SENSORS --columns 1024 --threads 2 --out "$OUT/env$s"
done
