#!/usr/bin/env bash
# The traversability map of the shipped model (issue 28, model 2.4.1):
# p computed with the features taken as comonotone (min_f Phi_f, not the
# paper's product; docs/results_notes.md "Features that fail together"),
# an isotonic map on data/calib2 that only lowers p, the calibration set's
# folders weighted by kind as model 2.4.0's last stage trained (sites 18 %,
# interiors 27 %, crowded 55 %). Metadata only: the weights stay 2.4.0's.
#   bash training/scripts/recalibrate_comonotone.sh   (from the repo root)
set -euo pipefail
MODEL=${MODEL:-models/unrealnet-v1.onnx}
G=${G:-runs/calib_groups}
bash training/scripts/calib_groups.sh "$G"
cd training
../.venv/bin/python -m unrealnet_train.trav_calibrate --model "../$MODEL" \
    --source "../$G/sites" share=0.18 --source "../$G/interiors" share=0.27 --source "../$G/crowded" share=0.55 \
    --dependence comonotone --lowers-only --model-version 2.4.1 \
    --fitted-on "data/calib2 (384 samples, never a test set) by kind: sites 18 %, interiors 27 %, crowded 55 % of the weight; critical values as evaluate (seed 0)" \
    --out ../docs/results/trav_calibration.json --write-metadata --no-progress
