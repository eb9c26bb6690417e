"""The topic layout of a covis team on the bus (the table in ``docs/runtime.md``).

UWB ranges keep the TIERS layout ``/uwb/tof/n_{a}/n_{b}/distance`` (published by node
``a``, the initiator), so a recording of the bus replays with the existing localize
configs; per-robot streams live under ``/{robot_id}/...``; the team's products under
``/team/...``.  A UWB node id is the robot id (anchors are robots that do not move).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from covis.runtime.qos import QosProfile

__all__ = [
    "CLOCK",
    "HEALTH",
    "RANGE_PATTERN",
    "ROBOT_STREAMS",
    "SNAPSHOT",
    "SNAPSHOT_REQUEST",
    "TF",
    "TOPIC_TABLE",
    "TopicSpec",
    "parse_range_topic",
    "range_topic",
    "robot_topic",
    "spec_for",
    "validate_robot_id",
]

RANGE_PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"
CLOCK = "/clock"
HEALTH = "/team/health"
SNAPSHOT = "/team/snapshot"
SNAPSHOT_REQUEST = "/team/snapshot_request"
TF = "/tf"
_ID = re.compile(r"[A-Za-z0-9_]+")
_RANGE_RX = re.compile(r"/uwb/tof/n_(?P<a>[A-Za-z0-9_]+?)/n_(?P<b>[A-Za-z0-9_]+)/distance")


def validate_robot_id(robot: str) -> str:
    """A robot id is one ROS name token (letters, digits, underscore); ValueError otherwise."""
    if not _ID.fullmatch(robot):
        raise ValueError(f"robot id {robot!r}: use letters, digits and _ only (a ROS name token)")
    return robot


def range_topic(a: str, b: str) -> str:
    return RANGE_PATTERN.format(a=validate_robot_id(a), b=validate_robot_id(b))


def parse_range_topic(topic: str) -> tuple[str, str] | None:
    """``/uwb/tof/n_a/n_b/distance`` -> (a, b); None for any other topic."""
    m = _RANGE_RX.fullmatch(topic)
    return (m["a"], m["b"]) if m else None


ROBOT_STREAMS = ("odom", "rangefinder", "lidar/points", "depth/image", "depth/camera_info",
                 "cmd", "cmd/velocity", "plan")


def robot_topic(robot: str, stream: str) -> str:
    if stream not in ROBOT_STREAMS:
        raise ValueError(f"unknown robot stream {stream!r} (one of {', '.join(ROBOT_STREAMS)})")
    return f"/{validate_robot_id(robot)}/{stream}"


@dataclass(frozen=True)
class TopicSpec:
    """One row of the topic table: pattern, ROS 2 type, QoS profile, who publishes it."""

    pattern: str
    msgtype: str
    qos: QosProfile
    publisher: str
    roles: tuple[str, ...] = ()
    """Robot roles that publish (per-robot streams) or subscribe (cmd, plan) it."""


TOPIC_TABLE: tuple[TopicSpec, ...] = (
    TopicSpec(RANGE_PATTERN, "sensor_msgs/msg/Range", QosProfile.SENSOR,
              "robot a (UWB initiator)", ("ugv", "mav", "anchor")),
    TopicSpec("/{robot}/odom", "nav_msgs/msg/Odometry", QosProfile.SENSOR,
              "each UGV and MAV (its VIO / wheel odometry, own odom frame)", ("ugv", "mav")),
    TopicSpec("/{robot}/rangefinder", "sensor_msgs/msg/Range", QosProfile.SENSOR,
              "each MAV (downward range finder)", ("mav",)),
    TopicSpec("/{robot}/lidar/points", "sensor_msgs/msg/PointCloud2", QosProfile.SENSOR,
              "each UGV (lidar scan, body frame)", ("ugv",)),
    TopicSpec("/{robot}/depth/image", "sensor_msgs/msg/Image", QosProfile.SENSOR,
              "each MAV (depth, 32FC1 metres or 16UC1 millimetres)", ("mav",)),
    TopicSpec("/{robot}/depth/camera_info", "sensor_msgs/msg/CameraInfo", QosProfile.SENSOR,
              "each MAV (pinhole intrinsics of the depth image)", ("mav",)),
    TopicSpec("/{robot}/cmd", "geometry_msgs/msg/PoseStamped", QosProfile.RELIABLE,
              "team (setpoint of that robot, common frame)", ("ugv", "mav")),
    TopicSpec("/{robot}/cmd/velocity", "geometry_msgs/msg/TwistStamped", QosProfile.RELIABLE,
              "team (the MAV setpoint's velocity, feed-forward; same stamp as its cmd)",
              ("mav",)),
    TopicSpec("/{robot}/plan", "nav_msgs/msg/Path", QosProfile.LATCHED,
              "team (that MAV's planned path)", ("mav",)),
    TopicSpec(HEALTH, "diagnostic_msgs/msg/DiagnosticArray", QosProfile.RELIABLE,
              "team (localization health, phase, robots lost)"),
    TopicSpec(TF, "tf2_msgs/msg/TFMessage", QosProfile.SENSOR,
              "team (estimated poses, common frame)"),
    TopicSpec(SNAPSHOT, "std_msgs/msg/UInt8MultiArray", QosProfile.LATCHED_DEEP,
              "active team instance (its mission's state in chunks, on request)"),
    TopicSpec(SNAPSHOT_REQUEST, "std_msgs/msg/UInt8MultiArray", QosProfile.RELIABLE,
              "a (re)joining team instance (asks the active one for its state)"),
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", QosProfile.CLOCK,
              "simulator (simulation time; absent on real robots)"),
)


def spec_for(topic: str) -> TopicSpec | None:
    """The table row a concrete topic belongs to (None: not a covis topic)."""
    if parse_range_topic(topic) is not None:
        return TOPIC_TABLE[0]
    for spec in TOPIC_TABLE[1:]:
        if "{robot}" not in spec.pattern:
            if topic == spec.pattern:
                return spec
            continue
        suffix = spec.pattern.removeprefix("/{robot}")
        if topic.endswith(suffix):
            robot = topic[1: len(topic) - len(suffix)]
            if _ID.fullmatch(robot):
                return spec
    return None
