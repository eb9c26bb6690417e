"""The DDS bus: one Cyclone DDS participant per process, ROS 2 topic and type conventions.

ROS 2 conventions kept here: a ROS topic ``/uwb/tof/n_1/n_2/distance`` is the DDS topic
``rt/uwb/tof/n_1/n_2/distance`` (the ``rt`` prefix rmw_cyclonedds uses for topics),
types carry their ROS 2 DDS names (:mod:`covis.runtime.msgs`), QoS comes from
:mod:`covis.runtime.qos`, and the domain id is ``ROS_DOMAIN_ID`` (default 0).

Networks (``BusConfig.network``):

- ``default``: Cyclone's own configuration (``CYCLONEDDS_URI`` if set, else multicast
  discovery on the default interface), what a ROS 2 system on the same LAN uses.
- ``loopback``: this host only, no multicast: the ``lo`` interface and unicast discovery
  to 127.0.0.1 over participant indices 0..``max_participants`` (tests and CI).
- ``unicast``: a named ``interface`` and explicit ``peers`` (hosts without multicast,
  e.g. network namespaces joined by veth pairs).

``partition`` puts every reader and writer of the bus into one DDS partition: tests use a
unique one so parallel workers on one domain never see each other's messages (ROS 2 uses
no partition; leave it unset to talk to ROS nodes).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from covis.errors import CovisError
from covis.runtime.qos import QosProfile, qos_for

__all__ = [
    "ROS_TOPIC_PREFIX",
    "Bus",
    "BusConfig",
    "BusError",
    "BusReader",
    "BusWriter",
    "Received",
    "Waiter",
    "dds_topic",
    "domain_id_from_env",
    "ros_topic",
]

ROS_TOPIC_PREFIX = "rt"
MAX_DOMAIN_ID = 230
"""Highest domain id whose RTPS ports (7400 + 250 d + ...) stay below 65536 with 100 participants."""


class BusError(CovisError):
    """The DDS bus cannot be used as asked (bad domain id, topic, type or network)."""


def dds_topic(ros: str) -> str:
    """ROS 2 topic name -> DDS topic name (``/a/b`` -> ``rt/a/b``)."""
    if not ros.startswith("/") or ros.endswith("/") or "//" in ros or len(ros) < 2:
        raise BusError(f"topic {ros!r}: a ROS 2 topic is absolute (/a/b), no empty tokens")
    return ROS_TOPIC_PREFIX + ros


def ros_topic(dds: str) -> str | None:
    """DDS topic name -> ROS 2 topic name, None for a topic outside the ``rt/`` namespace."""
    prefix = ROS_TOPIC_PREFIX + "/"
    return dds[len(ROS_TOPIC_PREFIX):] if dds.startswith(prefix) else None


def domain_id_from_env() -> int:
    """``ROS_DOMAIN_ID`` (default 0); BusError for a value that is not 0..230."""
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    try:
        value = int(raw)
    except ValueError:
        raise BusError(f"ROS_DOMAIN_ID={raw!r}: not an integer") from None
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise BusError(f"ROS_DOMAIN_ID={value}: must be 0..{MAX_DOMAIN_ID}")
    return value


class BusConfig(BaseModel):
    """Where the bus lives: DDS domain, network, optional partition."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    domain_id: int = Field(default_factory=domain_id_from_env, ge=0, le=MAX_DOMAIN_ID)
    network: Literal["default", "loopback", "unicast"] = "default"
    interface: str | None = None
    peers: tuple[str, ...] = ()
    partition: str | None = None
    max_participants: int = Field(default=100, ge=1, le=119)
    distro: Literal["humble", "jazzy"] = "humble"
    """ROS 2 message layouts on the wire.  ``jazzy``: ``sensor_msgs/Range`` carries Jazzy's
    ``variance`` (written 0: unknown); covis code keeps using the Humble classes, the bus
    converts at its readers and writers."""

    @model_validator(mode="after")
    def _unicast_needs_peers(self) -> BusConfig:
        if self.network == "unicast" and (not self.interface or not self.peers):
            raise ValueError("network 'unicast' needs an interface and at least one peer")
        return self

    def cyclone_xml(self) -> str | None:
        """The Cyclone DDS configuration of this network (None: Cyclone's default)."""
        if self.network == "default":
            return None
        iface = "lo" if self.network == "loopback" else self.interface
        peers = ("127.0.0.1",) if self.network == "loopback" else self.peers
        peer_xml = "".join(f'<Peer address="{p}"/>' for p in peers)
        return (
            "<CycloneDDS><Domain id=\"any\"><General>"
            f"<Interfaces><NetworkInterface name=\"{iface}\"/></Interfaces>"
            "<AllowMulticast>false</AllowMulticast></General>"
            "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
            f"<MaxAutoParticipantIndex>{self.max_participants}</MaxAutoParticipantIndex>"
            f"<Peers>{peer_xml}</Peers></Discovery>"
            "</Domain></CycloneDDS>"
        )


