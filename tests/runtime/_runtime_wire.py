"""Test helpers for the wire tests: random ROS 2 messages from rosbags' own definitions.

The truth here is rosbags (an independent CDR implementation and the ROS 2 Humble
message definitions it ships): a random message is generated from rosbags' field
definitions, converted field by field (by name) into a covis IDL struct, and both are
serialized.  Used by the test modules and by the writer / sniffer subprocesses.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Nodetype

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)

_INT_RANGES = {
    # rosbags serializes byte/char as int8: 0..127 is the range both sides agree on
    "bool": (0, 2), "byte": (0, 128), "char": (0, 128), "uint8": (0, 256), "int8": (-128, 128),
    "uint16": (0, 1 << 16), "int16": (-(1 << 15), 1 << 15),
    "uint32": (0, 1 << 32), "int32": (-(1 << 31), 1 << 31),
    "uint64": (0, 1 << 63), "int64": (-(1 << 62), 1 << 62),
}
_NP = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "uint8": np.uint8,
       "int8": np.int8, "uint16": np.uint16, "int16": np.int16, "uint32": np.uint32,
       "int32": np.int32, "uint64": np.uint64, "int64": np.int64,
       "float32": np.float32, "float64": np.float64}


def _base(kind: str, rng: np.random.Generator) -> Any:
    if kind == "string":
        n = int(rng.integers(0, 12))
        return "".join(chr(int(c)) for c in rng.integers(97, 123, size=n))
    if kind in ("float32", "float64"):
        v = float(rng.normal(0.0, 100.0))
        return float(np.float32(v)) if kind == "float32" else v
    lo, hi = _INT_RANGES[kind]
    v = int(rng.integers(lo, hi))
    return bool(v) if kind == "bool" else v


def _base_array(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind in ("float32", "float64"):
        return rng.normal(0.0, 100.0, size=n).astype(_NP[kind])
    lo, hi = _INT_RANGES[kind]
    return rng.integers(lo, hi, size=n).astype(_NP[kind])


def random_ros(msgtype: str, rng: np.random.Generator, max_seq: int = 4) -> Any:
    """A random rosbags message of ``msgtype`` (``pkg/msg/Type``), every field filled."""
    cls = TYPESTORE.types[msgtype]
    _, fields = TYPESTORE.fielddefs[msgtype]
    kwargs: dict[str, Any] = {}
    for name, (node, arg) in fields:
        kwargs[name] = _random_field(node, arg, rng, max_seq)
    return cls(**kwargs)


def _random_field(node: Nodetype, arg: Any, rng: np.random.Generator, max_seq: int) -> Any:
    if node == Nodetype.BASE:
        return _base(arg[0], rng)
    if node == Nodetype.NAME:
        return random_ros(arg, rng, max_seq)
    (sub_node, sub_arg), length = arg
    n = length if node == Nodetype.ARRAY else int(rng.integers(0, max_seq + 1))
    if sub_node == Nodetype.BASE and sub_arg[0] != "string":
        if sub_arg[0] in ("uint8", "byte", "char") and node == Nodetype.SEQUENCE:
            n = int(rng.integers(0, 64))   # byte blobs (point cloud / image data)
        return _base_array(sub_arg[0], n, rng)
    return [_random_field(sub_node, sub_arg, rng, max_seq) for _ in range(n)]


def to_covis(ros_msg: Any) -> Any:
    """The same message as a covis IDL struct, built field by field by name."""
    from covis.runtime.msgs import MESSAGE_TYPES

    msgtype = ros_msg.__msgtype__
    _, fields = TYPESTORE.fielddefs[msgtype]
    kwargs = {name: _to_covis_field(node, arg, getattr(ros_msg, name))
              for name, (node, arg) in fields}
    return MESSAGE_TYPES[msgtype](**kwargs)


def _to_covis_field(node: Nodetype, arg: Any, value: Any) -> Any:
    if node == Nodetype.BASE:
        return value
    if node == Nodetype.NAME:
        return to_covis(value)
    (sub_node, sub_arg), _ = arg
    if sub_node == Nodetype.BASE and sub_arg[0] != "string":
        if sub_arg[0] in ("uint8", "byte", "char") and node == Nodetype.SEQUENCE:
            return bytes(np.asarray(value, dtype=np.uint8).tobytes())
        return [x.item() for x in np.asarray(value)]
    return [_to_covis_field(sub_node, sub_arg, v) for v in value]


def plain(ros_msg: Any) -> Any:
    """A rosbags message as nested plain Python (dicts, lists, numbers, strings)."""
    if hasattr(ros_msg, "__msgtype__"):
        _, fields = TYPESTORE.fielddefs[ros_msg.__msgtype__]
        return {name: plain(getattr(ros_msg, name)) for name, _ in fields}
    if isinstance(ros_msg, np.ndarray):
        return ros_msg.tolist()
    if isinstance(ros_msg, list):
        return [plain(v) for v in ros_msg]
    if isinstance(ros_msg, np.generic):
        return ros_msg.item()
    return ros_msg


def ros_cdr(ros_msg: Any) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(ros_msg, ros_msg.__msgtype__))


def strip_padding(payload: bytes) -> bytes:
    """A serialized payload without the RTPS alignment padding its header declares."""
    pad = payload[3] & 0x03 if len(payload) >= 4 else 0
    return payload[: len(payload) - pad] if pad else payload
