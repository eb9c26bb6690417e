"""The hardware team config (``configs/hardware/*.yaml``): one file for a whole team.

Sections (every model forbids unknown keys):

- ``uwb``    serial settings, module short address -> node id, line pattern of peer-to-peer
  firmwares, watchdog and reopen backoff
- ``px4``    defaults for every MAV's PX4 link: namespace, pinned release, stream rate,
  limits, geofence, local-frame placement in the team frame
- ``robots`` per robot: role, UWB antenna (node id, address, lever arm), the ROS 2 topics of
  its existing sensor drivers (lidar, depth camera, VIO odometry, range finder) with the
  extrinsic ``T_base_sensor`` of each, and a per-MAV ``px4`` block (overrides the defaults)

Frames: ``T_base_sensor`` places the sensor in the robot's base frame (x forward, y left,
z up; ``xyz_m`` translation, ``rpy_rad`` roll-pitch-yaw applied as Rz(yaw) Ry(pitch) Rx(roll)).
The team frame is ENU (x east, y north, z up); PX4's local frame is NED, placed in the team
frame by ``px4.local_frame`` (origin and the team-frame yaw of PX4's north axis).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from covis.drivers.rangefinder import MAX_BEAM_TILT_RAD, beam_tilt_rad
from covis.drivers.uwb.protocols import normalize_address
from covis.errors import InputError
from covis.io.config_file import load_config

__all__ = [
    "DepthCameraConfig",
    "Geofence",
    "HardwareConfig",
    "LidarConfig",
    "OdometryConfig",
    "Px4Config",
    "Px4Limits",
    "Px4LocalFrame",
    "RangefinderConfig",
    "RobotConfig",
    "Transform",
    "UwbAntenna",
    "UwbConfig",
    "load_hardware_config",
]

Vec3 = tuple[float, float, float]
_TOKEN = re.compile(r"[A-Za-z0-9_]+")


def _token(v: str) -> str:
    if not _TOKEN.fullmatch(v):
        raise ValueError(f"{v!r}: a node id is a ROS name token (letters, digits, _)")
    return v


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


def _finite3(v: Vec3) -> Vec3:
    if not all(math.isfinite(x) for x in v):
        raise ValueError("must be three finite numbers")
    return v


class Transform(_Frozen):
    """A rigid transform ``T_parent_child``: translation (m) and roll, pitch, yaw (rad)."""

    xyz_m: Vec3 = (0.0, 0.0, 0.0)
    rpy_rad: Vec3 = (0.0, 0.0, 0.0)

    @field_validator("xyz_m", "rpy_rad")
    @classmethod
    def _finite(cls, v: Vec3) -> Vec3:
        return _finite3(v)

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous matrix, R = Rz(yaw) Ry(pitch) Rx(roll)."""
        r, p, y = self.rpy_rad
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
            math.cos(y), math.sin(y)
        rot = np.array([
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ])
        out = np.eye(4)
        out[:3, :3] = rot
        out[:3, 3] = self.xyz_m
        return out


class UwbConfig(_Frozen):
    """Serial UWB modules (``covis driver uwb``)."""

    baud: int = Field(default=115200, gt=0)
    addresses: dict[str, str] = {}           # module short address (e.g. 5C19) -> node id
    no_frame_timeout_s: float = Field(default=5.0, gt=0)
    shell_probe_s: float = Field(default=0.5, ge=0)
    shell_retry_s: float = Field(default=2.0, gt=0)
    poll_period_s: float = Field(default=0.1, gt=0)
    read_timeout_s: float = Field(default=0.05, gt=0, le=1.0)
    reopen_backoff_initial_s: float = Field(default=0.1, gt=0)
    reopen_backoff_max_s: float = Field(default=2.0, gt=0)
    line_pattern: str | None = None          # regex, named groups peer, distance [node, quality]
    distance_scale_to_m: float = Field(default=1.0, gt=0)
    init_commands: tuple[str, ...] = ()      # sent on each (re)open, line protocol only
    max_range_m: float = Field(default=100.0, gt=0)

    @field_validator("addresses", mode="before")
    @classmethod
    def _addresses(cls, v: Any) -> Any:
        if isinstance(v, dict):
            return {normalize_address(str(k)): _token(str(x)) for k, x in v.items()}
        return v


