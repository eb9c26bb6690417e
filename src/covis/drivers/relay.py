"""Existing ROS 2 sensor drivers -> the covis bus layout (``covis driver relay``).

Each robot's drivers publish on their own topics (``/ugv1/livox/lidar``,
``/mav1/camera/depth/image_rect_raw``...); the team reads ``/{robot}/lidar/points``,
``/{robot}/depth/image``, ``/{robot}/depth/camera_info``, ``/{robot}/odom``,
``/{robot}/rangefinder`` (``docs/runtime.md``).  The relay subscribes to the topics of the
hardware config and republishes:

- lidar: ``PointCloud2`` or Livox ``CustomMsg`` (livox_ros2_driver's ``livox_interfaces`` or
  livox_ros_driver2's) -> ``PointCloud2`` of x, y, z in the robot's base frame (the config's
  ``T_base_sensor`` applied), frame ``{robot}/base_link``, same stamp;
- odometry (``nav_msgs/Odometry`` or ``PoseStamped``) -> ``Odometry`` of the robot's base:
  the estimator reports its sensor's pose ``T_world_sensor``; the base is
  ``T_world_sensor @ inv(T_base_sensor)`` in the same world frame (whatever its convention:
  gravity-aligned or not), so an identity ``T_base_sensor`` passes the pose unchanged;
- range finder (``sensor_msgs/Range``) -> the base's height above the surface below
  (:func:`covis.drivers.rangefinder.base_height_m`: the mount's offset and tilt, and the
  base's roll and pitch from the robot's latest relayed odometry; level until one
  arrived), frame ``{robot}/base_link``, same stamp; an invalid reading (not finite,
  outside its ``min_range``/``max_range``) stays invalid (NaN).  A straight-down sensor at
  the base origin passes unchanged;
- depth image, camera info: unchanged (the depth camera's extrinsic is applied where the
  depth points are placed, :func:`covis.drivers.topics.camera_extrinsics`).

Messages that cannot be used are counted per reason and dropped, never a crash.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covis.drivers.config import HardwareConfig, Transform
from covis.drivers.errors import DriverError
from covis.drivers.livox_cdr import parse_custom_msg, points_xyz
from covis.drivers.rangefinder import base_height_m, is_straight_down
from covis.drivers.topics import TopicBinding, topic_bindings

__all__ = ["SensorRelay", "base_pose_from_sensor_pose", "livox_points_xyz", "mounted",
           "relayed_range_m", "transform_points"]

_TARGET = {"lidar": "lidar/points", "depth_image": "depth/image",
           "camera_info": "depth/camera_info", "odometry": "odom", "rangefinder": "rangefinder"}


def transform_points(T_base_sensor: np.ndarray, points_xyz: np.ndarray) -> np.ndarray:
    """Points from the sensor frame to the base frame: p_base = R p_sensor + t."""
    pts = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T_base_sensor, dtype=np.float64)
    out: np.ndarray = pts @ T[:3, :3].T + T[:3, 3]
    return out


def base_pose_from_sensor_pose(T_base_sensor: np.ndarray, position_xyz: np.ndarray,
                               orientation_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The base's pose from its sensor's (same world frame): ``T_wb = T_ws @ inv(T_bs)``."""
    from scipy.spatial.transform import Rotation

    from covis.rotations import wxyz_to_matrix

    T_ws = np.eye(4)
    T_ws[:3, :3] = wxyz_to_matrix(np.asarray(orientation_wxyz, dtype=np.float64))
    T_ws[:3, 3] = np.asarray(position_xyz, dtype=np.float64).reshape(3)
    T_wb = T_ws @ np.linalg.inv(np.asarray(T_base_sensor, dtype=np.float64))
    x, y, z, w = Rotation.from_matrix(T_wb[:3, :3]).as_quat()
    q = np.array([w, x, y, z])
    return T_wb[:3, 3].copy(), (q if w >= 0 else -q)


def mounted(binding: TopicBinding) -> bool:
    """The stream needs its mount applied before the team reads it (lidar and odometry:
    a non-identity ``T_base_sensor``; range finder: anything but straight down from the
    base origin)."""
    if binding.kind == "rangefinder":
        return not is_straight_down(binding.T_base_sensor.matrix())
    return binding.kind in ("lidar", "odometry") and binding.T_base_sensor != Transform()


def relayed_range_m(msg: Any, T_base_sensor: np.ndarray,
                    orientation_wxyz: np.ndarray | None) -> float:
    """The base height a range-finder ``Range`` reading gives (NaN for an invalid reading:
    not finite, or outside the message's ``[min_range, max_range]``)."""
    r = float(msg.range)
    lo, hi = float(msg.min_range), float(msg.max_range)
    if not np.isfinite(r) or (np.isfinite(lo) and r < lo) or (np.isfinite(hi) and 0 < hi < r):
        return float("nan")
    return base_height_m(r, T_base_sensor, orientation_wxyz)


