#!/usr/bin/env python3
"""Predict the learned features of one KITTI-style cloud file and print
per-feature medians.

    python examples/predict_file.py cloud.bin                     # x, y, z, intensity float32
    python examples/predict_file.py frame0.bin --scale 0.25 --address 127.0.0.1:50051
"""

import argparse
import sys

import numpy as np

from unrealnet_client import Client, UnrealnetError


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("path", help="little-endian float32 points (KITTI .bin)")
    ap.add_argument("--fields", type=int, default=4, help="float32 values per point (default 4: x, y, z, intensity)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply x, y, z by this (default 1)")
    ap.add_argument("--address", default="127.0.0.1:50051", help="gRPC address of the service")
    args = ap.parse_args()

    raw = np.fromfile(args.path, dtype="<f4")
    if raw.size % args.fields:
        print(f"{args.path}: {raw.size} floats is not a multiple of {args.fields}", file=sys.stderr)
        return 2
    points = raw.reshape(-1, args.fields)[:, :3] * np.float32(args.scale)
    points = points[np.isfinite(points).all(axis=1)]  # the service refuses NaN points

    with Client(args.address) as client:
        try:
            fm = client.predict(points)
        except UnrealnetError as e:
            print(f"predict failed: {e.code_name}: {e.message}", file=sys.stderr)
            return 1

    g = fm.grid
    print(f"model {fm.model_version}: {g.cells_per_side}x{g.cells_per_side} cells of {g.cell_size_m} m in G "
          f"| points used {fm.points_used}, outside grid {fm.points_outside_grid}, "
          f"outside height range {fm.points_outside_height_range} "
          f"| {fm.observed.sum()} observed cells | inference {fm.timings_ms['inference']:.1f} ms")
    print(f"{'feature':<12} {'unit':<4} {'median':>10} {'median std':>11}")
    for name in fm.features:
        mean = fm.layer(name)[fm.observed]
        std = fm.layer_stddev(name)
        std_med = float(np.nanmedian(std[fm.observed])) if std is not None and mean.size else float("nan")
        med = float(np.nanmedian(mean)) if mean.size else float("nan")
        print(f"{name:<12} {fm.unit(name):<4} {med:>10.4f} {std_med:>11.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
