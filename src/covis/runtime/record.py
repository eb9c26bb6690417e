"""Record what is on the bus into a rosbag2-compatible MCAP file (``covis record``).

Each received sample is re-serialized to CDR (byte-identical to what ROS 2 writes: see
the wire tests) and stored with its ROS 2 message definition (``ros2msg`` schema, ``cdr``
encoding, MCAP profile ``ros2``), so ``covis localize``, rosbags, ``ros2 bag`` and
Foxglove read the file.  Log time: the receive time on this host (``receive``), or the
message's header stamp (``header``: simulation time under ``covis team up``; messages
without a header keep the receive time).  The file is written to a temporary name next to
the target and renamed on ``close()``; ``abort()`` removes it.

Readers: best effort with a deep history for sensor streams (a best-effort reader also
matches reliable writers), reliable for reliable topics, transient local for latched ones
(so a plan published before the recorder started is still recorded).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from covis.io.atomic import temp_beside
from covis.runtime import msgs
from covis.runtime.bus import Bus, BusReader, Waiter
from covis.runtime.qos import QosProfile
from covis.runtime.topics import spec_for

__all__ = ["BusRecorder", "RecordSummary", "reader_profile"]


def reader_profile(topic: str, reliable: bool = False) -> QosProfile:
    """The QoS a recorder (or echo) subscribes with: matches the topic's writers, keeps up.
    ``reliable``: sensor streams reliable too (a lock-stepped team's writers are)."""
    spec = spec_for(topic)
    if spec is None or spec.qos in (QosProfile.SENSOR, QosProfile.CLOCK):
        return QosProfile.RELIABLE_DEEP if reliable else QosProfile.RECORD
    if spec.qos == QosProfile.RELIABLE:
        return QosProfile.RELIABLE_DEEP
    return spec.qos


@dataclass
class RecordSummary:
    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


class BusRecorder:
    """Subscribes to ``topics`` (topic -> ROS type) and writes every sample to ``path``."""

    def __init__(self, bus: Bus, path: Path, topics: Mapping[str, str],
                 time_source: Literal["receive", "header"] = "receive",
                 reliable: bool = False) -> None:
        from mcap.writer import CompressionType, Writer
        from rosbags.typesys import Stores, get_typestore

        unknown = [t for t in topics.values() if t not in msgs.MESSAGE_TYPES]
        if unknown:
            raise ValueError(f"no covis message type {unknown[0]!r}")
        self.path = Path(path)
        self.time_source = time_source
        self.readers: list[BusReader] = [
            bus.reader(topic, msgs.MESSAGE_TYPES[ty], reader_profile(topic, reliable))
            for topic, ty in topics.items()]
        self._waiter = Waiter(bus, self.readers)
        fd, self._tmp = temp_beside(self.path)
        self._fh = os.fdopen(fd, "wb")
        self._writer: Any = Writer(self._fh, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="covis record")
        store = get_typestore(Stores.ROS2_HUMBLE)
        schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        for topic, ty in topics.items():
            if ty not in schemas:
                text = store.generate_msgdef(ty, ros_version=2)[0]
                schemas[ty] = self._writer.register_schema(name=ty, encoding="ros2msg",
                                                           data=text.encode())
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=schemas[ty])
        self.summary = RecordSummary(self.path, dict.fromkeys(topics, 0))
        self._closed = False

    def poll(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for samples and write all that arrived; how many."""
        if not self._waiter.wait(timeout_s):
            return 0
        n = 0
        for r in self.readers:
            for rec in r.take():
                self.write(rec.topic, rec.msg, rec.recv_ns)
                n += 1
        return n

    def write(self, topic: str, msg: Any, recv_ns: int) -> None:
        t_ns = recv_ns
        if self.time_source == "header" and hasattr(msg, "header"):
            t_ns = max(msgs.ns_from_time(msg.header.stamp), 0)
        seq = self.summary.counts[topic]
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=msg.serialize(),
                                 publish_time=t_ns, sequence=seq)
        self.summary.counts[topic] = seq + 1
        s = self.summary
        s.start_ns = t_ns if s.start_ns is None else min(s.start_ns, t_ns)
        s.end_ns = t_ns if s.end_ns is None else max(s.end_ns, t_ns)

    def close(self) -> RecordSummary:
        """Finish the file and move it into place."""
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._fh.close()
            os.replace(self._tmp, self.path)
        return self.summary

    def abort(self) -> None:
        if not self._closed:
            self._closed = True
            self._fh.close()
            self._tmp.unlink(missing_ok=True)
