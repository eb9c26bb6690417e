"""ROS 2 Humble message types as Cyclone DDS IDL structs (wire-compatible with ROS 2).

Every struct carries the DDS type name ROS 2 gives the message
(``sensor_msgs/msg/Range`` -> ``sensor_msgs::msg::dds_::Range_``) and ``@final``
extensibility, so it serializes as plain little-endian CDR (XCDR1), exactly the bytes
``rosbags`` (and rmw_cyclonedds) produce for the same message; a test holds that for
every type here.  Field names, order and types follow the Humble ``.msg`` definitions.

Humble vs Jazzy: Jazzy's ``sensor_msgs/Range`` appends ``float32 variance``; the
recordings covis reads are Humble, so these are the Humble layouts (a Jazzy node sees a
different type and will not match the Range topics).

API for other packages (drivers, tools): the classes below, :data:`MESSAGE_TYPES`
(ROS name -> class), :func:`ros_name` / :func:`dds_name`, and the helpers
:func:`time_from_ns` / :func:`ns_from_time` / :func:`header`.  Byte arrays
(``uint8[]``) are ``bytes`` both ways (see :func:`_bytes_fields`); :func:`as_bytes`
also takes a list of ints.
"""

# no `from __future__ import annotations`: cyclonedds resolves the annotations at runtime

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
from cyclonedds.idl import IdlStruct

if TYPE_CHECKING:   # what the IDL containers hold, as mypy sees them
    from builtins import list as Seq

    F64x9 = list[float]
    F64x12 = list[float]
    F64x36 = list[float]
    U8Seq = bytes | list[int]
else:
    Seq = types.sequence
    F64x9 = types.array[types.float64, 9]
    F64x12 = types.array[types.float64, 12]
    F64x36 = types.array[types.float64, 36]
    U8Seq = types.sequence[types.uint8]

__all__ = [
    "MESSAGE_TYPES",
    "CameraInfo",
    "Clock",
    "DiagnosticArray",
    "DiagnosticStatus",
    "Header",
    "Image",
    "KeyValue",
    "MultiArrayDimension",
    "MultiArrayLayout",
    "Odometry",
    "Path",
    "Point",
    "PointCloud2",
    "PointField",
    "Pose",
    "PoseStamped",
    "PoseWithCovariance",
    "Quaternion",
    "Range",
    "RangeJazzy",
    "RegionOfInterest",
    "TFMessage",
    "Time",
    "Transform",
    "TransformStamped",
    "Twist",
    "TwistStamped",
    "TwistWithCovariance",
    "UInt8MultiArray",
    "Vector3",
    "as_bytes",
    "dds_name",
    "header",
    "ns_from_time",
    "range_from_jazzy",
    "range_to_jazzy",
    "ros_name",
    "time_from_ns",
]


def dds_name(ros: str) -> str:
    """``pkg/msg/Type`` -> ``pkg::msg::dds_::Type_`` (the DDS type name ROS 2 uses)."""
    pkg, kind, name = ros.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_name(dds: str) -> str:
    """``pkg::msg::dds_::Type_`` -> ``pkg/msg/Type``; ValueError for a non-ROS type name."""
    parts = dds.split("::")
    if len(parts) != 4 or parts[2] != "dds_" or not parts[3].endswith("_"):
        raise ValueError(f"not a ROS 2 DDS type name: {dds!r}")
    return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"


# --- builtin_interfaces, std_msgs, rosgraph_msgs --------------------------------------

@dataclass
@annotate.final
class Time(IdlStruct, typename=dds_name("builtin_interfaces/msg/Time")):
    sec: types.int32 = 0
    nanosec: types.uint32 = 0


