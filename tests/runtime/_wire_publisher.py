"""Writer process of the wire test: one random message per bus type, reliable, then waits.

Usage: ``python _wire_publisher.py DOMAIN PARTITION SEED``.  The messages are the ones
:func:`wire_messages` makes from the seed (the test regenerates them to compare).
"""

from __future__ import annotations

import sys

import numpy as np
from _runtime_wire import random_ros, to_covis

BUS_TYPES = (
    "sensor_msgs/msg/Range", "nav_msgs/msg/Odometry", "sensor_msgs/msg/PointCloud2",
    "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "geometry_msgs/msg/PoseStamped",
    "nav_msgs/msg/Path", "tf2_msgs/msg/TFMessage", "diagnostic_msgs/msg/DiagnosticArray",
    "rosgraph_msgs/msg/Clock", "geometry_msgs/msg/TwistStamped",
)


def wire_topic(msgtype: str) -> str:
    return "/covis_wire_test/" + msgtype.split("/")[-1].lower()


def wire_messages(seed: int) -> dict[str, object]:
    """ROS type -> rosbags message; the point cloud is big enough to be fragmented."""
    rng = np.random.default_rng(seed)
    out = {t: random_ros(t, rng) for t in BUS_TYPES}
    cloud = out["sensor_msgs/msg/PointCloud2"]
    cloud.data = rng.integers(0, 256, size=20_000).astype(np.uint8)  # > one UDP fragment
    return out


def main() -> None:
    from covis.runtime.bus import Bus, BusConfig
    from covis.runtime.qos import QosProfile

    domain, partition, seed = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    with Bus(BusConfig(domain_id=domain, network="loopback", partition=partition)) as bus:
        msgs = {t: to_covis(m) for t, m in wire_messages(seed).items()}
        writers = {t: bus.writer(wire_topic(t), type(m), QosProfile.RELIABLE)
                   for t, m in msgs.items()}
        # readiness: write only once the test's reader of every topic matched
        if not all(w.wait_matched(1, 600.0) for w in writers.values()):
            print("no reader matched", flush=True)
            sys.exit(3)
        for t, w in writers.items():
            w.write(msgs[t])
        print("written", flush=True)
        sys.stdin.read()   # stay until the test closes our stdin (reliable delivery, acks)


if __name__ == "__main__":
    main()
