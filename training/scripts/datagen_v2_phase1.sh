#!/usr/bin/env bash
# Model 2.0, phase 1 training data: sensor heights 0.3-2.0 m (DatasetParams
# default), Ouster OS1-128 at 1024 columns; the 12 training environments'
# training regions and 24 more layouts over their whole footprint. Seeds fix
# every pose and all noise: re-running gives the same shards.
set -euo pipefail
BIN=${UNREALNET_BIN:-target/release/unrealnet}
OUT=${OUT:-data/v2a}
for s in $(seq 0 11); do
  "$BIN" datagen --env procedural:$s --samples 200 --seed $((600 + s)) --split train --env-id $s \
      --sensor os1-128 --columns 1024 --threads 2 --out "$OUT/env$s"
done
for s in $(seq 18 41); do
  "$BIN" datagen --env procedural:$s --samples 100 --seed $((700 + s)) --split all --env-id $s \
      --sensor os1-128 --columns 1024 --threads 2 --out "$OUT/env$s"
done
