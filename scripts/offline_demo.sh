#!/usr/bin/env bash
# The offline pipeline on the real scans: build unrealnet, then compute the paper's
# mapping-baseline features and robot-specific traversability on the real
# scans in ../shared/data/real and generate a small training set from a
# procedural site, writing JSON, PNG heat maps and shards under out/demo.
set -euo pipefail
cd "$(dirname "$0")/.."
REAL="${UNREALNET_REAL_DATA:-../shared/data/real}"
OUT="${1:-out/demo}"
cargo build --release --quiet
BIN=target/release/unrealnet

# Ouster OS1-128 street frame: vehicle-mounted, so a 20 m grid at 10 cm
"$BIN" features --cloud "$REAL/ouster_os1_128_seq/frame0.bin" --extent-m 20 --cell-m 0.1 --out "$OUT/ouster_features"
for robot in spot aliengo; do
  for risk in 0.1 0.3; do
    "$BIN" traversability --features "$OUT/ouster_features" --robot "$robot" --risk "$risk" \
      --out "$OUT/ouster_${robot}_risk${risk}"
  done
done
# the deterministic Fankhauser/Chilian baseline for comparison
"$BIN" traversability --features "$OUT/ouster_features" --robot spot --method deterministic \
  --out "$OUT/ouster_spot_deterministic"

# indoor laser scan (scanner 1.28 m above the floor), the paper's 5 cm cells
"$BIN" features --cloud "$REAL/pcl_room_scan1.bin" --extent-m 14 --cell-m 0.05 --out "$OUT/room_features"
"$BIN" traversability --features "$OUT/room_features" --robot spot --out "$OUT/room_spot"

# training data: a procedural construction site, simulated OS1-64 scans through
# the paper's noising pipeline, shards + manifest, and the dataset figure
"$BIN" datagen --env procedural:0 --samples 64 --seed 1 --out "$OUT/datagen" --preview "$OUT/datagen_preview"

echo "done: open $OUT/*/*.png (heat maps, dataset figure) and $OUT/*/*.json (summaries)"
