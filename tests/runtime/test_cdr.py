"""The hand CDR decoders (covis.runtime.cdr) read what rosbags writes, as cyclonedds does.

Independent truth: rosbags' own serializer (Humble and Jazzy type stores) makes the bytes
from random messages; the decoded fields must equal the rosbags message's, and the
message must equal cyclonedds' own decode of the same bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from covis.runtime import cdr, msgs

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
JAZZY = get_typestore(Stores.ROS2_JAZZY)


def _f32(x: float) -> float:
    return float(np.float32(x))


def _frame(rng: np.random.Generator) -> str:
    # lengths 0..9 move every later field through each alignment; one non-ASCII id
    return "".join(rng.choice(list("abn_01é"), size=int(rng.integers(0, 10))))


def _header(store, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    T, H = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
    return H(stamp=T(sec=int(rng.integers(-2**31, 2**31)), nanosec=int(rng.integers(0, 10**9))),
             frame_id=_frame(rng))


def _same_header(ours: msgs.Header, theirs) -> None:  # type: ignore[no-untyped-def]
    assert (ours.stamp.sec, ours.stamp.nanosec, ours.frame_id) == (
        theirs.stamp.sec, theirs.stamp.nanosec, theirs.frame_id)


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_ranges_decode_as_rosbags_wrote_them(distro: str) -> None:
    store = HUMBLE if distro == "humble" else JAZZY
    wire = msgs.Range if distro == "humble" else msgs.RangeJazzy
    Range = store.types["sensor_msgs/msg/Range"]
    rng = np.random.default_rng(3)
    for _ in range(200):
        vals = [_f32(v) for v in rng.normal(0.0, 30.0, size=5)]
        kw = dict(header=_header(store, rng), radiation_type=int(rng.integers(0, 256)),
                  field_of_view=vals[0], min_range=vals[1], max_range=vals[2], range=vals[3])
        if distro == "jazzy":
            kw["variance"] = vals[4]
        theirs = Range(**kw)
        data = bytes(store.serialize_cdr(theirs, "sensor_msgs/msg/Range"))
        ours = cdr.decode_range(data) if distro == "humble" else cdr.decode_range_jazzy(data)
        assert ours is not None
        _same_header(ours.header, theirs.header)
        assert (ours.radiation_type, ours.field_of_view, ours.min_range, ours.max_range,
                ours.range) == (theirs.radiation_type, theirs.field_of_view,
                                theirs.min_range, theirs.max_range, theirs.range)
        cyclone = wire.deserialize(data)
        expect = cyclone if distro == "humble" else msgs.range_from_jazzy(cyclone)
        assert cdr.decode(wire, data, msgs.Range) == expect
        # what the bus source reads of it: the stamp (integer ns) and the range
        fields = (cdr.decode_range_fields if distro == "humble"
                  else cdr.decode_range_fields_jazzy)(data)
        assert fields == (theirs.header.stamp.sec * 1_000_000_000
                          + theirs.header.stamp.nanosec, theirs.range)


def test_odometry_decodes_as_rosbags_wrote_it() -> None:
    t = HUMBLE.types
    rng = np.random.default_rng(4)
    for _ in range(100):
        v = rng.normal(size=85)
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=v[3], y=v[4], z=v[5], w=v[6]))
        twist = t["geometry_msgs/msg/Twist"](
            linear=t["geometry_msgs/msg/Vector3"](x=v[43], y=v[44], z=v[45]),
            angular=t["geometry_msgs/msg/Vector3"](x=v[46], y=v[47], z=v[48]))
        theirs = t["nav_msgs/msg/Odometry"](
            header=_header(HUMBLE, rng), child_frame_id=_frame(rng),
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=v[7:43]),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist,
                                                             covariance=v[49:85]))
        data = bytes(HUMBLE.serialize_cdr(theirs, "nav_msgs/msg/Odometry"))
        ours = cdr.decode_odometry(data)
        assert ours is not None
        _same_header(ours.header, theirs.header)
        assert ours.child_frame_id == theirs.child_frame_id
        p, q = ours.pose.pose.position, ours.pose.pose.orientation
        lin, ang = ours.twist.twist.linear, ours.twist.twist.angular
        got = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, *ours.pose.covariance,
               lin.x, lin.y, lin.z, ang.x, ang.y, ang.z, *ours.twist.covariance]
        assert got == list(v)
        assert ours == msgs.Odometry.deserialize(data)


def test_tf_encodes_as_rosbags_serializes_it() -> None:
    t = HUMBLE.types
    rng = np.random.default_rng(5)
    for _ in range(100):
        theirs = t["tf2_msgs/msg/TFMessage"](transforms=[
            t["geometry_msgs/msg/TransformStamped"](
                header=_header(HUMBLE, rng), child_frame_id=_frame(rng),
                transform=t["geometry_msgs/msg/Transform"](
                    translation=t["geometry_msgs/msg/Vector3"](*rng.normal(size=3)),
                    rotation=t["geometry_msgs/msg/Quaternion"](*rng.normal(size=4))))
            for _ in range(int(rng.integers(0, 6)))])
        ours = msgs.TFMessage(transforms=[msgs.TransformStamped(
            header=msgs.Header(stamp=msgs.Time(sec=x.header.stamp.sec,
                                               nanosec=x.header.stamp.nanosec),
                               frame_id=x.header.frame_id),
            child_frame_id=x.child_frame_id,
            transform=msgs.Transform(
                translation=msgs.Vector3(x=x.transform.translation.x,
                                         y=x.transform.translation.y,
                                         z=x.transform.translation.z),
                rotation=msgs.Quaternion(x=x.transform.rotation.x, y=x.transform.rotation.y,
                                         z=x.transform.rotation.z, w=x.transform.rotation.w)))
            for x in theirs.transforms])
        data = cdr.encode_tf(ours)
        assert data == bytes(HUMBLE.serialize_cdr(theirs, "tf2_msgs/msg/TFMessage"))
        assert data == ours.serialize()           # cyclonedds' own codec agrees


def test_what_the_fast_path_does_not_read_goes_to_cyclonedds() -> None:
    from cyclonedds.idl._support import Endianness

    m = msgs.Range(header=msgs.header(1_700_000_000_5, "n_a"), max_range=100.0, range=3.5)
    big = m.serialize(endianness=Endianness.Big)
    assert big[:2] == b"\x00\x00"                 # big-endian CDR: not the fast path's
    assert cdr.decode_range(big) is None
    assert cdr.decode(msgs.Range, big) == m       # cyclonedds reads it
    little = m.serialize()
    assert cdr.decode_range_fields(big) is None
    for cut in (3, 10, 20, len(little) - 1):      # truncated: no message, no exception
        assert cdr.decode_range(little[:cut]) is None
        assert cdr.decode_range_fields(little[:cut]) is None
    bad_nul = bytearray(little)
    bad_nul[16 + 3] = ord("x")                    # the frame id's NUL overwritten
    assert cdr.decode_range(bytes(bad_nul)) is None
    assert cdr.decode_range_fields(bytes(bad_nul)) is None
    nan = msgs.Range(header=msgs.header(5, "n_a"), range=math.nan)
    got = cdr.decode_range(nan.serialize())
    assert got is not None and math.isnan(got.range)
    # read as its own class, a Jazzy Range keeps its variance (no fast path for that)
    jz = msgs.range_to_jazzy(m)
    assert cdr.decode(msgs.RangeJazzy, jz.serialize()) == jz
