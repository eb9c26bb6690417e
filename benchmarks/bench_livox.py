"""Livox ``CustomMsg`` points: one numpy view of the CDR bytes against point by point.

Protocol: one 100k-point ``livox_interfaces/msg/CustomMsg`` (random points, seed 0,
serialized by rosbags), ``REPEATS`` rounds, interleaved in each round: (a) covis'
reader (:func:`covis.drivers.relay.livox_points_xyz` on the bytes: header fields, a
structured view, finite x/y/z), (b) cyclonedds' generic deserializer of the covis IDL
type (the reader a DDS subscriber had before) plus the per-point loop, (c) rosbags'
``deserialize_cdr`` plus the per-point loop (what a recording reader would do). Medians
of wall time per message; the target: well under the 0.42 s a Horizon takes to produce
100k points (240k points/s). BLAS threads pinned to 1; the load is recorded.
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Any

import numpy as np

from benchmarks._common import BenchResult

REPEATS = 3
N_POINTS = 100_000
HORIZON_POINTS_PER_S = 240_000


def _message() -> tuple[bytes, Any]:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(
        "uint32 offset_time\nfloat32 x\nfloat32 y\nfloat32 z\nuint8 reflectivity\nuint8 tag\n"
        "uint8 line\n", "livox_interfaces/msg/CustomPoint"))
    ts.register(get_types_from_msg(
        "std_msgs/Header header\nuint64 timebase\nuint32 point_num\nuint8 lidar_id\n"
        "uint8[3] rsvd\nlivox_interfaces/CustomPoint[] points\n",
        "livox_interfaces/msg/CustomMsg"))
    T = ts.types
    P = T["livox_interfaces/msg/CustomPoint"]
    xyz = np.random.default_rng(0).normal(0.0, 20.0, size=(N_POINTS, 3))
    pts = [P(offset_time=k, x=float(a), y=float(b), z=float(c), reflectivity=10, tag=0,
             line=k % 6) for k, (a, b, c) in enumerate(xyz)]
    msg = T["livox_interfaces/msg/CustomMsg"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
                                        frame_id="livox_frame"),
        timebase=0, point_num=N_POINTS, lidar_id=0, rsvd=np.zeros(3, dtype=np.uint8),
        points=pts)
    return bytes(ts.serialize_cdr(msg, "livox_interfaces/msg/CustomMsg")), ts


def _loop(points: list[Any]) -> np.ndarray:
    pts = np.array([[p.x, p.y, p.z] for p in points], dtype=np.float64).reshape(-1, 3)
    return pts[np.all(np.isfinite(pts), axis=1)]


def run() -> BenchResult:
    from cyclonedds.idl import IdlStruct

    from covis.drivers.livox_msgs import TYPES
    from covis.drivers.relay import livox_points_xyz

    data, ts = _message()
    M = TYPES["livox_interfaces/msg/CustomMsg"]
    cases = {
        "covis: numpy view of the CDR bytes": lambda: livox_points_xyz(data),
        "cyclonedds generic deserialize + loop":
            lambda: _loop(IdlStruct.deserialize.__func__(M, data).points),
        "rosbags deserialize_cdr + loop":
            lambda: _loop(ts.deserialize_cdr(data, "livox_interfaces/msg/CustomMsg").points),
    }
    ref = livox_points_xyz(data)
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(REPEATS):
        for name, fn in cases.items():
            t0 = time.perf_counter()
            out = fn()
            times[name].append(time.perf_counter() - t0)
            assert np.array_equal(out, ref)
    budget_s = N_POINTS / HORIZON_POINTS_PER_S
    med = {k: statistics.median(v) for k, v in times.items()}
    ours = med["covis: numpy view of the CDR bytes"]
    rows = [{"case": k, "median_s": v, "points_per_s": N_POINTS / v, "x_covis": v / ours,
             "of_horizon_budget": v / budget_s} for k, v in med.items()]
    return BenchResult(
        name="livox",
        columns=["case", "median_s", "points_per_s", "x_covis", "of_horizon_budget"],
        rows=rows,
        summary={"points": N_POINTS, "horizon_budget_s": budget_s,
                 "speedup_over_cyclonedds": med["cyclonedds generic deserialize + loop"] / ours,
                 "speedup_over_rosbags": med["rosbags deserialize_cdr + loop"] / ours,
                 "load_1min": os.getloadavg()[0], "repeats": REPEATS},
        protocol=__doc__ or "",
    )
