"""A run as ROS 2 messages in one MCAP file (Foxglove / ros2 bag play open it).

Topics are free-form; the writer registers the ROS 2 message definitions it needs:

- ``sensor_msgs/msg/PointCloud2``  point clouds (x, y, z float32, little endian, dense)
- ``geometry_msgs/msg/PoseStamped`` one pose
- ``nav_msgs/msg/Path``            a planned path (PoseStamped list, stamps carry the plan time)
- ``covis_msgs/msg/Health``        the localizer's health record (custom schema, its msgdef
  is stored in the file so any ROS 2 MCAP reader decodes it)

The file is written to a temporary name next to the target and renamed on ``close()``, so a
reader never sees a half-written MCAP; ``abort()`` (or an exception inside ``with``) removes
the temporary file.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from covis.io.atomic import temp_beside
from covis.rotations import yaw_to_wxyz

__all__ = ["HEALTH_MSGDEF", "McapRunWriter", "stamp_ns"]

HEALTH_MSGDEF = """\
builtin_interfaces/Time stamp
uint32 n_nodes
uint32 n_edges
bool connected
float64 algebraic_connectivity
float64 rigidity_eigenvalue
bool infinitesimally_rigid
string state
float64 crlb_rmse_m
string phase
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

_POINTFIELD_FLOAT32 = 7


def stamp_ns(t_s: float) -> int:
    """Seconds (float) to integer nanoseconds, rounded to the nearest nanosecond."""
    if not math.isfinite(t_s) or t_s < 0.0:
        raise ValueError(f"timestamp must be finite and >= 0, got {t_s!r}")
    return round(t_s * 1e9)


def _time_msg(t_s: float) -> dict[str, int]:
    ns = stamp_ns(t_s)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header(t_s: float, frame_id: str) -> dict[str, Any]:
    return {"stamp": _time_msg(t_s), "frame_id": frame_id}


def _pose(position_xyz: np.ndarray, orientation_wxyz: np.ndarray) -> dict[str, Any]:
    p = np.asarray(position_xyz, dtype=np.float64).reshape(3)
    q = np.asarray(orientation_wxyz, dtype=np.float64).reshape(4)
    return {
        "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "orientation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])},
    }


class McapRunWriter:
    """Streaming writer of a covis run as ROS 2 messages (CDR) in an MCAP file."""

    def __init__(self, path: Path) -> None:
        from mcap_ros2.writer import Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        fd, self._tmp = temp_beside(self.path)
        self._fh = os.fdopen(fd, "wb")
        self._writer: Any = Writer(self._fh)
        self._closed = False
        self.counts: dict[str, int] = {}
        store = get_typestore(Stores.ROS2_HUMBLE)
        self._schemas = {
            name: self._writer.register_msgdef(name, store.generate_msgdef(name, ros_version=2)[0])
            for name in (
                "sensor_msgs/msg/PointCloud2",
                "geometry_msgs/msg/PoseStamped",
                "nav_msgs/msg/Path",
            )
        }
        self._schemas["covis_msgs/msg/Health"] = self._writer.register_msgdef(
            "covis_msgs/msg/Health", HEALTH_MSGDEF
        )

    # -- messages ------------------------------------------------------------------------
    def _write(self, topic: str, schema: str, t_s: float, message: Mapping[str, Any]) -> None:
        if self._closed:
            raise RuntimeError("McapRunWriter is closed")
        ns = stamp_ns(t_s)
        seq = self.counts.get(topic, 0)
        self._writer.write_message(
            topic, self._schemas[schema], dict(message), log_time=ns, publish_time=ns, sequence=seq
        )
        self.counts[topic] = seq + 1

    def write_pointcloud(
        self, topic: str, t_s: float, points_xyz: np.ndarray, *, frame_id: str = "map"
    ) -> None:
        """An unorganized cloud (height 1) with float32 x, y, z fields."""
        pts = np.ascontiguousarray(np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3))
        pts = pts[np.all(np.isfinite(pts), axis=1)].astype("<f4")
        n = int(pts.shape[0])
        fields = [
            {"name": axis, "offset": 4 * k, "datatype": _POINTFIELD_FLOAT32, "count": 1}
            for k, axis in enumerate("xyz")
        ]
        self._write(
            topic,
            "sensor_msgs/msg/PointCloud2",
            t_s,
            {
                "header": _header(t_s, frame_id),
                "height": 1,
                "width": n,
                "fields": fields,
                "is_bigendian": False,
                "point_step": 12,
                "row_step": 12 * n,
                "data": pts.tobytes(),
                "is_dense": True,
            },
        )

    def write_pose(
        self,
        topic: str,
        t_s: float,
        position_xyz: np.ndarray,
        orientation_wxyz: np.ndarray,
        *,
        frame_id: str = "map",
    ) -> None:
        self._write(
            topic,
            "geometry_msgs/msg/PoseStamped",
            t_s,
            {"header": _header(t_s, frame_id), "pose": _pose(position_xyz, orientation_wxyz)},
        )

    def write_path(
        self,
        topic: str,
        t_s: float,
        sample_t_s: np.ndarray,
        positions_xyz: np.ndarray,
        yaws_rad: np.ndarray,
        *,
        frame_id: str = "map",
    ) -> None:
        """A nav_msgs/Path; pose ``k`` is stamped ``t_s + sample_t_s[k]`` (plan time)."""
        ts = np.asarray(sample_t_s, dtype=np.float64).reshape(-1)
        pos = np.asarray(positions_xyz, dtype=np.float64).reshape(-1, 3)
        yaw = np.asarray(yaws_rad, dtype=np.float64).reshape(-1)
        if not (ts.shape[0] == pos.shape[0] == yaw.shape[0]):
            raise ValueError("path samples, positions and yaws differ in length")
        poses = [
            {"header": _header(t_s + float(tk), frame_id), "pose": _pose(p, yaw_to_wxyz(float(y)))}
            for tk, p, y in zip(ts, pos, yaw, strict=True)
        ]
        self._write(
            topic, "nav_msgs/msg/Path", t_s, {"header": _header(t_s, frame_id), "poses": poses}
        )

    def write_health(
        self,
        topic: str,
        t_s: float,
        *,
        n_nodes: int,
        n_edges: int,
        connected: bool,
        algebraic_connectivity: float,
        rigidity_eigenvalue: float,
        infinitesimally_rigid: bool,
        state: str,
        crlb_rmse_m: float | None,
        phase: str = "",
    ) -> None:
        """The health record; an unknown CRLB is written as NaN."""
        self._write(
            topic,
            "covis_msgs/msg/Health",
            t_s,
            {
                "stamp": _time_msg(t_s),
                "n_nodes": int(n_nodes),
                "n_edges": int(n_edges),
                "connected": bool(connected),
                "algebraic_connectivity": float(algebraic_connectivity),
                "rigidity_eigenvalue": float(rigidity_eigenvalue),
                "infinitesimally_rigid": bool(infinitesimally_rigid),
                "state": str(state),
                "crlb_rmse_m": float("nan") if crlb_rmse_m is None else float(crlb_rmse_m),
                "phase": str(phase),
            },
        )

    # -- lifecycle -----------------------------------------------------------------------
    def close(self) -> Path:
        """Finish the MCAP (summary, index) and move it into place; returns the path."""
        if not self._closed:
            self._writer.finish()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            os.replace(self._tmp, self.path)
            self._closed = True
        return self.path

    def abort(self) -> None:
        """Drop the partial file (the target path is left untouched)."""
        if not self._closed:
            self._closed = True
            try:
                self._fh.close()
            finally:
                self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> McapRunWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
