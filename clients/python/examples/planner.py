#!/usr/bin/env python3
"""Ask for a robot's cost maps for Spot and AlienGo at two risk tolerances
and print statistics.

    python examples/planner.py --robot spot1
    python examples/planner.py --robot demo --ingest frame0.bin --scale 0.25   # seed the robot first
"""

import argparse
import sys

import numpy as np

from unrealnet_client import NAV2_INSCRIBED, NAV2_LETHAL, NAV2_UNKNOWN, Client, UnrealnetError


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="robot", help="robot id")
    ap.add_argument("--address", default="127.0.0.1:50051", help="gRPC address of the service")
    ap.add_argument("--source", choices=["fused", "latest"], default="fused")
    ap.add_argument("--risks", type=float, nargs="+", default=[0.05, 0.3], help="risk tolerances (default 0.05 0.3)")
    ap.add_argument("--ingest", metavar="BIN", help="first ingest this KITTI-style float32 x,y,z,i file for the robot")
    ap.add_argument("--scale", type=float, default=1.0, help="scale of --ingest's x, y, z")
    args = ap.parse_args()

    with Client(args.address) as client:
        try:
            if args.ingest:
                pts = np.fromfile(args.ingest, dtype="<f4").reshape(-1, 4)[:, :3] * np.float32(args.scale)
                pts = pts[np.isfinite(pts).all(axis=1)]
                r = client.ingest(args.robot, pts, pose=((0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)))
                print(f"ingested {len(pts)} points for {args.robot}: map sequence {r.sequence}")
            print(f"{'profile':<8} {'risk':>5} {'seq':>5} {'age ms':>8} {'unknown':>8} {'lethal':>7} "
                  f"{'inscr.':>7} {'free':>6} {'mean cost':>9} {'P(trav) med':>11}")
            for profile in ("spot", "aliengo"):
                for risk in args.risks:
                    cm = client.traversability(args.robot, source=args.source, profile=profile, risk=risk, encoding="nav2")
                    prob = client.traversability(args.robot, source=args.source, profile=profile, risk=risk, encoding="probability")
                    v = cm.values
                    known = v != NAV2_UNKNOWN
                    graded = v[known & (v < NAV2_INSCRIBED)]
                    frac = lambda m: f"{100.0 * m.mean():6.1f}%"  # noqa: E731
                    p = prob.values[np.isfinite(prob.values)]
                    print(f"{profile:<8} {risk:>5.2f} {cm.sequence:>5} {cm.age_ms:>8.1f} {frac(~known):>8} "
                          f"{frac(v == NAV2_LETHAL):>7} {frac(v == NAV2_INSCRIBED):>7} {frac(v == 0):>6} "
                          f"{graded.mean() if graded.size else float('nan'):>9.1f} "
                          f"{np.median(p) if p.size else float('nan'):>11.3f}")
                print(f"  {profile} limits: " + ", ".join(f"{k} {val:.3g}" for k, val in cm.thresholds.items()))
        except UnrealnetError as e:
            print(f"failed: {e.code_name}: {e.message}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
