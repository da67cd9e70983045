#!/usr/bin/env bash
# Model 2.0 test sets (with the mapping baseline stored): the spatially
# held-out test regions of training environments 0-5, the held-out
# procedural environment 17 and the real interior scan (no crop flag: the
# ground truth's cap follows the local floor), every simulated sensor, sensor
# heights 0.3-2.0 m. Seeds as for 1.x; the poses differ from 1.x's sets
# because the height range and the sensor draw changed.
set -euo pipefail
BIN=${UNREALNET_BIN:-target/release/unrealnet}
OUT=${OUT:-data/test2}
SENSORS=os1-128,os1-64,os0-128,vlp16,xt32,mid360
for s in 0 1 2 3 4 5; do
  "$BIN" datagen --env procedural:$s --samples 48 --seed 1000$s --split test --env-id $s \
      --sensor $SENSORS --columns 1024 --baseline --threads 2 --out "$OUT/env$s"
done
"$BIN" datagen --env procedural:17 --samples 64 --seed 1017 --split all --env-id 17 \
    --sensor $SENSORS --columns 1024 --baseline --threads 2 --out "$OUT/heldout17"
"$BIN" datagen --env ../shared/data/real/pcl_room_scan1.bin --samples 64 --seed 2001 --split all --env-id 100 \
    --sensor $SENSORS --columns 1024 --baseline --threads 2 --out "$OUT/real_room"
# held-out interiors (one layout of each interior kind, never trained on)
for s in 100020 100021 100022; do
  "$BIN" datagen --env procedural:$s --samples 24 --seed $((s - 98000)) --split all --env-id $((s - 99800)) \
      --sensor $SENSORS --columns 1024 --baseline --threads 2 --out "$OUT/interiors/env$s"
done
# held-out crowded interiors (training/scripts/datagen_crowded.sh trains on 300000-300011)
for s in 300020 300021 300022; do
  "$BIN" datagen --env procedural:$s --samples 24 --seed $((s - 294000)) --split all --env-id $((s - 299700)) \
      --sensor $SENSORS --columns 1024 --baseline --threads 2 --out "$OUT/crowded/env$s"
done