def livox_points_xyz(msg: Any) -> np.ndarray:
    """(N, 3) x, y, z of a Livox ``CustomMsg`` (metres), finite only: ``msg`` its CDR bytes,
    or a message whose ``points`` is a structured array (as received, see
    :mod:`covis.drivers.livox_cdr`) or a list of points (built by hand, other readers)."""
    if isinstance(msg, bytes | bytearray | memoryview):
        return points_xyz(parse_custom_msg(msg).points)
    points = msg.points
    if isinstance(points, np.ndarray) and points.dtype.names:
        return points_xyz(points)
    pts = np.array([[p.x, p.y, p.z] for p in points], dtype=np.float64).reshape(-1, 3)
    return pts[np.all(np.isfinite(pts), axis=1)]


@dataclass
class _Route:
    robot: str
    kind: str
    src_type: str
    reader: Any
    writer: Any
    T: np.ndarray
    relayed: int = 0


@dataclass
class SensorRelay:
    """One relay per robot computer; :meth:`step` moves what arrived."""

    bus: Any
    hw: HardwareConfig
    robot: str
    dropped: Counter[str] = field(default_factory=Counter)
    attitude_wxyz: np.ndarray | None = None
    """The base's latest orientation from the relayed odometry (tilts the range finder)."""

    def __post_init__(self) -> None:
        try:
            from covis.runtime import convert, msgs, qos
        except ImportError:
            raise DriverError("the relay needs the covis DDS runtime (covis.runtime)") from None
        if self.robot not in self.hw.robots:
            raise DriverError(f"--robot: no robot {self.robot!r} in the config")
        self._convert, self._msgs = convert, msgs
        import importlib

        livox = importlib.import_module("covis.drivers.livox_msgs").TYPES
        sensor = qos.QosProfile.SENSOR
        self.routes: list[_Route] = []
        self.direct: list[str] = []
        for b in topic_bindings(self.hw):
            if b.robot != self.robot:
                continue
            src_cls = livox.get(b.msgtype) or msgs.MESSAGE_TYPES[b.msgtype]
            dst_cls = (msgs.PointCloud2 if b.kind == "lidar" else
                       msgs.Odometry if b.kind == "odometry" else src_cls)
            target = f"/{self.robot}/{_TARGET[b.kind]}"
            moved = mounted(b)
            if target == b.topic and dst_cls is src_cls and not moved:
                self.direct.append(b.topic)          # already on the bus as the team reads it
                continue
            if target == b.topic:
                raise DriverError(f"robots.{self.robot}.{b.kind}: topic {b.topic} is the bus "
                                  "topic but needs conversion: give the driver another topic")
            self.routes.append(_Route(
                self.robot, b.kind, b.msgtype, self.bus.reader(b.topic, src_cls, sensor),
                self.bus.writer(target, dst_cls, sensor), b.T_base_sensor.matrix()))

    def step(self) -> int:
        """Relay everything that arrived since the last call; returns how many."""
        n = 0
        for r in self.routes:
            for rec in r.reader.take():
                try:
                    out = self._convert_one(r, rec.msg)
                except self._convert.MessageError as exc:
                    self.dropped[f"{r.kind}:{exc.reason}"] += 1
                    continue
                r.writer.write(out)
                r.relayed += 1
                n += 1
        return n

    def _convert_one(self, r: _Route, msg: Any) -> Any:
        c, m = self._convert, self._msgs
        if r.kind == "lidar":
            pts = (livox_points_xyz(msg) if r.src_type.endswith("CustomMsg")
                   else c.points_from_cloud(msg))
            stamp = m.ns_from_time(msg.header.stamp)
            return c.cloud_msg(transform_points(r.T, pts), stamp, f"{self.robot}/base_link")
        if r.kind == "odometry":
            p, q = base_pose_from_sensor_pose(r.T, *c.pose_from_odom(msg))
            self.attitude_wxyz = q
            if r.src_type != "geometry_msgs/msg/PoseStamped" and np.array_equal(r.T, np.eye(4)):
                return msg
            return c.odom_msg(self.robot, m.ns_from_time(msg.header.stamp), p, q)
        if r.kind == "rangefinder":
            if not isinstance(msg, m.Range):
                raise c.MessageError("wrong_type", type(msg).__name__)
            h = relayed_range_m(msg, r.T, self.attitude_wxyz)
            reach = float(np.linalg.norm(r.T[:3, 3]))
            return m.Range(header=m.header(m.ns_from_time(msg.header.stamp),
                                           f"{self.robot}/base_link"),
                           radiation_type=msg.radiation_type, field_of_view=msg.field_of_view,
                           min_range=0.0, max_range=float(msg.max_range) + reach, range=h)
        return msg
