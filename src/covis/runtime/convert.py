"""covis values <-> ROS 2 messages (:mod:`covis.runtime.msgs`), times in integer nanoseconds.

Readers validate: a message that cannot be used raises :class:`MessageError` with the
reason (a short token the bus source counts: ``not_finite``, ``bad_encoding``...), never
returns a half-valid value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from covis.errors import CovisError
from covis.runtime import msgs
from covis.runtime.cdr import RangeFields

__all__ = [
    "MessageError",
    "camera_info_msg",
    "check_range",
    "cloud_msg",
    "depth_from_image",
    "depth_image_msg",
    "health_fields",
    "health_msg",
    "intrinsics_from_info",
    "odom_msg",
    "path_msg",
    "points_from_cloud",
    "pose_from_odom",
    "range_msg",
    "range_value",
]

POINTFIELD_FLOAT32 = 7


class MessageError(CovisError):
    """A bus message that cannot be used; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


def range_msg(a: str, b: str, range_m: float, stamp_ns: int, *, max_range_m: float = 100.0
              ) -> msgs.Range:
    """A UWB range of node pair (a, b), frame ``n_{a}``."""
    return msgs.Range(header=msgs.header(stamp_ns, f"n_{a}"), radiation_type=0,
                      field_of_view=0.0, min_range=0.0, max_range=float(max_range_m),
                      range=float(range_m))


def range_value(msg: object, *, max_range_m: float) -> float:
    """The range in metres of a Range message (or its
    :class:`~covis.runtime.cdr.RangeFields`); MessageError for anything unusable."""
    if isinstance(msg, RangeFields):
        return check_range(msg.range_m, max_range_m)
    if not isinstance(msg, msgs.Range):
        raise MessageError("wrong_type", type(msg).__name__)
    return check_range(float(msg.range), max_range_m)


def check_range(r: float, max_range_m: float) -> float:
    """``r`` (m) if a usable range; MessageError (not_finite, negative, out_of_range)."""
    if not math.isfinite(r):
        raise MessageError("not_finite", repr(r))
    if r < 0.0:
        raise MessageError("negative", repr(r))
    if r > max_range_m:
        raise MessageError("out_of_range", repr(r))
    return r


def odom_msg(robot: str, stamp_ns: int, position_xyz: np.ndarray, orientation_wxyz: np.ndarray
             ) -> msgs.Odometry:
    p = np.asarray(position_xyz, dtype=np.float64).reshape(3)
    q = np.asarray(orientation_wxyz, dtype=np.float64).reshape(4)
    pose = msgs.Pose(position=msgs.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                     orientation=msgs.Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                                 w=float(q[0])))
    return msgs.Odometry(header=msgs.header(stamp_ns, f"{robot}/odom"),
                         child_frame_id=f"{robot}/base_link",
                         pose=msgs.PoseWithCovariance(pose=pose))


def pose_from_odom(msg: object) -> tuple[np.ndarray, np.ndarray]:
    """(position_xyz, orientation_wxyz) of an Odometry or PoseStamped; unit quaternion."""
    if isinstance(msg, msgs.Odometry):
        pose = msg.pose.pose
    elif isinstance(msg, msgs.PoseStamped):
        pose = msg.pose
    else:
        raise MessageError("wrong_type", type(msg).__name__)
    p = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=np.float64)
    q = np.array([pose.orientation.w, pose.orientation.x, pose.orientation.y,
                  pose.orientation.z], dtype=np.float64)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise MessageError("not_finite", "pose")
    n = float(np.linalg.norm(q))
    if not 0.5 < n < 1.5:
        raise MessageError("bad_quaternion", f"norm {n:.3g}")
    return p, q / n


def cloud_msg(points_xyz: np.ndarray, stamp_ns: int, frame_id: str) -> msgs.PointCloud2:
    """An unorganized cloud (height 1) of float32 x, y, z (finite points only)."""
    pts = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)].astype("<f4")
    n = int(pts.shape[0])
    fields = [msgs.PointField(name=axis, offset=4 * k, datatype=POINTFIELD_FLOAT32, count=1)
              for k, axis in enumerate("xyz")]
    return msgs.PointCloud2(header=msgs.header(stamp_ns, frame_id), height=1, width=n,
                            fields=fields, is_bigendian=False, point_step=12, row_step=12 * n,
                            data=pts.tobytes(), is_dense=True)


def points_from_cloud(msg: object) -> np.ndarray:
    """(N, 3) float64 x, y, z of a PointCloud2 with float32 x/y/z fields (any layout)."""
    if not isinstance(msg, msgs.PointCloud2):
        raise MessageError("wrong_type", type(msg).__name__)
    offsets = {f.name: int(f.offset) for f in msg.fields
               if f.datatype == POINTFIELD_FLOAT32 and f.count == 1}
    if not all(k in offsets for k in "xyz"):
        raise MessageError("bad_fields", "need float32 x, y, z")
    n = int(msg.width) * int(msg.height)
    step = int(msg.point_step)
    raw = msgs.as_bytes(msg.data)
    if step < 12 or len(raw) < n * step or max(offsets[k] for k in "xyz") + 4 > step:
        raise MessageError("bad_size", f"{len(raw)} bytes for {n} points of {step}")
    dt = np.dtype({"names": list("xyz"), "formats": [">f4" if msg.is_bigendian else "<f4"] * 3,
                   "offsets": [offsets[k] for k in "xyz"], "itemsize": step})
    rec = np.frombuffer(raw, dtype=dt, count=n)
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    return pts[np.all(np.isfinite(pts), axis=1)]


