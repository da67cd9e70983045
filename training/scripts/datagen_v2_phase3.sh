#!/usr/bin/env bash
# Model 2.0, phase 3 training data: the interior kinds (procedural seeds from
# 100000: office, apartment, plant room), twelve layouts over their whole
# footprint, every simulated sensor, sensor heights 0.3-2.0 m under the
# headroom rule. Seeds 100020-100022 stay held out for testing.
set -euo pipefail
BIN=${UNREALNET_BIN:-target/release/unrealnet}
OUT=${OUT:-data/v2c}
SENSORS=os1-128,os1-64,os0-128,vlp16,xt32,mid360
for s in $(seq 100000 100011); do
  "$BIN" datagen --env procedural:$s --samples 120 --seed $((s - 99000)) --split all --env-id $((s - 99800)) \
      --sensor $SENSORS --columns 1024 --threads 2 --out "$OUT/env$s"
done
