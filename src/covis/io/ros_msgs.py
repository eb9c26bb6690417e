"""Decoding the ROS 2 sensor messages the mission uses (from rosbags' decoded objects).

- ``sensor_msgs/PointCloud2`` -> (n, 3) float64 points (fields x, y, z of type FLOAT32 or
  FLOAT64, either endianness, any point step; non-finite points dropped);
- ``sensor_msgs/Image`` 16UC1 (millimetres) or 32FC1 (metres) -> (h, w) float64 depth in
  metres, 0 where there is no return (0, NaN, inf);
- ``sensor_msgs/CameraInfo`` -> pinhole (fx, fy, cx, cy) from K;
- ``nav_msgs/Odometry`` / ``geometry_msgs/PoseStamped`` -> position, orientation (w, x, y, z).

A message that cannot be decoded raises ``InputError`` naming the field.
"""

from __future__ import annotations

import math

import numpy as np

from covis.errors import InputError

__all__ = ["camera_intrinsics", "depth_image_m", "pointcloud2_xyz", "pose_of", "stamp_ns_of"]

_POINTFIELD = {7: "f4", 8: "f8"}   # sensor_msgs/PointField FLOAT32, FLOAT64


def stamp_ns_of(msg: object) -> int | None:
    """The header stamp in integer nanoseconds (None without a header)."""
    h = getattr(msg, "header", None)
    st = getattr(h, "stamp", None)
    if st is None:
        return None
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def pose_of(msg: object) -> tuple[np.ndarray, np.ndarray] | None:
    """(position (3,), orientation (w, x, y, z)) of an Odometry or PoseStamped message."""
    pose = getattr(msg, "pose", None)
    if pose is not None and hasattr(pose, "pose"):
        pose = pose.pose
    pos, q = getattr(pose, "position", None), getattr(pose, "orientation", None)
    if pos is None or q is None:
        return None
    return (np.array([pos.x, pos.y, pos.z], dtype=float),
            np.array([q.w, q.x, q.y, q.z], dtype=float))


def pointcloud2_xyz(msg: object, *, source: str = "PointCloud2") -> np.ndarray:
    """(n, 3) float64 points of a PointCloud2 (non-finite points dropped)."""
    fields = {str(f.name): f for f in getattr(msg, "fields", ())}
    missing = [k for k in ("x", "y", "z") if k not in fields]
    if missing:
        raise InputError(f"PointCloud2 has no field {missing[0]!r}", source=source,
                         field="fields")
    n = int(msg.height) * int(msg.width)  # type: ignore[attr-defined]
    step = int(msg.point_step)  # type: ignore[attr-defined]
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)  # type: ignore[attr-defined]
    if n == 0:
        return np.zeros((0, 3))
    if step <= 0 or data.size < n * step:
        raise InputError(f"PointCloud2 data holds {data.size} bytes, expected {n} x {step}",
                         source=source, field="data")
    order = ">" if bool(msg.is_bigendian) else "<"  # type: ignore[attr-defined]
    names, formats, offsets = [], [], []
    for k in ("x", "y", "z"):
        f = fields[k]
        if int(f.datatype) not in _POINTFIELD:
            raise InputError(f"PointCloud2 field {k!r} has datatype {int(f.datatype)} "
                             "(expected FLOAT32 or FLOAT64)", source=source, field="fields")
        names.append(k)
        formats.append(order + _POINTFIELD[int(f.datatype)])
        offsets.append(int(f.offset))
    dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    rec = np.frombuffer(data[: n * step].tobytes(), dtype=dt, count=n)
    pts = np.column_stack([rec["x"].astype(np.float64), rec["y"].astype(np.float64),
                           rec["z"].astype(np.float64)])
    return np.asarray(pts[np.all(np.isfinite(pts), axis=1)])


def depth_image_m(msg: object, *, source: str = "Image") -> np.ndarray:
    """(h, w) float64 depth in metres (0 = no return) of a 16UC1 (mm) or 32FC1 (m) image."""
    enc = str(getattr(msg, "encoding", "")).upper()
    kinds = {"16UC1": ("u2", 1e-3), "MONO16": ("u2", 1e-3), "32FC1": ("f4", 1.0)}
    if enc not in kinds:
        raise InputError(f"depth image encoding {enc!r} (expected 16UC1 or 32FC1)",
                         source=source, field="encoding")
    kind, scale = kinds[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)  # type: ignore[attr-defined]
    item = int(kind[1])
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)  # type: ignore[attr-defined]
    if step < w * item or data.size < h * step:
        raise InputError(f"image data holds {data.size} bytes, expected {h} rows of {step}",
                         source=source, field="data")
    order = ">" if bool(msg.is_bigendian) else "<"  # type: ignore[attr-defined]
    rows = data[: h * step].reshape(h, step)[:, : w * item]
    img = np.frombuffer(rows.tobytes(), dtype=order + kind).reshape(h, w).astype(np.float64)
    img = img * scale
    img[~np.isfinite(img) | (img < 0)] = 0.0
    return np.asarray(img)


def camera_intrinsics(msg: object, *, source: str = "CameraInfo"
                      ) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) from the CameraInfo K matrix (row-major 3x3)."""
    k = np.asarray(getattr(msg, "k", ()), dtype=np.float64).reshape(-1)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise InputError("CameraInfo K must be a finite 3x3 matrix with fx, fy > 0",
                         source=source, field="k")
    fx, fy, cx, cy = float(k[0]), float(k[4]), float(k[2]), float(k[5])
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)):
        raise InputError("CameraInfo K is not finite", source=source, field="k")
    return fx, fy, cx, cy