def depth_image_msg(depth_m: np.ndarray, stamp_ns: int, frame_id: str) -> msgs.Image:
    """A 32FC1 depth image (metres, 0 = no return)."""
    d = np.ascontiguousarray(np.asarray(depth_m, dtype="<f4"))
    h, w = d.shape
    return msgs.Image(header=msgs.header(stamp_ns, frame_id), height=h, width=w,
                      encoding="32FC1", is_bigendian=0, step=4 * w, data=d.tobytes())


def depth_from_image(msg: object) -> np.ndarray:
    """(H, W) float64 metres of a 32FC1 (metres) or 16UC1 (millimetres) image; 0 = no return."""
    if not isinstance(msg, msgs.Image):
        raise MessageError("wrong_type", type(msg).__name__)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    kinds = {"32FC1": ("f4", 4, 1.0), "16UC1": ("u2", 2, 1e-3), "mono16": ("u2", 2, 1e-3)}
    if msg.encoding not in kinds:
        raise MessageError("bad_encoding", msg.encoding)
    code, size, scale = kinds[msg.encoding]
    raw = msgs.as_bytes(msg.data)
    if h < 1 or w < 1 or step < w * size or len(raw) < h * step:
        raise MessageError("bad_size", f"{len(raw)} bytes for {h}x{w} step {step}")
    dt = np.dtype((">" if msg.is_bigendian else "<") + code)
    rows = np.frombuffer(raw, dtype=np.uint8, count=h * step).reshape(h, step)[:, : w * size]
    d = np.ascontiguousarray(rows).view(dt).reshape(h, w).astype(np.float64) * scale
    d[~np.isfinite(d) | (d < 0)] = 0.0
    return d


def camera_info_msg(fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                    stamp_ns: int, frame_id: str) -> msgs.CameraInfo:
    k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msgs.CameraInfo(header=msgs.header(stamp_ns, frame_id), height=height, width=width,
                           distortion_model="plumb_bob", d=[0.0] * 5, k=[float(x) for x in k],
                           r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], p=[float(x) for x in p])


def intrinsics_from_info(msg: object) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of a CameraInfo (from K)."""
    if not isinstance(msg, msgs.CameraInfo):
        raise MessageError("wrong_type", type(msg).__name__)
    k = [float(x) for x in msg.k]
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    if not all(math.isfinite(x) for x in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise MessageError("bad_intrinsics", f"fx={fx} fy={fy}")
    return fx, fy, cx, cy


def path_msg(samples: np.ndarray, stamp_ns: int, frame_id: str = "common", *,
             t0_ns: int = 0) -> msgs.Path:
    """A plan's samples (T, >=5) [t, x, y, z, yaw] as a Path; each pose stamped
    ``t0_ns + round(t * 1e9)`` (``t`` in seconds since ``t0_ns``, integer ns)."""
    from covis.rotations import yaw_to_wxyz

    poses = []
    for row in np.asarray(samples, dtype=np.float64):
        q = yaw_to_wxyz(float(row[4]))
        poses.append(msgs.PoseStamped(
            header=msgs.header(t0_ns + round(float(row[0]) * 1e9), frame_id),
            pose=msgs.Pose(position=msgs.Point(x=float(row[1]), y=float(row[2]), z=float(row[3])),
                           orientation=msgs.Quaternion(x=float(q[1]), y=float(q[2]),
                                                       z=float(q[3]), w=float(q[0])))))
    return msgs.Path(header=msgs.header(stamp_ns, frame_id), poses=poses)


def health_msg(stamp_ns: int, summary: Mapping[str, object],
               robots: Mapping[str, tuple[int, str]] | None = None,
               level: int = 0, message: str = "") -> msgs.DiagnosticArray:
    """The team's health: one ``covis/team`` status (key/values of ``summary``), then one
    ``covis/robot/{id}`` status per robot with (level, message) (0 OK, 1 WARN, 2 ERROR)."""
    status = [msgs.DiagnosticStatus(
        level=level, name="covis/team", message=message, hardware_id="team",
        values=[msgs.KeyValue(key=str(k), value=str(v)) for k, v in summary.items()])]
    for rid, (lvl, text) in (robots or {}).items():
        status.append(msgs.DiagnosticStatus(level=lvl, name=f"covis/robot/{rid}", message=text,
                                            hardware_id=rid))
    return msgs.DiagnosticArray(header=msgs.header(stamp_ns, "common"), status=status)


def health_fields(msg: msgs.DiagnosticArray) -> tuple[dict[str, str], dict[str, tuple[int, str]]]:
    """Inverse of :func:`health_msg`: (team key/values, robot -> (level, message))."""
    team: dict[str, str] = {}
    robots: dict[str, tuple[int, str]] = {}
    for st in msg.status:
        if st.name == "covis/team":
            team = {kv.key: kv.value for kv in st.values}
        elif st.name.startswith("covis/robot/"):
            robots[st.name.removeprefix("covis/robot/")] = (int(st.level), st.message)
    return team, robots

