"""A Livox ``CustomMsg`` read straight from its CDR bytes, points as one numpy array.

A Horizon sends 240k points/s; deserialized field by field, each point becomes a Python
object (cyclonedds' and rosbags' generic readers), which costs more than the lidar
produces.  In CDR (XCDR1, what ROS 2 sends) a ``CustomPoint`` is 19 bytes (offset_time
uint32, x, y, z float32, reflectivity, tag, line uint8) and the next point starts at the
next 4-byte boundary: the point array is a strided view with the structured dtype
:data:`POINT_DTYPE` (stride 20), read without a loop.

Layout after the 4-byte encapsulation header (alignment counts from there): header
(stamp sec int32, nanosec uint32, frame_id string), timebase uint64 (8-aligned),
point_num uint32, lidar_id uint8, rsvd uint8[3], points (uint32 count, then the points).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from covis.drivers.errors import DriverError

__all__ = ["POINT_DTYPE", "CustomScan", "parse_custom_msg", "points_xyz"]

_FIELDS = ["offset_time", "x", "y", "z", "reflectivity", "tag", "line"]


def _point_dtype(endian: str, itemsize: int = 20) -> np.dtype:
    return np.dtype({"names": _FIELDS,
                     "formats": [f"{endian}u4", f"{endian}f4", f"{endian}f4", f"{endian}f4",
                                 "u1", "u1", "u1"],
                     "offsets": [0, 4, 8, 12, 16, 17, 18], "itemsize": itemsize})


POINT_DTYPE = _point_dtype("<")
"""One ``CustomPoint`` in little-endian CDR with the padding to the next point (20 bytes)."""


def _view_dtype(endian: str) -> np.dtype:
    """The 19 bytes of a point (the last point has no padding after it)."""
    return _point_dtype(endian, itemsize=19)


@dataclass(frozen=True, eq=False)
class CustomScan:
    """The fields of one ``CustomMsg``; ``points`` a structured view of the message's
    bytes (the :data:`POINT_DTYPE` fields, in the message's byte order)."""

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    timebase: int
    point_num: int
    lidar_id: int
    points: np.ndarray


def parse_custom_msg(data: bytes | bytearray | memoryview) -> CustomScan:
    """A ``livox_interfaces``/``livox_ros_driver2`` ``CustomMsg`` from its serialized
    bytes (with the encapsulation header; XCDR1, either byte order)."""
    buf = memoryview(data).cast("B")
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise DriverError("CustomMsg: not an XCDR1 (CDR_LE/CDR_BE) serialization")
    e = "<" if buf[1] == 1 else ">"
    try:
        sec, nsec, n_frame = struct.unpack_from(f"{e}iII", buf, 4)
        frame = bytes(buf[16:16 + n_frame]).rstrip(b"\0").decode("utf-8", "replace")
        off = 12 + n_frame                           # body offset (after the 4-byte header)
        off += -off % 8
        timebase, point_num, lidar_id = struct.unpack_from(f"{e}QIB", buf, 4 + off)
        off += 16                                    # + rsvd[3]
        (n,) = struct.unpack_from(f"{e}I", buf, 4 + off)
    except struct.error:
        raise DriverError("CustomMsg: truncated message") from None
    start = 4 + off + 4
    if n and start + 20 * (n - 1) + 19 > len(buf):
        raise DriverError(f"CustomMsg: {n} points announced, {len(buf) - start} bytes left")
    dt = _view_dtype(e)
    pts = (np.ndarray((n,), dtype=dt, buffer=buf, offset=start, strides=(20,)) if n
           else np.zeros(0, dtype=dt))
    return CustomScan(sec, nsec, frame, timebase, point_num, lidar_id, pts)


def points_xyz(points: np.ndarray) -> np.ndarray:
    """(N, 3) float64 x, y, z of a structured point array; finite rows only."""
    x, y, z = points["x"], points["y"], points["z"]
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    if not ok.all():
        x, y, z = x[ok], y[ok], z[ok]
    return np.column_stack([x, y, z]).astype(np.float64)
