"""Recording driver output as a rosbag2-compatible MCAP (``covis localize`` and rosbags read it).

- ``sensor_msgs/msg/Range`` on ``/uwb/tof/n_{node}/n_{peer}/distance``: header stamp = log
  time = receive time; ``frame_id`` ``uwb_n_{node}``; ``radiation_type`` 2 (neither of Range's
  ultrasound/infrared constants fits radio ToF); ``min_range`` 0, ``max_range`` as configured.
- ``nav_msgs/msg/Odometry`` for a vehicle's odometry (PX4 driver), in the team's ENU frame.

The file is written under a temporary name and moved into place by :meth:`close`, so a reader
never sees a half-written MCAP; on Ctrl-C the drivers call ``close`` (what was recorded is
kept), on an internal error ``abort``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from covis.drivers.uwb.driver import RangeSample
from covis.io.atomic import temp_beside

__all__ = ["RANGE_RADIATION_TYPE_UWB", "McapRecorder"]

RANGE_RADIATION_TYPE_UWB = 2


def _time_msg(t_s: float) -> dict[str, int]:
    ns = round(t_s * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


class McapRecorder:
    """Streaming MCAP writer of ranges and odometry (ROS 2 Humble definitions, CDR)."""

    def __init__(self, path: Path, *, max_range_m: float = 100.0) -> None:
        from mcap_ros2.writer import Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self.max_range_m = float(max_range_m)
        fd, self._tmp = temp_beside(self.path)
        self._fh = os.fdopen(fd, "wb")
        self._writer: Any = Writer(self._fh)
        self._closed = False
        self.counts: dict[str, int] = {}
        store = get_typestore(Stores.ROS2_HUMBLE)
        self._schemas = {
            name: self._writer.register_msgdef(name, store.generate_msgdef(name, ros_version=2)[0])
            for name in ("sensor_msgs/msg/Range", "nav_msgs/msg/Odometry")
        }

    def _write(self, topic: str, schema: str, t_s: float, message: dict[str, Any]) -> None:
        if self._closed:
            raise RuntimeError("McapRecorder is closed")
        ns = round(t_s * 1e9)
        seq = self.counts.get(topic, 0)
        self._writer.write_message(topic, self._schemas[schema], message, log_time=ns,
                                   publish_time=ns, sequence=seq)
        self.counts[topic] = seq + 1

    def write_range(self, sample: RangeSample) -> None:
        self._write(sample.topic, "sensor_msgs/msg/Range", sample.t_receive_s, {
            "header": {"stamp": _time_msg(sample.t_receive_s), "frame_id": f"uwb_n_{sample.node}"},
            "radiation_type": RANGE_RADIATION_TYPE_UWB,
            "field_of_view": 0.0,
            "min_range": 0.0,
            "max_range": self.max_range_m,
            "range": float(sample.distance_m),
        })

    def write_odometry(
        self, topic: str, t_s: float, *, frame_id: str, child_frame_id: str,
        position_xyz: np.ndarray, orientation_wxyz: np.ndarray,
        velocity_xyz: np.ndarray | None = None,
    ) -> None:
        p = np.asarray(position_xyz, dtype=np.float64).reshape(3)
        q = np.asarray(orientation_wxyz, dtype=np.float64).reshape(4)
        v = (np.zeros(3) if velocity_xyz is None
             else np.nan_to_num(np.asarray(velocity_xyz, dtype=np.float64).reshape(3)))
        cov = [0.0] * 36
        self._write(topic, "nav_msgs/msg/Odometry", t_s, {
            "header": {"stamp": _time_msg(t_s), "frame_id": frame_id},
            "child_frame_id": child_frame_id,
            "pose": {"pose": {
                "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                "orientation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]),
                                "w": float(q[0])}},
                "covariance": cov},
            "twist": {"twist": {
                "linear": {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])},
                "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                "covariance": cov},
        })

    def close(self) -> Path:
        """Finish the MCAP (summary, index) and move it into place."""
        if not self._closed:
            self._writer.finish()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            os.replace(self._tmp, self.path)
            self._closed = True
        return self.path

    def abort(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._fh.close()
            finally:
                self._tmp.unlink(missing_ok=True)