@dataclass
@annotate.final
class Header(IdlStruct, typename=dds_name("std_msgs/msg/Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
@annotate.final
class Clock(IdlStruct, typename=dds_name("rosgraph_msgs/msg/Clock")):
    clock: Time = field(default_factory=Time)


# --- geometry_msgs ---------------------------------------------------------------------

@dataclass
@annotate.final
class Point(IdlStruct, typename=dds_name("geometry_msgs/msg/Point")):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0


@dataclass
@annotate.final
class Vector3(IdlStruct, typename=dds_name("geometry_msgs/msg/Vector3")):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0


@dataclass
@annotate.final
class Quaternion(IdlStruct, typename=dds_name("geometry_msgs/msg/Quaternion")):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0
    w: types.float64 = 1.0


@dataclass
@annotate.final
class Pose(IdlStruct, typename=dds_name("geometry_msgs/msg/Pose")):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
@annotate.final
class PoseStamped(IdlStruct, typename=dds_name("geometry_msgs/msg/PoseStamped")):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
@annotate.final
class PoseWithCovariance(IdlStruct, typename=dds_name("geometry_msgs/msg/PoseWithCovariance")):
    pose: Pose = field(default_factory=Pose)
    covariance: F64x36 = field(default_factory=lambda: [0.0] * 36)


@dataclass
@annotate.final
class Twist(IdlStruct, typename=dds_name("geometry_msgs/msg/Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
@annotate.final
class TwistStamped(IdlStruct, typename=dds_name("geometry_msgs/msg/TwistStamped")):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
@annotate.final
class TwistWithCovariance(IdlStruct, typename=dds_name("geometry_msgs/msg/TwistWithCovariance")):
    twist: Twist = field(default_factory=Twist)
    covariance: F64x36 = field(default_factory=lambda: [0.0] * 36)


@dataclass
@annotate.final
class Transform(IdlStruct, typename=dds_name("geometry_msgs/msg/Transform")):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
@annotate.final
class TransformStamped(IdlStruct, typename=dds_name("geometry_msgs/msg/TransformStamped")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


# --- nav_msgs, tf2_msgs ------------------------------------------------------------------

@dataclass
@annotate.final
class Odometry(IdlStruct, typename=dds_name("nav_msgs/msg/Odometry")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
@annotate.final
class Path(IdlStruct, typename=dds_name("nav_msgs/msg/Path")):
    header: Header = field(default_factory=Header)
    poses: Seq[PoseStamped] = field(default_factory=list)


@dataclass
@annotate.final
class TFMessage(IdlStruct, typename=dds_name("tf2_msgs/msg/TFMessage")):
    transforms: Seq[TransformStamped] = field(default_factory=list)


# --- sensor_msgs -------------------------------------------------------------------------

@dataclass
@annotate.final
class Range(IdlStruct, typename=dds_name("sensor_msgs/msg/Range")):
    """Humble layout (no ``variance``). radiation_type: 0 ULTRASOUND, 1 INFRARED."""

    header: Header = field(default_factory=Header)
    radiation_type: types.uint8 = 0
    field_of_view: types.float32 = 0.0
    min_range: types.float32 = 0.0
    max_range: types.float32 = 0.0
    range: types.float32 = 0.0


@dataclass
@annotate.final
class RangeJazzy(IdlStruct, typename=dds_name("sensor_msgs/msg/Range")):
    """Jazzy layout: Humble's plus ``variance`` (0: unknown).  Used on a bus whose
    ``distro`` is ``jazzy`` (``covis.runtime.bus``); covis code sees :class:`Range`."""

    header: Header = field(default_factory=Header)
    radiation_type: types.uint8 = 0
    field_of_view: types.float32 = 0.0
    min_range: types.float32 = 0.0
    max_range: types.float32 = 0.0
    range: types.float32 = 0.0
    variance: types.float32 = 0.0


def range_to_jazzy(msg: Range) -> RangeJazzy:
    """A Humble Range as Jazzy's (variance 0: unknown; the Humble message has none)."""
    return RangeJazzy(header=msg.header, radiation_type=msg.radiation_type,
                      field_of_view=msg.field_of_view, min_range=msg.min_range,
                      max_range=msg.max_range, range=msg.range, variance=0.0)


def range_from_jazzy(msg: RangeJazzy) -> Range:
    """Jazzy's Range as the Humble one covis reads (the variance is dropped)."""
    return Range(header=msg.header, radiation_type=msg.radiation_type,
                 field_of_view=msg.field_of_view, min_range=msg.min_range,
                 max_range=msg.max_range, range=msg.range)


@dataclass
@annotate.final
class PointField(IdlStruct, typename=dds_name("sensor_msgs/msg/PointField")):
    name: str = ""
    offset: types.uint32 = 0
    datatype: types.uint8 = 0
    count: types.uint32 = 0


@dataclass
@annotate.final
class PointCloud2(IdlStruct, typename=dds_name("sensor_msgs/msg/PointCloud2")):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    fields: Seq[PointField] = field(default_factory=list)
    is_bigendian: bool = False
    point_step: types.uint32 = 0
    row_step: types.uint32 = 0
    data: U8Seq = b""
    is_dense: bool = False


@dataclass
@annotate.final
class Image(IdlStruct, typename=dds_name("sensor_msgs/msg/Image")):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    encoding: str = ""
    is_bigendian: types.uint8 = 0
    step: types.uint32 = 0
    data: U8Seq = b""


@dataclass
@annotate.final
class RegionOfInterest(IdlStruct, typename=dds_name("sensor_msgs/msg/RegionOfInterest")):
    x_offset: types.uint32 = 0
    y_offset: types.uint32 = 0
    height: types.uint32 = 0
    width: types.uint32 = 0
    do_rectify: bool = False


@dataclass
@annotate.final
class CameraInfo(IdlStruct, typename=dds_name("sensor_msgs/msg/CameraInfo")):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    distortion_model: str = ""
    d: Seq[types.float64] = field(default_factory=list)
    k: F64x9 = field(default_factory=lambda: [0.0] * 9)
    r: F64x9 = field(default_factory=lambda: [0.0] * 9)
    p: F64x12 = field(default_factory=lambda: [0.0] * 12)
    binning_x: types.uint32 = 0
    binning_y: types.uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


# --- diagnostic_msgs ---------------------------------------------------------------------

@dataclass
@annotate.final
class KeyValue(IdlStruct, typename=dds_name("diagnostic_msgs/msg/KeyValue")):
    key: str = ""
    value: str = ""


@dataclass
@annotate.final
class DiagnosticStatus(IdlStruct, typename=dds_name("diagnostic_msgs/msg/DiagnosticStatus")):
    """level: 0 OK, 1 WARN, 2 ERROR, 3 STALE (``byte`` in the .msg: one octet)."""

    level: types.uint8 = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: Seq[KeyValue] = field(default_factory=list)


@dataclass
@annotate.final
class DiagnosticArray(IdlStruct, typename=dds_name("diagnostic_msgs/msg/DiagnosticArray")):
    header: Header = field(default_factory=Header)
    status: Seq[DiagnosticStatus] = field(default_factory=list)


# --- std_msgs (the team's state hand-over, covis.runtime.handover) ----------------------

@dataclass
@annotate.final
class MultiArrayDimension(IdlStruct, typename=dds_name("std_msgs/msg/MultiArrayDimension")):
    label: str = ""
    size: types.uint32 = 0
    stride: types.uint32 = 0


@dataclass
@annotate.final
class MultiArrayLayout(IdlStruct, typename=dds_name("std_msgs/msg/MultiArrayLayout")):
    dim: Seq[MultiArrayDimension] = field(default_factory=list)
    data_offset: types.uint32 = 0


@dataclass
@annotate.final
class UInt8MultiArray(IdlStruct, typename=dds_name("std_msgs/msg/UInt8MultiArray")):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: U8Seq = field(default_factory=list)


MESSAGE_TYPES: dict[str, type[IdlStruct]] = {
    ros_name(cls.__idl_typename__): cls
    for cls in (
        Time, Header, Clock, Point, Vector3, Quaternion, Pose, PoseStamped,
        PoseWithCovariance, Twist, TwistStamped, TwistWithCovariance, Transform,
        TransformStamped,
        Odometry, Path, TFMessage, Range, PointField, PointCloud2, Image,
        RegionOfInterest, CameraInfo, KeyValue, DiagnosticStatus, DiagnosticArray,
        MultiArrayDimension, MultiArrayLayout, UInt8MultiArray,
    )
}
"""ROS 2 type name (``sensor_msgs/msg/Range``) -> IDL class, for every type covis speaks."""


def time_from_ns(t_ns: int) -> Time:
    """Integer nanoseconds -> ``builtin_interfaces/Time`` (sec may be negative, nanosec not)."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def ns_from_time(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def header(t_ns: int, frame_id: str = "") -> Header:
    return Header(stamp=time_from_ns(t_ns), frame_id=frame_id)


def as_bytes(data: object) -> bytes:
    """A ``uint8[]`` field as ``bytes`` (cyclonedds may hand back bytes or a list of ints)."""
    if isinstance(data, bytes | bytearray | memoryview):
        return bytes(data)
    return bytes(list(data))  # type: ignore[call-overload]


def _bytes_fields(cls: type, *names: str) -> None:
    """Serialize and read the ``uint8[]`` fields ``names`` of ``cls`` as one ``bytes``.

    The IDL type stays ``sequence<uint8>`` (the type name and type object peers see), and
    the CDR is the same (uint32 length, then the octets); only cyclonedds' Python codec is
    swapped: its generic sequence machine packs and unpacks every octet as a Python int
    (a 72 kB cloud: tens of thousands of objects per message), the bytes machine copies
    the buffer once.
    """
    from cyclonedds.idl._machinery import BytesMachine, StructMachine

    idl = cls.__idl__  # type: ignore[attr-defined]
    idl.populate()
    for machine in (idl.v1_machine, idl.v2_machine):
        if not isinstance(machine, StructMachine):
            raise TypeError(f"{cls.__name__}: unexpected codec {type(machine).__name__}")
        for name in names:
            machine.members_machines[name] = BytesMachine()  # type: ignore[no-untyped-call]


_bytes_fields(PointCloud2, "data")
_bytes_fields(Image, "data")
_bytes_fields(UInt8MultiArray, "data")
