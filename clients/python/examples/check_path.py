#!/usr/bin/env python3
"""Is a straight path safe for my robot at my risk? Checks poses every
--step m from the centre of the robot's fused map forward (along the robot's
heading) for --length m, and prints each pose's probability that the whole
footprint is traversable, the first unsafe pose and the path's probability.

    python examples/check_path.py --grpc 127.0.0.1:50051 --robot spot1 --profile spot --risk 0.1 --unknown lethal
    python examples/check_path.py --robot demo --ingest frame0.bin --scale 0.25   # seed the robot first
"""

import argparse
import math
import sys

import numpy as np

from unrealnet_client import PATH_COMBINES, UNKNOWN_POLICIES, Client, UnrealnetError


def heading(quat_xyzw) -> float:
    """Yaw (rad about +z) of a unit quaternion."""
    qx, qy, qz, qw = quat_xyzw
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grpc", default="127.0.0.1:50051", metavar="ADDR", help="gRPC address of the service")
    ap.add_argument("--robot", default="robot", help="robot id")
    ap.add_argument("--profile", default="spot", help="robot profile (spot, aliengo): limits and footprint")
    ap.add_argument("--risk", type=float, default=0.1, help="accepted probability of failure, (0, 1]")
    ap.add_argument("--unknown", choices=UNKNOWN_POLICIES, default="lethal", help="what unmeasured cells are")
    ap.add_argument("--combine", choices=PATH_COMBINES, default=None, help="how a footprint's cells combine (default worst_cell)")
    ap.add_argument("--length", type=float, default=3.0, help="path length, m")
    ap.add_argument("--step", type=float, default=0.1, help="pose spacing, m")
    ap.add_argument("--ingest", metavar="BIN", help="first ingest this KITTI-style float32 x,y,z,i file for the robot")
    ap.add_argument("--scale", type=float, default=1.0, help="scale of --ingest's x, y, z")
    args = ap.parse_args()
    if not (args.length > 0 and args.step > 0):
        ap.error("--length and --step must be > 0")

    with Client(args.grpc) as client:
        try:
            if args.ingest:
                pts = np.fromfile(args.ingest, dtype="<f4").reshape(-1, 4)[:, :3] * np.float32(args.scale)
                pts = pts[np.isfinite(pts).all(axis=1)]
                r = client.ingest(args.robot, pts, pose=((0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)))
                print(f"ingested {len(pts)} points for {args.robot}: map sequence {r.sequence}")
            fused = client.fused_map(args.robot)
            grid = fused.map.grid
            yaw = heading(fused.map_from_sensor.quat_xyzw)
            s = np.arange(0.0, args.length + 1e-9, args.step)
            poses = np.stack(
                [grid.centre_x_m + s * math.cos(yaw), grid.centre_y_m + s * math.sin(yaw), np.full_like(s, yaw)], axis=1
            )
            pc = client.check_path(args.robot, poses, profile=args.profile, risk=args.risk, unknown=args.unknown, combine=args.combine)
        except UnrealnetError as e:
            print(f"failed: {e.code_name}: {e.message}", file=sys.stderr)
            return 1

    print(f"robot {pc.robot_id} map sequence {pc.sequence} (age {pc.age_ms:.0f} ms), profile {pc.profile_name}, "
          f"risk {pc.risk_tolerance:g}, unknown={pc.unknown}, combine={pc.combine}, footprint {pc.footprint.tolist()} m")
    print(f"{'pose':>4} {'x m':>7} {'y m':>7} {'yaw':>6} {'P(trav)':>8} {'safe':>5} {'cells':>5} {'unknown':>7}")
    for i, (x, y, t) in enumerate(poses):
        print(f"{i:>4} {x:>7.2f} {y:>7.2f} {t:>6.2f} {pc.probabilities[i]:>8.3f} {'yes' if pc.safe[i] else 'NO':>5} "
              f"{pc.cells[i]:>5} {pc.unknown_cells[i]:>7}")
    if pc.first_unsafe is None:
        print(f"safe: every pose at P >= {1.0 - pc.risk_tolerance:g}")
    else:
        i = pc.first_unsafe
        cells = ", ".join(f"({c['x_m']:.2f}, {c['y_m']:.2f}) P={c['probability']:.2f}" for c in pc.unsafe_cells[:5])
        more = f" ... ({len(pc.unsafe_cells)} cells)" if len(pc.unsafe_cells) > 5 else ""
        print(f"first unsafe pose: {i} at ({poses[i, 0]:.2f}, {poses[i, 1]:.2f}); cells: {cells}{more}")
    print(f"path probability: {pc.path_probability:.4f} ({pc.check_ms:.1f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