class UwbAntenna(_Frozen):
    """The robot's UWB module: node id (default: the robot id, the bus convention), short
    address as the module prints it, antenna lever arm in the base frame."""

    node: str | None = None
    address: str | None = None
    T_base_antenna: Transform = Transform()

    @field_validator("node", "address", mode="before")
    @classmethod
    def _str(cls, v: Any) -> Any:
        return str(v) if isinstance(v, int) else v

    @field_validator("node")
    @classmethod
    def _node_token(cls, v: str | None) -> str | None:
        return None if v is None else _token(v)


class LidarConfig(_Frozen):
    """Livox Horizon (livox_ros2_driver, SDK1) or newer units (livox_ros_driver2)."""

    topic: str
    type: Literal[
        "sensor_msgs/msg/PointCloud2",
        "livox_interfaces/msg/CustomMsg",      # livox_ros2_driver (Livox SDK1), Horizon
        "livox_ros_driver2/msg/CustomMsg",     # livox_ros_driver2 (Livox SDK2), Mid-360, HAP
    ] = "sensor_msgs/msg/PointCloud2"
    frame_id: str | None = None
    T_base_sensor: Transform = Transform()


class DepthCameraConfig(_Frozen):
    """realsense2_camera: depth ``Image`` (16UC1, mm) + its ``CameraInfo``."""

    image_topic: str
    info_topic: str
    depth_scale_m: float = Field(default=0.001, gt=0)
    frame_id: str | None = None
    T_base_sensor: Transform = Transform()


class OdometryConfig(_Frozen):
    """The robot's own VIO / wheel odometry."""

    topic: str
    type: Literal["nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped"] = \
        "nav_msgs/msg/Odometry"
    T_base_sensor: Transform = Transform()


class RangefinderConfig(_Frozen):
    """A downward range finder (``sensor_msgs/Range``, measured along its frame's x axis):
    the default mount looks straight down from the base origin (pitch +pi/2); any other
    mount (offset, tilt) is applied by the relay, which publishes the base's height."""

    topic: str
    T_base_sensor: Transform = Transform(rpy_rad=(0.0, math.pi / 2, 0.0))

    @model_validator(mode="after")
    def _beam_down(self) -> RangefinderConfig:
        tilt = beam_tilt_rad(self.T_base_sensor.matrix())
        if tilt > MAX_BEAM_TILT_RAD:
            raise ValueError(
                f"T_base_sensor: the beam (the sensor frame's x axis, as sensor_msgs/Range "
                f"measures) points {math.degrees(tilt):.0f} deg away from straight down "
                f"(at most {math.degrees(MAX_BEAM_TILT_RAD):.0f}); a downward range finder "
                "has rpy_rad [0, 1.5708, 0]")
        return self


class Px4Limits(_Frozen):
    max_speed_xy_mps: float = Field(default=2.0, gt=0)
    max_speed_z_mps: float = Field(default=1.0, gt=0)
    max_yawspeed_radps: float = Field(default=1.0, gt=0)


class Geofence(_Frozen):
    """An axis-aligned box in the team ENU frame; position setpoints are clipped into it."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Geofence:
        _finite3(self.min)
        _finite3(self.max)
        if not all(lo < hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("geofence min must be below max on every axis")
        return self


class Px4LocalFrame(_Frozen):
    """Where PX4's local NED frame sits in the team ENU frame."""

    origin_m: Vec3 = (0.0, 0.0, 0.0)
    north_yaw_rad: float = math.pi / 2   # team-frame yaw of PX4's x (north) axis; pi/2: y up


