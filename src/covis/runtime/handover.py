"""The team's state hand-over: a (re)joining team instance takes the active one's mission.

A team instance that joins while another is active (a restarted primary whose standby
took over) would otherwise start its mission at ``wait_connected`` with nothing of the
team's past: range filters, bias calibration, realization, lidar orientation, odometry
frame offsets, calibration legs, the UGV scan and blind spots, the plan, the merged
clouds.  Instead it asks for the active instance's state and continues from it:

- :func:`encode_snapshot` / :func:`decode_snapshot`: a versioned snapshot of a
  ``Mission`` (the whole object, its localizer, planner and random stream included)
  after the epoch ``t_ns`` it last stepped.  The header names the snapshot format
  (:data:`SNAPSHOT_VERSION`), the covis version and :func:`config_digest` (a hash of the
  resolved demo config: scenario, seed, mission, localizer and planner settings); a
  snapshot of another format or config is refused (:class:`HandoverError`, the joining
  instance says so and keeps its own mission).  The body is a pickle: both ends are
  instances of the same covis version on the team's own bus (the header is checked
  before the body is read); it is not a format for untrusted peers or for storage.
- :func:`snapshot_chunks` / :class:`SnapshotAssembler`: the snapshot as
  ``std_msgs/UInt8MultiArray`` chunks on ``/team/snapshot`` (reliable, transient local,
  keep last 256 chunks of 1 MiB: a reader that joins late still gets every
  chunk of the newest snapshot).  Chunk layout: ``layout.dim[0]`` = (label ``covis-snapshot <id>``, size =
  the snapshot's bytes, stride = the number of chunks), ``layout.data_offset`` = this
  chunk's offset in the snapshot, ``data`` = its bytes.  Requests on
  ``/team/snapshot_request``: ``dim[0].label`` = ``covis-snapshot-request <instance>``.
"""

from __future__ import annotations

import hashlib
import json
import pickle
from dataclasses import dataclass
from typing import Any

from covis.errors import CovisError

__all__ = ["CHUNK_BYTES", "SNAPSHOT_VERSION", "HandoverError", "Snapshot",
           "SnapshotAssembler", "config_digest", "decode_snapshot", "encode_snapshot",
           "request_msg", "request_of", "snapshot_chunks"]

SNAPSHOT_VERSION = 1
"""The snapshot format (header and body); bump it when either changes."""
CHUNK_BYTES = 1024 * 1024
_MAGIC = b"covis-snapshot\n"
_LABEL = "covis-snapshot"
_REQUEST = "covis-snapshot-request"


class HandoverError(CovisError):
    """A snapshot that cannot be installed here (other format, version or config; torn)."""


def config_digest(cfg: Any) -> str:
    """A hash of a resolved config (a pydantic model: every field, defaults included) and
    the covis version: two instances with equal digests build the same mission."""
    import covis

    text = json.dumps({"covis": covis.__version__, "config": cfg.model_dump(mode="json")},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Snapshot:
    """A decoded snapshot: the mission after the epoch ``t_ns``."""

    t_ns: int
    digest: str
    mission: Any


def encode_snapshot(mission: Any, t_ns: int, digest: str) -> bytes:
    """``mission`` (after stepping the epoch ``t_ns``) as bytes: header line, then body."""
    import covis

    head = json.dumps({"version": SNAPSHOT_VERSION, "covis": covis.__version__,
                       "config": digest, "t_ns": int(t_ns)}).encode()
    return _MAGIC + head + b"\n" + pickle.dumps(mission, protocol=pickle.HIGHEST_PROTOCOL)


def decode_snapshot(blob: bytes, digest: str) -> Snapshot:
    """The snapshot in ``blob`` if it is of this format, covis version and config
    ``digest``; :class:`HandoverError` (saying which) otherwise."""
    import covis

    if not blob.startswith(_MAGIC):
        raise HandoverError("not a covis mission snapshot")
    end = blob.find(b"\n", len(_MAGIC))
    try:
        head = json.loads(blob[len(_MAGIC):end])
    except ValueError:
        raise HandoverError("snapshot header: not JSON") from None
    if head.get("version") != SNAPSHOT_VERSION:
        raise HandoverError(f"snapshot format {head.get('version')!r}, this instance "
                            f"reads {SNAPSHOT_VERSION}")
    if head.get("covis") != covis.__version__:
        raise HandoverError(f"snapshot of covis {head.get('covis')!r}, this instance is "
                            f"{covis.__version__}")
    if head.get("config") != digest:
        raise HandoverError(f"snapshot of config {head.get('config')!r}, this instance's "
                            f"config is {digest!r}")
    try:
        mission = pickle.loads(blob[end + 1:])
    except Exception as exc:
        raise HandoverError(f"snapshot body: {type(exc).__name__}: {exc}") from None
    return Snapshot(int(head["t_ns"]), digest, mission)


def snapshot_chunks(blob: bytes, snapshot_id: str,
                    chunk_bytes: int = CHUNK_BYTES) -> list[Any]:
    """``blob`` as ``UInt8MultiArray`` chunks (see the module docstring)."""
    from covis.runtime import msgs

    n = max(1, -(-len(blob) // chunk_bytes))
    if n > 256:
        raise HandoverError(f"snapshot of {len(blob)} bytes: more than 256 chunks of "
                            f"{chunk_bytes} bytes (the topic's history)")
    dim = msgs.MultiArrayDimension(label=f"{_LABEL} {snapshot_id}", size=len(blob),
                                   stride=n)
    return [msgs.UInt8MultiArray(
        layout=msgs.MultiArrayLayout(dim=[dim], data_offset=k * chunk_bytes),
        data=blob[k * chunk_bytes:(k + 1) * chunk_bytes]) for k in range(n)]


class SnapshotAssembler:
    """Chunks in (any order, repeats, several snapshots interleaved), whole snapshots out."""

    def __init__(self) -> None:
        self._parts: dict[str, tuple[int, int, dict[int, bytes]]] = {}

    def add(self, msg: Any) -> bytes | None:
        """One chunk; the whole snapshot once its last missing chunk arrived, else None."""
        from covis.runtime.msgs import as_bytes

        if not msg.layout.dim or not msg.layout.dim[0].label.startswith(_LABEL + " "):
            return None
        dim = msg.layout.dim[0]
        sid = dim.label.removeprefix(_LABEL + " ")
        size, n, parts = self._parts.setdefault(sid, (int(dim.size), int(dim.stride), {}))
        parts[int(msg.layout.data_offset)] = as_bytes(msg.data)
        if len(parts) < n:
            return None
        del self._parts[sid]
        blob = b"".join(parts[k] for k in sorted(parts))
        if len(blob) != size:
            raise HandoverError(f"snapshot {sid}: {len(blob)} bytes assembled, {size} sent")
        return blob


def request_msg(instance: str) -> Any:
    """A request for the active instance's snapshot, from ``instance``."""
    from covis.runtime import msgs

    return msgs.UInt8MultiArray(layout=msgs.MultiArrayLayout(
        dim=[msgs.MultiArrayDimension(label=f"{_REQUEST} {instance}")]))


def request_of(msg: Any) -> str | None:
    """The requesting instance's name (None: not a snapshot request)."""
    if not msg.layout.dim or not msg.layout.dim[0].label.startswith(_REQUEST + " "):
        return None
    name: str = msg.layout.dim[0].label.removeprefix(_REQUEST + " ")
    return name
