"""The Livox ``CustomMsg`` read from its CDR bytes as one numpy view equals the messages
read point by point by rosbags' and cyclonedds' own generic deserializers."""

from __future__ import annotations

import numpy as np
import pytest

from covis.drivers.errors import DriverError
from covis.drivers.livox_cdr import parse_custom_msg
from covis.drivers.relay import livox_points_xyz


def _rosbags():  # type: ignore[no-untyped-def]
    from hw_recording import livox_rosbags_types
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(livox_rosbags_types("livox_interfaces"))
    return ts


def _message(ts, rng: np.random.Generator, n: int, frame: str):  # type: ignore[no-untyped-def]
    T = ts.types
    P, M = T["livox_interfaces/msg/CustomPoint"], T["livox_interfaces/msg/CustomMsg"]
    xyz = rng.normal(0.0, 20.0, size=(n, 3)).astype(np.float32)
    if n > 3:
        xyz[rng.integers(0, n, 2), rng.integers(0, 3, 2)] = np.nan    # no return
    pts = [P(offset_time=int(rng.integers(0, 2**32)), x=float(a), y=float(b), z=float(c),
             reflectivity=int(rng.integers(0, 256)), tag=int(rng.integers(0, 256)),
             line=int(rng.integers(0, 6))) for a, b, c in xyz]
    stamp = T["builtin_interfaces/msg/Time"](sec=int(rng.integers(0, 2**31)),
                                              nanosec=int(rng.integers(0, 10**9)))
    return M(header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame),
             timebase=int(rng.integers(0, 2**63)), point_num=n, lidar_id=int(rng.integers(0, 256)),
             rsvd=np.zeros(3, dtype=np.uint8), points=pts)


def _loop_xyz(msg) -> np.ndarray:  # type: ignore[no-untyped-def]
    pts = np.array([[p.x, p.y, p.z] for p in msg.points], dtype=np.float64).reshape(-1, 3)
    return pts[np.all(np.isfinite(pts), axis=1)]


@pytest.mark.parametrize("little_endian", [True, False])
def test_the_view_equals_rosbags_point_by_point(little_endian: bool) -> None:
    ts = _rosbags()
    rng = np.random.default_rng(7)
    typ = "livox_interfaces/msg/CustomMsg"
    for trial in range(24):
        n = int(rng.choice([0, 1, 2, 5, 33, 200]))
        frame = "f" * int(rng.integers(0, 12))           # every alignment of the fields after it
        msg = _message(ts, rng, n, frame)
        data = bytes(ts.serialize_cdr(msg, typ, little_endian=little_endian))
        back = ts.deserialize_cdr(data, typ)
        scan = parse_custom_msg(data)
        assert (scan.stamp_sec, scan.stamp_nanosec, scan.frame_id) == (
            back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id)
        assert (scan.timebase, scan.point_num, scan.lidar_id) == (
            back.timebase, back.point_num, back.lidar_id)
        for f in ("offset_time", "reflectivity", "tag", "line"):
            assert scan.points[f].tolist() == [getattr(p, f) for p in back.points], (trial, f)
        np.testing.assert_array_equal(livox_points_xyz(data), _loop_xyz(back))


def test_a_received_message_carries_its_points_as_one_array() -> None:
    """cyclonedds' reader hands the bytes to the type's ``deserialize``: ours gives the
    structured array; cyclonedds' generic one (point objects) the same points."""
    from cyclonedds.idl import IdlStruct

    from covis.drivers.livox_msgs import TYPES

    ts, rng = _rosbags(), np.random.default_rng(11)
    M = TYPES["livox_ros_driver2/msg/CustomMsg"]
    for n in (0, 1, 257):
        msg = _message(ts, rng, n, "livox_frame")
        data = bytes(ts.serialize_cdr(msg, "livox_interfaces/msg/CustomMsg"))
        fast, generic = M.deserialize(data), IdlStruct.deserialize.__func__(M, data)  # type: ignore[attr-defined]
        assert isinstance(fast.points, np.ndarray) and isinstance(generic.points, list)
        assert fast.header == generic.header and fast.timebase == generic.timebase
        np.testing.assert_array_equal(livox_points_xyz(fast), _loop_xyz(generic))
        np.testing.assert_array_equal(livox_points_xyz(generic), _loop_xyz(generic))


def test_a_truncated_message_is_an_error() -> None:
    ts = _rosbags()
    msg = _message(ts, np.random.default_rng(1), 10, "x")
    data = bytes(ts.serialize_cdr(msg, "livox_interfaces/msg/CustomMsg"))
    with pytest.raises(DriverError, match="10 points announced"):
        parse_custom_msg(data[:-5])
    with pytest.raises(DriverError, match="truncated"):
        parse_custom_msg(data[:20])
    with pytest.raises(DriverError, match="XCDR1"):
        parse_custom_msg(b"\x00\x07" + data[2:])
