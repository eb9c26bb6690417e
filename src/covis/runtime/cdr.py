"""Hand codecs of the hot messages' CDR (little-endian XCDR1, ``@final``): ranges and
odometry decoded, the team's estimates (``tf2_msgs/TFMessage``) encoded.

cyclonedds' Python codec interprets each message's type description field by field
(about 150 us for one ``sensor_msgs/Range``, 0.4 ms for an ``Odometry`` with its two
36-double covariances): at 50 robots ranging at 10 Hz that alone is a quarter of a core.
The layouts of these two messages are fixed, so ``struct`` reads them in one pass
(about 12 us per Range, message object included).

``decode(wire, data)`` returns the same message object cyclonedds' ``wire.deserialize``
returns for the same bytes (a test holds that on random messages), or None when the
bytes are not what the fast path reads (another encapsulation such as big-endian CDR,
a truncated or inconsistent payload, a frame id that is not UTF-8): the caller then
falls back to cyclonedds' decoder, which handles or rejects them as before.

``encode_tf(msg)`` is the writer's side for ``TFMessage`` (one per epoch from the team,
a transform per robot): the same bytes as cyclonedds' ``msg.serialize()`` (a test holds
that, and rosbags reads them), 0.3 ms instead of about 5 ms for 50 transforms.

CDR (XCDR1) layout: a 4-byte encapsulation header (``00 01``: little-endian CDR, then two
option bytes), then the payload; every primitive is aligned to its size (8 at most)
relative to the payload's start; a string is a uint32 length (with its NUL) and the
bytes.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any, NamedTuple

from covis.runtime import msgs

__all__ = ["FAST_DECODERS", "FAST_ENCODERS", "FIELD_DECODERS", "RangeFields", "decode",
           "decode_odometry", "decode_range", "decode_range_fields",
           "decode_range_fields_jazzy", "decode_range_jazzy", "encode_tf"]

_HEAD = struct.Struct("<iII")        # stamp.sec, stamp.nanosec, len(frame_id)
_U32 = struct.Struct("<I")
_RANGE = struct.Struct("<4f")        # field_of_view, min_range, max_range, range
_RANGE_J = struct.Struct("<5f")      # ... and Jazzy's variance
_ODOM = struct.Struct("<85d")        # pose 7 + cov 36, twist 6 + cov 36
_LE = b"\x00\x01"                    # CDR_LE encapsulation
_TF_POSE = struct.Struct("<7d")      # translation x y z, rotation x y z w
_STAMP = struct.Struct("<iI")


def _align(off: int, n: int) -> int:
    """``off`` (into the buffer, payload at 4) aligned to ``n`` within the payload."""
    return 4 + ((off - 4 + n - 1) & ~(n - 1))


def _string(data: bytes, off: int) -> tuple[str, int] | None:
    """The CDR string at ``off`` (aligned for its length) and the offset after it."""
    off = _align(off, 4)
    (ln,) = _U32.unpack_from(data, off)
    off += 4
    end = off + ln
    if ln < 1 or end > len(data) or data[end - 1] != 0:
        return None
    return data[off:end - 1].decode("utf-8"), end


def _header(data: bytes) -> tuple[msgs.Header, int] | None:
    if data[:2] != _LE or len(data) < 16:
        return None
    sec, nsec, _ = _HEAD.unpack_from(data, 4)
    s = _string(data, 12)
    if s is None:
        return None
    frame, off = s
    return msgs.Header(stamp=msgs.Time(sec=sec, nanosec=nsec), frame_id=frame), off


def _range_parts(data: bytes, jazzy: bool
                 ) -> tuple[int, int, str, int, tuple[float, ...]] | None:
    """(sec, nanosec, frame_id, radiation_type, (fov, min, max, range[, variance])) of a
    Range's CDR bytes; None: not the fast path's."""
    if data[:2] != _LE or len(data) < 16:
        return None
    sec, nsec, _ = _HEAD.unpack_from(data, 4)
    s = _string(data, 12)
    if s is None:
        return None
    frame, off = s
    if off >= len(data):
        return None
    radiation = data[off]
    off = _align(off + 1, 4)
    layout = _RANGE_J if jazzy else _RANGE
    if off + layout.size > len(data):
        return None
    return sec, nsec, frame, radiation, layout.unpack_from(data, off)


def _range(data: bytes, jazzy: bool) -> msgs.Range | None:
    parts = _range_parts(data, jazzy)
    if parts is None:
        return None
    sec, nsec, frame, radiation, (fov, lo, hi, r) = *parts[:4], parts[4][:4]
    return msgs.Range(header=msgs.Header(stamp=msgs.Time(sec=sec, nanosec=nsec),
                                         frame_id=frame),
                      radiation_type=radiation, field_of_view=fov, min_range=lo,
                      max_range=hi, range=r)


class RangeFields(NamedTuple):
    """What the bus source reads of a ``sensor_msgs/Range``: its header stamp (integer
    ns) and its range (m), straight from the CDR bytes (no message object: the team
    takes 2000 of them a second at 50 robots)."""

    stamp_ns: int
    range_m: float


def _range_fields(data: bytes, jazzy: bool) -> RangeFields | None:
    try:
        parts = _range_parts(data, jazzy)
    except (struct.error, UnicodeDecodeError, IndexError):
        return None
    if parts is None:
        return None
    return RangeFields(parts[0] * 1_000_000_000 + parts[1], parts[4][3])


def decode_range_fields(data: bytes) -> RangeFields | None:
    """A Humble ``sensor_msgs/Range``'s stamp and range from its CDR bytes (None: the
    bytes :func:`decode_range` does not read either)."""
    return _range_fields(data, jazzy=False)


def decode_range_fields_jazzy(data: bytes) -> RangeFields | None:
    """The same of a Jazzy ``sensor_msgs/Range`` (its variance is not read)."""
    return _range_fields(data, jazzy=True)


def decode_range(data: bytes) -> msgs.Range | None:
    """A Humble ``sensor_msgs/Range`` from its CDR bytes (None: not the fast path's)."""
    try:
        return _range(data, jazzy=False)
    except (struct.error, UnicodeDecodeError, IndexError):
        return None


def decode_range_jazzy(data: bytes) -> msgs.Range | None:
    """A Jazzy ``sensor_msgs/Range`` as the Humble one covis reads (variance dropped, as
    :func:`covis.runtime.msgs.range_from_jazzy`)."""
    try:
        return _range(data, jazzy=True)
    except (struct.error, UnicodeDecodeError, IndexError):
        return None


def decode_odometry(data: bytes) -> msgs.Odometry | None:
    """A ``nav_msgs/Odometry`` from its CDR bytes (None: not the fast path's)."""
    try:
        h = _header(data)
        if h is None:
            return None
        header, off = h
        s = _string(data, off)
        if s is None:
            return None
        child, off = s
        off = _align(off, 8)
        if off + _ODOM.size > len(data):
            return None
        v = _ODOM.unpack_from(data, off)
    except (struct.error, UnicodeDecodeError, IndexError):
        return None
    pose = msgs.Pose(position=msgs.Point(x=v[0], y=v[1], z=v[2]),
                     orientation=msgs.Quaternion(x=v[3], y=v[4], z=v[5], w=v[6]))
    twist = msgs.Twist(linear=msgs.Vector3(x=v[43], y=v[44], z=v[45]),
                       angular=msgs.Vector3(x=v[46], y=v[47], z=v[48]))
    return msgs.Odometry(header=header, child_frame_id=child,
                         pose=msgs.PoseWithCovariance(pose=pose, covariance=list(v[7:43])),
                         twist=msgs.TwistWithCovariance(twist=twist,
                                                        covariance=list(v[49:85])))


def _put_string(out: bytearray, text: str) -> None:
    raw = text.encode("utf-8")
    out.extend(b"\x00" * (-(len(out) - 4) % 4))
    out.extend(_U32.pack(len(raw) + 1))
    out.extend(raw)
    out.append(0)


def encode_tf(msg: msgs.TFMessage) -> bytes:
    """``msg`` as little-endian XCDR1 (encapsulation header included), byte for byte what
    cyclonedds' ``msg.serialize()`` gives."""
    out = bytearray(_LE + b"\x00\x00")
    out.extend(_U32.pack(len(msg.transforms)))
    for ts in msg.transforms:
        out.extend(b"\x00" * (-(len(out) - 4) % 4))
        out.extend(_STAMP.pack(ts.header.stamp.sec, ts.header.stamp.nanosec))
        _put_string(out, ts.header.frame_id)
        _put_string(out, ts.child_frame_id)
        out.extend(b"\x00" * (-(len(out) - 4) % 8))
        t, q = ts.transform.translation, ts.transform.rotation
        out.extend(_TF_POSE.pack(t.x, t.y, t.z, q.x, q.y, q.z, q.w))
    return bytes(out)


FAST_ENCODERS: dict[type, Callable[[Any], bytes]] = {msgs.TFMessage: encode_tf}
"""Class on the wire -> the hand encoder (``BusWriter.write`` uses it)."""


FAST_DECODERS: dict[tuple[type, type], Callable[[bytes], Any]] = {
    (msgs.Range, msgs.Range): decode_range,
    (msgs.RangeJazzy, msgs.Range): decode_range_jazzy,
    (msgs.Odometry, msgs.Odometry): decode_odometry,
}
"""(class on the wire, class covis reads) -> the fast decoder."""


FIELD_DECODERS: dict[tuple[type, type], Callable[[bytes], Any]] = {
    (msgs.Range, msgs.Range): decode_range_fields,
    (msgs.RangeJazzy, msgs.Range): decode_range_fields_jazzy,
}
"""(class on the wire, class covis reads) -> the decoder of the fields the bus source
reads (:class:`RangeFields`), for ``BusReader.take_fields``."""


def decode(wire: type, data: bytes, read_as: type | None = None) -> Any:
    """``data`` (CDR of ``wire``) as a ``read_as`` message (default: ``wire``; a Jazzy
    Range can be read as Humble's): the fast decoder when it reads the bytes, else
    cyclonedds' own (``wire.deserialize``, then the Jazzy -> Humble conversion)."""
    read_as = wire if read_as is None else read_as
    fast = FAST_DECODERS.get((wire, read_as))
    if fast is not None:
        msg = fast(data)
        if msg is not None:
            return msg
    msg = wire.deserialize(data)  # type: ignore[attr-defined]
    if read_as is not wire:
        if (wire, read_as) != (msgs.RangeJazzy, msgs.Range):
            raise TypeError(f"cannot read {wire.__name__} as {read_as.__name__}")
        return msgs.range_from_jazzy(msg)
    return msg