@dataclass(frozen=True, eq=False)
class Received:
    """One message taken from the bus: ROS topic, message, receive and source times (ns)."""

    topic: str
    msg: Any
    recv_ns: int
    """This host's wall clock (``time.time_ns``) when the message was taken."""
    source_ns: int
    """The writer's DDS source timestamp (the writer host's clock at write time)."""


class BusWriter:
    """A DataWriter on one ROS topic.

    ``wire``: the class on the wire.  When :mod:`covis.runtime.cdr` has a hand encoder for
    it (``TFMessage``), ``write`` puts that encoder's bytes (the same CDR) on the wire
    instead of running cyclonedds' generic codec."""

    def __init__(self, topic: str, writer: Any, encode: Any = None,
                 wire: type | None = None) -> None:
        from covis.runtime.cdr import FAST_ENCODERS

        self.topic = topic
        self._writer = writer
        self._encode = encode
        self._wire = wire
        self._fast = FAST_ENCODERS.get(wire) if wire is not None and encode is None else None

    def write(self, msg: Any) -> None:
        if self._fast is not None and isinstance(msg, self._wire):  # type: ignore[arg-type]
            self._write_raw(self._fast(msg))
            return
        self._writer.write(msg if self._encode is None else self._encode(msg))

    def _write_raw(self, ser: bytes) -> None:
        """CDR bytes as one sample (what cyclonedds' ``DataWriter.write`` does after its
        own serialization: padded to 4 bytes)."""
        from cyclonedds._clayer import ddspy_write
        from cyclonedds.core import DDSException

        ret = ddspy_write(self._writer._ref, ser + b"\0" * (-len(ser) % 4))
        if ret < 0:
            raise DDSException(ret, f"Occurred while writing sample in {self._writer!r}")

    def matched(self) -> int:
        """Number of readers currently matched.

        From the matched status's ``current_count``: cyclonedds' ``get_matched_subscriptions``
        sizes its buffer by a first call and indexes it by a second, and raises
        ``IndexError`` when a reader matches in between."""
        return int(self._writer.get_publication_matched_status().current_count)

    def wait_matched(self, n: int = 1, timeout_s: float = 60.0) -> bool:
        """Block until at least ``n`` readers matched (a readiness handshake); False when
        ``timeout_s`` passed first."""
        return _wait_until(lambda: self.matched() >= n, timeout_s)

    def wait_acked(self, timeout_s: float = 60.0) -> bool:
        """Block until every matched *reliable* reader acknowledged all that was written
        (the samples are in its history); False when ``timeout_s`` passed first."""
        return bool(self._writer.wait_for_acks(round(timeout_s * 1e9)))


