"""A rosbag2 of UWB ranges between fixed nodes, as the CLI tests feed ``covis localize``.

Every pair ``a < b`` of ``xy`` gets one ``sensor_msgs/Range`` per epoch on
``/uwb/tof/n_{a}/n_{b}/distance`` (the TIERS layout), 10 Hz from ``T0_NS``; the distance is
the true one plus what ``noise_m`` adds, the header stamp what ``header_stamp_ns(t, a, b)``
makes of the bag time of pair ``a``-``b`` (the bag time by default).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path

PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"
T0_NS = 1_700_000_000_000_000_000


def write_range_bag(
    path: Path,
    xy: Mapping[str, tuple[float, float]],
    *,
    epochs: int,
    noise_m: Callable[[], float] = lambda: 0.0,
    header_stamp_ns: Callable[[int, str, str], int] = lambda t, a, b: t,
) -> Path:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Range, Header = ts.types["sensor_msgs/msg/Range"], ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    with Writer(path, version=8) as w:
        conns = {}
        for k in range(epochs):
            for a in sorted(xy):
                for b in sorted(xy):
                    if a >= b:
                        continue
                    topic = PATTERN.format(a=a, b=b)
                    if topic not in conns:
                        conns[topic] = w.add_connection(topic, "sensor_msgs/msg/Range",
                                                        typestore=ts)
                    t = T0_NS + k * 100_000_000 + 1000 * len(conns)
                    st = header_stamp_ns(t, a, b)
                    d = math.dist(xy[a], xy[b]) + noise_m()
                    msg = Range(header=Header(stamp=Time(sec=st // 10**9, nanosec=st % 10**9),
                                              frame_id=""),
                                radiation_type=2, field_of_view=0.0, min_range=0.0,
                                max_range=100.0, range=d)
                    w.write(conns[topic], t, ts.serialize_cdr(msg, "sensor_msgs/msg/Range"))
    return path
