# mypy: ignore-errors
# (cyclonedds IDL annotations are runtime types mypy cannot read)
"""Livox ``CustomMsg`` as Cyclone DDS IDL types, on the runtime's ROS 2 message types.

Both Livox ROS 2 drivers define the same fields under two package names:
``livox_interfaces`` (livox_ros2_driver, Livox SDK1: Horizon, Avia, Mid-40/70) and
``livox_ros_driver2`` (Livox SDK2: Mid-360, HAP).  ``CustomPoint``: offset_time (uint32, ns
after ``timebase``), x, y, z (float32, m), reflectivity, tag, line (uint8); ``CustomMsg``:
header, timebase (uint64, ns), point_num (uint32), lidar_id (uint8), rsvd (uint8[3]),
points (CustomPoint[]).  One definition serves both packages (:func:`_custom_types`); the
``Header`` and the DDS type names are :mod:`covis.runtime.msgs`'.

A received ``CustomMsg`` (XCDR1, what ROS 2 sends) is read by
:func:`covis.drivers.livox_cdr.parse_custom_msg`: its ``points`` is then a numpy
structured array over the message's bytes, not a list of ``CustomPoint`` objects (a
Horizon's 240k points/s would not deserialize in time one object per point).
"""
# No ``from __future__ import annotations``: cyclonedds resolves the field types at runtime.
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float32, sequence, uint8, uint32, uint64

from covis.drivers.livox_cdr import parse_custom_msg
from covis.runtime.msgs import Header, Time, dds_name

__all__ = ["PACKAGES", "TYPES"]

PACKAGES = ("livox_interfaces", "livox_ros_driver2")


def _custom_types(pkg: str) -> dict[str, type]:
    """``pkg/msg/CustomPoint`` and ``pkg/msg/CustomMsg`` (same layout in both packages)."""

    @dataclass
    @final
    class CustomPoint(IdlStruct, typename=dds_name(f"{pkg}/msg/CustomPoint")):
        offset_time: uint32 = 0
        x: float32 = 0.0
        y: float32 = 0.0
        z: float32 = 0.0
        reflectivity: uint8 = 0
        tag: uint8 = 0
        line: uint8 = 0

    @dataclass
    @final
    class CustomMsg(IdlStruct, typename=dds_name(f"{pkg}/msg/CustomMsg")):
        header: Header = field(default_factory=Header)
        timebase: uint64 = 0
        point_num: uint32 = 0
        lidar_id: uint8 = 0
        rsvd: array[uint8, 3] = field(default_factory=lambda: [0, 0, 0])
        points: sequence[CustomPoint] = field(default_factory=list)

        @classmethod
        def deserialize(cls, data, has_header=True, use_version_2=None):
            if not has_header or use_version_2 or len(data) < 2 or data[0] != 0 \
                    or data[1] not in (0, 1):
                return super().deserialize(data, has_header=has_header,
                                           use_version_2=use_version_2)
            scan = parse_custom_msg(data)      # the points as one structured array
            return cls(header=Header(stamp=Time(sec=scan.stamp_sec, nanosec=scan.stamp_nanosec),
                                     frame_id=scan.frame_id),
                       timebase=scan.timebase, point_num=scan.point_num, lidar_id=scan.lidar_id,
                       points=scan.points)

    return {f"{pkg}/msg/CustomMsg": CustomMsg, f"{pkg}/msg/CustomPoint": CustomPoint}


TYPES: dict[str, type] = {k: v for pkg in PACKAGES for k, v in _custom_types(pkg).items()}