class BusReader:
    """A DataReader on one ROS topic; ``take()`` returns what arrived, with receive times.

    ``wire``: the class on the wire.  When :mod:`covis.runtime.cdr` has a hand decoder for
    it (ranges, odometry), ``take`` takes the raw CDR and decodes it there (cyclonedds'
    generic Python codec costs ten times as much); anything that decoder does not read
    goes through cyclonedds' own as before."""

    def __init__(self, topic: str, reader: Any, decode: Any = None, wire: type | None = None,
                 read_as: type | None = None) -> None:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState

        from covis.runtime.cdr import FAST_DECODERS, FIELD_DECODERS

        self.topic = topic
        self._reader = reader
        self._decode = decode
        self._wire = wire
        self._read_as = wire if read_as is None else read_as
        self._fast = wire is not None and (wire, self._read_as) in FAST_DECODERS
        self._fields = (FIELD_DECODERS.get((wire, self._read_as))
                        if wire is not None and self._read_as is not None else None)
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self.condition = ReadCondition(reader, self._mask)

    def take(self, max_n: int = 256) -> list[Received]:
        if self._fast:
            return self._take_raw(max_n)
        samples = self._reader.take(N=max_n)
        now = time.time_ns()
        dec = self._decode
        # invalid samples (instance state changes: a writer left) carry no data
        return [Received(self.topic, s if dec is None else dec(s), now,
                         int(s.sample_info.source_timestamp))
                for s in samples if s.sample_info.valid_data]

    def _take_raw(self, max_n: int) -> list[Received]:
        """``take`` through the hand decoder: cyclonedds' own take, minus its decode."""
        from covis.runtime.cdr import decode

        ret, now = self._take_bytes(max_n)
        wire, read_as = self._wire, self._read_as
        assert wire is not None
        return [Received(self.topic, decode(wire, data, read_as), now,
                         int(info.source_timestamp))
                for data, info in ret if info.valid_data]

    def _take_bytes(self, max_n: int) -> tuple[list[tuple[bytes, Any]], int]:
        """cyclonedds' take without its decode: (CDR bytes, sample info) pairs, and the
        receive time."""
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import DDSException

        ret = ddspy_take(self._reader._ref, self._mask, max_n)
        if isinstance(ret, int):
            raise DDSException(ret, f"Occurred while taking data in {self._reader!r}")
        return ret, time.time_ns()

    @property
    def reads_fields(self) -> bool:
        """Whether :meth:`take_fields` decodes only the fields (a range topic)."""
        return self._fields is not None

    def take_fields(self, max_n: int = 256) -> tuple[list[Any], int]:
        """(messages, receive time): what arrived, without the ``Received`` records; on a
        reader of ranges (:attr:`reads_fields`) each one a :class:`covis.runtime.cdr.RangeFields`
        read straight from the CDR bytes (a message object through the full decoders
        when the field decoder does not read the bytes), else as ``take`` decodes it."""
        if self._fields is None:
            recs = self.take(max_n)
            return [r.msg for r in recs], recs[-1].recv_ns if recs else time.time_ns()
        from covis.runtime.cdr import decode

        ret, now = self._take_bytes(max_n)
        fields, wire, read_as = self._fields, self._wire, self._read_as
        assert wire is not None
        out = []
        for data, info in ret:
            if info.valid_data:
                f = fields(data)
                out.append(f if f is not None else decode(wire, data, read_as))
        return out, now

    def matched(self) -> int:
        """Number of writers currently matched (the matched status's ``current_count``; see
        :meth:`BusWriter.matched`)."""
        return int(self._reader.get_subscription_matched_status().current_count)

    def wait_matched(self, n: int = 1, timeout_s: float = 60.0) -> bool:
        """Block until at least ``n`` writers matched; False when ``timeout_s`` passed."""
        return _wait_until(lambda: self.matched() >= n, timeout_s)


