#!/usr/bin/env bash
# The calibration set's folders by kind, as hard links into DIR/sites,
# DIR/interiors and DIR/crowded (seeds below 100000, 100000-299999, 300000 on),
# for trav_calibrate --source DIR/KIND share=F. Run from the repository root.
#   bash training/scripts/calib_groups.sh DIR [CALIB (default data/calib2)]
set -euo pipefail
G=${1:?usage: calib_groups.sh DIR [CALIB]}
CALIB=${2:-data/calib2}
rm -rf "$G" && mkdir -p "$G/sites" "$G/interiors" "$G/crowded"
for d in "$CALIB"/env*; do
  i=${d##*/env}
  if [ "$i" -ge 300000 ]; then g=crowded; elif [ "$i" -ge 100000 ]; then g=interiors; else g=sites; fi
  cp -al "$d" "$G/$g/"
done
