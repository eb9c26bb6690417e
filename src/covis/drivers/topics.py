"""The team's sensor topics from the hardware config, and the ``covis localize`` config of a
recording made with them.

:func:`topic_bindings` lists, per robot, every stream covis consumes from an existing ROS 2
driver (Livox lidar, RealSense depth + camera info, VIO odometry, range finder) with its
message type and extrinsic ``T_base_sensor`` - what a bus subscriber subscribes to, and the
topics ``covis record`` should capture.  :func:`localize_config` turns the same file into the
YAML ``covis localize`` replays a recording of those topics with (UWB ranges on the TIERS layout
written by ``covis driver uwb``; each robot's odometry and range finder by node id).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covis.drivers.config import HardwareConfig, LidarConfig, Transform
from covis.drivers.rangefinder import is_straight_down
from covis.drivers.uwb.driver import RANGE_TOPIC
from covis.errors import InputError

__all__ = ["R_LINK_OPTICAL", "TopicBinding", "camera_extrinsics", "localize_config",
           "topic_bindings"]

R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Optical frame (OpenCV / REP 103 ``_optical_frame``: x right, y down, z forward) -> the
camera's body frame (``camera_link``: x forward, y left, z up)."""

_ROLE = {"ugv": "ugv", "mav": "mav", "anchor": "anchor"}


def _lidar_topic(robot: str, lidar: LidarConfig) -> str:
    """The body-frame PointCloud2 a replay reads: the driver's own topic when it already is
    one (PointCloud2 with an identity ``T_base_sensor``), else the relay's
    ``/{robot}/lidar/points`` (record with ``covis driver relay`` running)."""
    identity = lidar.T_base_sensor == Transform()
    if lidar.type == "sensor_msgs/msg/PointCloud2" and identity:
        return lidar.topic
    return f"/{robot}/lidar/points"


@dataclass(frozen=True)
class TopicBinding:
    robot: str
    kind: str            # lidar | depth_image | camera_info | odometry | rangefinder
    topic: str
    msgtype: str
    T_base_sensor: Transform

    def as_dict(self) -> dict[str, object]:
        return {"robot": self.robot, "kind": self.kind, "topic": self.topic,
                "type": self.msgtype, "T_base_sensor": {
                    "xyz_m": list(self.T_base_sensor.xyz_m),
                    "rpy_rad": list(self.T_base_sensor.rpy_rad)}}


def topic_bindings(hw: HardwareConfig) -> list[TopicBinding]:
    """Every sensor stream of every robot, in config order."""
    out: list[TopicBinding] = []
    for name, r in hw.robots.items():
        streams: list[tuple[str, str, str, Transform]] = []   # kind, topic, type, extrinsic
        if r.lidar is not None:
            streams.append(("lidar", r.lidar.topic, r.lidar.type, r.lidar.T_base_sensor))
        if r.camera is not None:
            c = r.camera
            streams += [("depth_image", c.image_topic, "sensor_msgs/msg/Image", c.T_base_sensor),
                        ("camera_info", c.info_topic, "sensor_msgs/msg/CameraInfo",
                         c.T_base_sensor)]
        if r.odometry is not None:
            streams.append(("odometry", r.odometry.topic, r.odometry.type,
                            r.odometry.T_base_sensor))
        if r.rangefinder is not None:
            streams.append(("rangefinder", r.rangefinder.topic, "sensor_msgs/msg/Range",
                            r.rangefinder.T_base_sensor))
        out += [TopicBinding(name, kind, topic, msgtype, T) for kind, topic, msgtype, T in streams]
    return out


def camera_extrinsics(hw: HardwareConfig) -> dict[str, np.ndarray]:
    """Per MAV node with a depth camera: ``T_body_cam`` (4x4), depth points in the optical
    frame -> the MAV's base frame, i.e. ``robots.<mav>.camera.T_base_sensor`` (which places
    the camera body, x forward) times :data:`R_LINK_OPTICAL`.  Keyed by UWB node id, the id
    the mission knows the MAV by; what :class:`covis.mission.depth_merge.DepthMerge` takes as
    ``T_body_cam_by_mav``."""
    out: dict[str, np.ndarray] = {}
    for name, r in hw.robots.items():
        if r.role != "mav" or r.camera is None:
            continue
        T_link_optical = np.eye(4)
        T_link_optical[:3, :3] = R_LINK_OPTICAL
        out[hw.node_of(name)] = r.camera.T_base_sensor.matrix() @ T_link_optical
    return out


def _node_of(hw: HardwareConfig, robot: str, field: str) -> str:
    r = hw.robots.get(robot)
    if r is None:
        raise InputError(f"no robot {robot!r} in robots", field=field)
    if r.uwb is None:
        raise InputError(f"robot {robot!r} carries no UWB node", field=field)
    return hw.node_of(robot)


def localize_config(hw: HardwareConfig, *, origin: str, axis: str) -> dict[str, object]:
    """The ``covis localize`` YAML (as a mapping) for a recording of this team.

    ``origin`` / ``axis``: the robots whose UWB nodes fix the estimate's frame.  Ranges are
    stamped with the receive time in both header and bag time (``stamp: header``); a UGV's
    or anchor's antenna height above the ground comes from ``T_base_antenna``, and so does a
    horizontal antenna lever arm (``antenna_m``, body frame, used by the range tracker).  Each node
    gets its odometry (``vio``), and by role its range finder (the driver's topic for a
    straight-down mount at the base origin, else the relay's base-height
    ``/{robot}/rangefinder``), lidar (body frame) and depth camera topics, so the same file
    serves the localization-only replay and the mission's.
    """
    nodes: dict[str, dict[str, object]] = {}
    for name, r in hw.robots.items():
        if r.uwb is None:
            continue
        entry: dict[str, object] = {"role": _ROLE[r.role]}
        if r.odometry is not None:   # the base's pose: the relay's when the mount moves it
            entry["vio"] = (r.odometry.topic if r.odometry.T_base_sensor == Transform()
                            else f"/{name}/odom")
        if r.rangefinder is not None and r.role == "mav":   # the base's height
            entry["rangefinder"] = (
                r.rangefinder.topic if is_straight_down(r.rangefinder.T_base_sensor.matrix())
                else f"/{name}/rangefinder")
        if r.lidar is not None and r.role == "ugv":
            entry["lidar"] = _lidar_topic(name, r.lidar)
        if r.camera is not None and r.role == "mav":
            entry["depth"] = r.camera.image_topic
            entry["camera_info"] = r.camera.info_topic
        ax, ay, az = (float(v) for v in r.uwb.T_base_antenna.xyz_m)
        if r.role != "mav":
            entry["height_m"] = az
        if ax or ay:    # horizontal lever arm, for the range tracker (height_m carries z)
            entry["antenna_m"] = [ax, ay, 0.0]
        nodes[hw.node_of(name)] = entry
    o, a = _node_of(hw, origin, "origin"), _node_of(hw, axis, "axis")
    if o == a:
        raise InputError("origin and axis must be different robots", field="axis")
    pattern = RANGE_TOPIC.replace("{node}", "{a}").replace("{peer}", "{b}")
    return {
        "ranges": {"topic_pattern": pattern, "stamp": "header", "unmatched_topics": "skip",
                   "max_range_m": float(hw.uwb.max_range_m)},
        "nodes": nodes,
        "origin": o,
        "axis": a,
    }
