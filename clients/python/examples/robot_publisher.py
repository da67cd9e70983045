#!/usr/bin/env python3
"""Publish a robot's cloud and pose at 10 Hz over Zenoh, the way a robot
feeds the service, and print the cost maps the service publishes back.

    python examples/robot_publisher.py --robot spot1 --connect tcp/127.0.0.1:7447
    python examples/robot_publisher.py --file frame0.bin --scale 0.25 --seconds 5

Without --file a synthetic scene is sent: flat ground 0.5 m below the sensor
with a 0.25 m step 2 m ahead. The robot walks forward at 0.2 m/s.
"""

import argparse
import sys
import time

import numpy as np

from unrealnet_client import NAV2_LETHAL, NAV2_UNKNOWN, RobotPublisher, UnrealnetError


def synthetic_scene(rng: np.random.Generator, robot_x: float, n: int = 20000) -> np.ndarray:
    """Points in the sensor frame of a sensor 0.5 m up at world x = robot_x:
    flat ground with a 0.25 m step up at world x = 2 m."""
    xy = rng.uniform(-3.5, 3.5, size=(n, 2)).astype(np.float32)
    ground = np.where(xy[:, 0] + robot_x > 2.0, -0.25, -0.5)
    z = (ground + rng.normal(0, 0.005, n)).astype(np.float32)
    return np.column_stack([xy, z]).astype(np.float32)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="robot", help="robot id (the key's {robot} segment)")
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoint of the service (or a router)")
    ap.add_argument("--mode", choices=["peer", "client"], default="peer")
    ap.add_argument("--key-prefix", default="unrealnet")
    ap.add_argument("--file", help="KITTI-style float32 x,y,z,intensity cloud to send (default: synthetic)")
    ap.add_argument("--scale", type=float, default=1.0, help="scale of --file's x, y, z")
    ap.add_argument("--rate", type=float, default=10.0, help="Hz (default 10)")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (default: until Ctrl-C)")
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    base = None
    if args.file:
        base = np.fromfile(args.file, dtype="<f4").reshape(-1, 4)[:, :3] * np.float32(args.scale)
        base = base[np.isfinite(base).all(axis=1)]

    try:
        pub = RobotPublisher(args.robot, connect=args.connect, key_prefix=args.key_prefix, mode=args.mode)
    except UnrealnetError as e:
        print(f"cannot connect: {e.message}", file=sys.stderr)
        return 1
    with pub:
        if not pub.wait_connected(5.0):
            print(f"warning: no Zenoh node reached at {args.connect} yet; publishing anyway", file=sys.stderr)

        def on_costmap(cm):
            v = cm.values
            print(f"  costmap seq {cm.sequence}: lethal {100 * (v == NAV2_LETHAL).mean():.1f}%, "
                  f"unknown {100 * (v == NAV2_UNKNOWN).mean():.1f}%, age {cm.age_ms:.0f} ms")

        pub.subscribe_costmaps(args.robot, on_costmap)
        period = 1.0 / args.rate
        start = time.monotonic()
        n = 0
        try:
            while not args.seconds or time.monotonic() - start < args.seconds:
                t = time.monotonic()
                stamp = time.time_ns()
                x = 0.2 * (t - start)  # walking forward along the map's x
                pose = ((x, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0))  # map_from_sensor: (xyz, quat xyzw)
                if base is None:
                    cloud = synthetic_scene(rng, x)
                else:  # a recorded cloud: the same scan each time, with a little noise
                    cloud = base + rng.normal(0, 0.002, base.shape).astype(np.float32)
                pub.publish_pose(stamp, pose)
                pub.publish_cloud(cloud, stamp, pose)  # pose=None would use the pose message instead
                n += 1
                if n % int(max(args.rate, 1)) == 0:
                    print(f"published {n} clouds ({len(cloud)} points) as {args.robot}")
                time.sleep(max(0.0, period - (time.monotonic() - t)))
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