class Px4Config(_Frozen):
    """One MAV's PX4 link over uXRCE-DDS (``covis driver px4``)."""

    namespace: str = "/fmu"
    release: Literal["1.16"] = "1.16"
    system_id: int = Field(default=1, ge=1, le=255)
    component_id: int = Field(default=1, ge=0, le=255)
    setpoint_rate_hz: float = Field(default=10.0, gt=2.0, le=100.0)
    pre_offboard_s: float = Field(default=1.0, ge=1.0)
    odometry: Literal["vehicle_odometry", "vehicle_local_position"] = "vehicle_odometry"
    limits: Px4Limits = Px4Limits()
    geofence: Geofence | None = None
    engage_tolerance_m: float = Field(default=0.3, ge=0)   # may engage this far outside
    local_frame: Px4LocalFrame = Px4LocalFrame()
    ros_domain_id: int | None = Field(default=None, ge=0, le=232)

    @field_validator("namespace")
    @classmethod
    def _ns(cls, v: str) -> str:
        v = "/" + v.strip("/")
        if v == "/" or any(not part for part in v.split("/")[1:]):
            raise ValueError("must be a ROS namespace such as /fmu or /px4_1/fmu")
        return v


class LaunchHeading(_Frozen):
    """The operator's survey of a robot's odometry (VIO) frame at launch: the yaw of its
    x axis in the team frame and the survey's 1-sigma.  A prior the mission refines from
    the UWB + VIO motion of the calibration manoeuvre, never taken as exact."""

    yaw_deg: float = Field(ge=-360.0, le=360.0)
    sigma_deg: float = Field(default=5.0, gt=0.0, le=180.0)


class RobotConfig(_Frozen):
    role: Literal["ugv", "mav", "anchor"]
    uwb: UwbAntenna | None = None
    lidar: LidarConfig | None = None
    camera: DepthCameraConfig | None = None
    odometry: OdometryConfig | None = None
    rangefinder: RangefinderConfig | None = None
    px4: Px4Config | None = None
    launch_heading: LaunchHeading | None = None

    @model_validator(mode="after")
    def _px4_on_mav(self) -> RobotConfig:
        if self.px4 is not None and self.role != "mav":
            raise ValueError("px4 belongs to a robot with role mav")
        return self


class HardwareConfig(_Frozen):
    uwb: UwbConfig = UwbConfig()
    px4: Px4Config = Px4Config()
    robots: dict[str, RobotConfig] = {}

    @field_validator("robots", mode="before")
    @classmethod
    def _robot_keys(cls, v: Any) -> Any:
        return {_token(str(k)): x for k, x in v.items()} if isinstance(v, dict) else v

    @model_validator(mode="after")
    def _consistent(self) -> HardwareConfig:
        self.address_map()
        nodes = [self.node_of(name) for name, r in self.robots.items() if r.uwb is not None]
        if len(nodes) != len(set(nodes)):
            raise ValueError("two robots carry the same UWB node id")
        return self

    def node_of(self, robot: str) -> str:
        """UWB node id of ``robot``: its ``uwb.node``, else the robot id itself."""
        r = self.robots[robot]
        return r.uwb.node if r.uwb is not None and r.uwb.node is not None else robot

    def address_map(self) -> dict[str, str]:
        """Short address -> node id from ``uwb.addresses`` and every robot's ``uwb``."""
        out = dict(self.uwb.addresses)
        for name, robot in self.robots.items():
            if robot.uwb is None or robot.uwb.address is None:
                continue
            addr = normalize_address(robot.uwb.address)
            node = self.node_of(name)
            if out.get(addr, node) != node:
                raise ValueError(f"robots.{name}.uwb.address {addr} is mapped to node "
                                 f"{out[addr]} in uwb.addresses, not {node}")
            out[addr] = node
        return out

    def px4_for(self, robot: str | None) -> Px4Config:
        """The PX4 block of ``robot`` (or the top-level defaults when None)."""
        if robot is None:
            return self.px4
        r = self.robots.get(robot)
        if r is None:
            raise InputError(f"no robot {robot!r} in robots ({', '.join(self.robots) or 'none'})",
                             field="robots")
        if r.px4 is None:
            raise InputError(f"robot {robot!r} has no px4 block", field=f"robots.{robot}")
        return r.px4


def load_hardware_config(path: Path | None) -> HardwareConfig:
    """Read and validate the YAML (None: all defaults); InputError naming file and field.
    An empty file is an error, as for every other config (leave ``--config`` out for the
    defaults)."""
    if path is None:
        return HardwareConfig()
    return load_config(HardwareConfig, Path(path))