def _wait_until(done: Any, timeout_s: float, poll_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True


_DOMAINS: dict[int, tuple[Any, str | None, int]] = {}
_DOMAINS_LOCK = threading.Lock()


class Bus:
    """One DDS participant; creates readers and writers by ROS topic name and message class."""

    def __init__(self, config: BusConfig | None = None) -> None:
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import Publisher
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import Subscriber

        self.config = config if config is not None else BusConfig()
        did = self.config.domain_id
        xml = self.config.cyclone_xml()
        with _DOMAINS_LOCK:
            held = _DOMAINS.get(did)
            if held is None:
                try:
                    domain = Domain(did, xml) if xml is not None else None
                except Exception as exc:   # cyclonedds raises DDSException for a bad config
                    raise BusError(f"cannot create DDS domain {did}: {exc}") from None
                _DOMAINS[did] = (domain, xml, 1)
            elif held[1] != xml:
                raise BusError(f"DDS domain {did} is already open with another network "
                               "configuration in this process")
            else:
                _DOMAINS[did] = (held[0], held[1], held[2] + 1)
        try:
            self.participant: Any = DomainParticipant(did)
        except Exception as exc:
            self._release()
            raise BusError(f"cannot join DDS domain {did}: {exc}") from None
        part = Qos(Policy.Partition([self.config.partition])) if self.config.partition else None
        self._publisher: Any = Publisher(self.participant, qos=part)
        self._subscriber: Any = Subscriber(self.participant, qos=part)
        self._topics: dict[str, tuple[Any, type]] = {}
        self._close_hooks: list[Any] = []
        self._closed = False

    def on_close(self, hook: Any) -> None:
        """Call ``hook()`` first thing in ``close()`` (threads that use this bus stop there)."""
        self._close_hooks.append(hook)

    def _release(self) -> None:
        did = self.config.domain_id
        with _DOMAINS_LOCK:
            held = _DOMAINS.get(did)
            if held is not None:
                if held[2] <= 1:
                    del _DOMAINS[did]
                else:
                    _DOMAINS[did] = (held[0], held[1], held[2] - 1)

    def _topic(self, topic: str, msgtype: type) -> Any:
        from cyclonedds.topic import Topic

        name = dds_topic(topic)
        held = self._topics.get(name)
        if held is not None:
            if held[1] is not msgtype:
                raise BusError(f"topic {topic!r} is already used with type {held[1].__name__}")
            return held[0]
        try:
            t: Any = Topic(self.participant, name, msgtype)
        except Exception as exc:
            raise BusError(f"topic {topic!r}: {exc}") from None
        self._topics[name] = (t, msgtype)
        return t

    def _wire(self, msgtype: type) -> tuple[type, Any, Any]:
        """The class on the wire for ``msgtype`` under this bus's distro, and the
        (encode, decode) conversions (None: the same class)."""
        from covis.runtime import msgs

        if self.config.distro == "jazzy" and msgtype is msgs.Range:
            return msgs.RangeJazzy, msgs.range_to_jazzy, msgs.range_from_jazzy
        return msgtype, None, None

    def writer(self, topic: str, msgtype: type, profile: QosProfile = QosProfile.SENSOR) -> BusWriter:
        from cyclonedds.pub import DataWriter

        wire, encode, _ = self._wire(msgtype)
        return BusWriter(topic, DataWriter(self._publisher, self._topic(topic, wire),
                                           qos=qos_for(profile)), encode, wire)

    def reader(self, topic: str, msgtype: type, profile: QosProfile = QosProfile.SENSOR) -> BusReader:
        from cyclonedds.sub import DataReader

        wire, _, decode = self._wire(msgtype)
        return BusReader(topic, DataReader(self._subscriber, self._topic(topic, wire),
                                           qos=qos_for(profile)), decode, wire, msgtype)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for hook in reversed(self._close_hooks):
            hook()
        self._close_hooks.clear()
        self.participant = None
        self._publisher = None
        self._subscriber = None
        self._topics.clear()
        self._release()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Waiter:
    """Blocks until one of a fixed set of readers has data (a DDS WaitSet), or until another
    thread calls :meth:`wake` (a guard condition on the same WaitSet)."""

    def __init__(self, bus: Bus, readers: Sequence[BusReader]) -> None:
        from cyclonedds.core import GuardCondition, WaitSet

        self.readers = tuple(readers)
        self._ws = WaitSet(bus.participant)
        for r in self.readers:
            self._ws.attach(r.condition)
        self._guard = GuardCondition(bus.participant)
        self._ws.attach(self._guard)
        # the waitset reports a triggered condition by its attach argument (the address of
        # the int cyclonedds attached it with): address -> reader (None: the guard)
        import ctypes

        self._by_attach: dict[int, BusReader | None] = {
            ctypes.addressof(arg): self.readers[k] if k < len(self.readers) else None
            for k, (_, arg) in enumerate(self._ws.attached)}
        self._xs: Any = None

    def wake(self) -> None:
        """Make the current (or the next) wait return at once, whatever the readers hold."""
        self._guard.set(True)

    def wait(self, timeout_s: float) -> bool:
        """True when data is there, False after ``timeout_s`` without any (or on a wake)."""
        return bool(self.wait_ready(timeout_s))

    def wait_ready(self, timeout_s: float) -> list[BusReader]:
        """The readers that have data (empty after ``timeout_s`` without any, or on a
        :meth:`wake`): a team with thousands of range topics takes from the few that have
        samples, not from all."""
        from cyclonedds.internal import dds_c_t
        from cyclonedds.util import duration

        n = len(self.readers) + 1
        if self._xs is None:
            self._xs = (dds_c_t.attach * n)()
        got = self._ws._waitset_wait(self._ws._ref, self._xs, n,
                                     duration(seconds=max(timeout_s, 0.0)))
        if got < 0:
            from cyclonedds.core import DDSException

            raise DDSException(got, "waiting on the readers")
        ready = [self._by_attach[self._xs[i]] for i in range(min(got, n))]
        if None in ready:                          # woken: reset the guard for next time
            self._guard.take()
        return [r for r in ready if r is not None]
