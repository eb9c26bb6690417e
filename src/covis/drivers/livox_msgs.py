# mypy: ignore-errors
# (cyclonedds IDL annotations are runtime types mypy cannot read)
"""Livox ``CustomMsg`` as Cyclone DDS IDL types (needs :mod:`covis.runtime.msgs` for Header).

Both Livox ROS 2 drivers define the same fields under two package names:
``livox_interfaces`` (livox_ros2_driver, Livox SDK1: Horizon, Avia, Mid-40/70) and
``livox_ros_driver2`` (Livox SDK2: Mid-360, HAP).  ``CustomPoint``: offset_time (uint32, ns
after ``timebase``), x, y, z (float32, m), reflectivity, tag, line (uint8); ``CustomMsg``:
header, timebase (uint64, ns), point_num (uint32), lidar_id (uint8), rsvd (uint8[3]),
points (CustomPoint[]).
"""
# No ``from __future__ import annotations``: cyclonedds resolves the field types at runtime.
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float32, sequence, uint8, uint32, uint64

from covis.runtime.msgs import Header

__all__ = ["TYPES"]


@dataclass
@final
class CustomPointSdk1(IdlStruct, typename="livox_interfaces::msg::dds_::CustomPoint_"):
    offset_time: uint32 = 0
    x: float32 = 0.0
    y: float32 = 0.0
    z: float32 = 0.0
    reflectivity: uint8 = 0
    tag: uint8 = 0
    line: uint8 = 0


@dataclass
@final
class CustomMsgSdk1(IdlStruct, typename="livox_interfaces::msg::dds_::CustomMsg_"):
    header: Header = field(default_factory=Header)
    timebase: uint64 = 0
    point_num: uint32 = 0
    lidar_id: uint8 = 0
    rsvd: array[uint8, 3] = field(default_factory=lambda: [0, 0, 0])
    points: sequence[CustomPointSdk1] = field(default_factory=list)


@dataclass
@final
class CustomPointSdk2(IdlStruct, typename="livox_ros_driver2::msg::dds_::CustomPoint_"):
    offset_time: uint32 = 0
    x: float32 = 0.0
    y: float32 = 0.0
    z: float32 = 0.0
    reflectivity: uint8 = 0
    tag: uint8 = 0
    line: uint8 = 0


@dataclass
@final
class CustomMsgSdk2(IdlStruct, typename="livox_ros_driver2::msg::dds_::CustomMsg_"):
    header: Header = field(default_factory=Header)
    timebase: uint64 = 0
    point_num: uint32 = 0
    lidar_id: uint8 = 0
    rsvd: array[uint8, 3] = field(default_factory=lambda: [0, 0, 0])
    points: sequence[CustomPointSdk2] = field(default_factory=list)


TYPES = {
    "livox_interfaces/msg/CustomMsg": CustomMsgSdk1,
    "livox_interfaces/msg/CustomPoint": CustomPointSdk1,
    "livox_ros_driver2/msg/CustomMsg": CustomMsgSdk2,
    "livox_ros_driver2/msg/CustomPoint": CustomPointSdk2,
}
