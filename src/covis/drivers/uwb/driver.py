"""The UWB driver loop: port -> protocol session -> parser -> stamped ranges -> sinks.

Per (re)open of the port the protocol session brings the module into a streaming state:

- ``dwm1001-shell``: listen ``shell_probe_s`` first (a module left streaming ``lec`` is not
  toggled off), else send two carriage returns (enter the shell), then ``lec``.
- ``dwm1001-tlv``: send ``dwm_loc_get`` (``0x0C 0x00``) every ``poll_period_s``.
- ``line``: send the configured ``init_commands`` once.

Every reading becomes a :class:`RangeSample` stamped with the receive time (wall clock when
the bytes were read, UNIX integer nanoseconds) and named by node ids: the module's own ``--id`` and the peer's address
mapped through ``addresses`` (unmapped peers keep the address as printed).  A port that is open
but yields no valid frame for ``no_frame_timeout_s`` raises :class:`UwbNoDataError` (baud rate
or mode wrong); an unplugged port is reopened with backoff and the outage is kept in
:class:`UwbDiagnostics`.
"""

from __future__ import annotations

import logging
import re
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

from covis.drivers.errors import UwbError, UwbNoDataError
from covis.drivers.uwb.link import LinkGap, ReopeningSerial
from covis.drivers.uwb.protocols import (
    DWM_LOC_GET_REQUEST,
    FrameParser,
    LinePatternParser,
    ShellLecParser,
    TlvLocParser,
    normalize_address,
)

__all__ = [
    "RANGE_TOPIC",
    "RangeSample",
    "RangeSink",
    "UwbDiagnostics",
    "UwbDriver",
    "UwbSessionConfig",
    "make_parser",
    "range_topic",
]

log = logging.getLogger(__name__)

RANGE_TOPIC = "/uwb/tof/n_{node}/n_{peer}/distance"
_ROS_TOKEN = re.compile(r"[A-Za-z0-9_]+")


def range_topic(node: str, peer: str) -> str:
    """The TIERS layout every covis range consumer reads: ``/uwb/tof/n_{a}/n_{b}/distance``."""
    return RANGE_TOPIC.format(node=node, peer=peer)


@dataclass(frozen=True)
class RangeSample:
    """One distance between two nodes, stamped with the time covis received it."""

    node: str          # the reporting node's id
    peer: str          # the peer's node id (or its address as printed when unmapped)
    distance_m: float
    t_receive_ns: int  # wall clock (UNIX integer ns) when the bytes were read
    quality: int | None = None

    @property
    def topic(self) -> str:
        return range_topic(self.node, self.peer)


class RangeSink(Protocol):
    """Where samples go: an MCAP recorder, a bus publisher (when the runtime is up)."""

    def write_range(self, sample: RangeSample) -> None: ...


@dataclass(frozen=True)
class UwbSessionConfig:
    """How to talk to the module; plain values (the YAML config maps onto these)."""

    protocol: str
    no_frame_timeout_s: float = 5.0
    shell_probe_s: float = 0.5
    shell_retry_s: float = 2.0
    poll_period_s: float = 0.1
    init_commands: tuple[str, ...] = ()
    line_pattern: str | None = None
    distance_scale_to_m: float = 1.0


@dataclass(frozen=True)
class UwbDiagnostics:
    """What the driver saw: counts, outages, the time since the last valid frame."""

    port: str
    protocol: str
    node: str
    frames: int
    samples: int
    rejected: int
    garbage_bytes: int
    module_errors: int
    self_pairs_dropped: int
    opens: int
    gaps: tuple[LinkGap, ...]
    per_peer: Mapping[str, int]
    connected: bool

    def as_dict(self) -> dict[str, object]:
        return {
            "port": self.port, "protocol": self.protocol, "node": self.node,
            "frames": self.frames, "samples": self.samples, "rejected": self.rejected,
            "garbage_bytes": self.garbage_bytes, "module_errors": self.module_errors,
            "self_pairs_dropped": self.self_pairs_dropped, "opens": self.opens,
            "connected": self.connected, "per_peer": dict(self.per_peer),
            "gaps": [
                {"lost_ns": g.lost_ns, "back_ns": g.back_ns,
                 "duration_s": round(g.duration_s, 3),
                 "attempts": g.attempts, "reason": g.reason}
                for g in self.gaps
            ],
        }


def make_parser(cfg: UwbSessionConfig) -> FrameParser:
    if cfg.protocol == "dwm1001-shell":
        return ShellLecParser()
    if cfg.protocol == "dwm1001-tlv":
        return TlvLocParser()
    if cfg.protocol == "line":
        if not cfg.line_pattern:
            raise UwbError("uwb.line_pattern: the line protocol needs a pattern in the config")
        return LinePatternParser(cfg.line_pattern, cfg.distance_scale_to_m)
    raise UwbError(f"--protocol: unknown protocol {cfg.protocol!r} "
                   "(dwm1001-shell, dwm1001-tlv, line)")


class UwbDriver:
    """Reads one module; call :meth:`step` in a loop or :meth:`run` until stopped."""

    def __init__(
        self,
        link: ReopeningSerial,
        cfg: UwbSessionConfig,
        *,
        node: str,
        addresses: Mapping[str, str] | None = None,
        sinks: Iterable[RangeSink] = (),
        monotonic: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], int] = time.time_ns,
    ) -> None:
        self.link = link
        self.cfg = cfg
        self.node = str(node)
        if not _ROS_TOKEN.fullmatch(self.node):
            raise UwbError(f"--id: {self.node!r} is not a ROS name token (letters, digits, _)")
        self.addresses = {normalize_address(k): str(v) for k, v in (addresses or {}).items()}
        self.sinks = list(sinks)
        self.parser = make_parser(cfg)
        self._mono = monotonic
        self._wall = wall_clock
        self.samples = 0
        self.self_pairs = 0
        self.per_peer: Counter[str] = Counter()
        self._bytes_since_valid = 0
        self._last_valid = 0.0
        self._session_t0 = 0.0
        self._shell_stage = 0
        self._next_poll = 0.0

    # -- session -------------------------------------------------------------------------
    def start(self) -> None:
        """Open the port (errors name it) and begin a protocol session."""
        self.link.open()
        self._new_session()

    def _new_session(self) -> None:
        now = self._mono()
        self.parser.reset()
        self._last_valid = now
        self._session_t0 = now
        self._bytes_since_valid = 0
        self._shell_stage = 0
        self._next_poll = now
        if self.cfg.protocol == "line":
            for cmd in self.cfg.init_commands:
                self.link.write(cmd.encode("ascii"))

    def _drive_session(self, now: float, streaming: bool) -> None:
        """Send whatever the protocol needs next (non-blocking)."""
        if self.cfg.protocol == "dwm1001-tlv":
            if now >= self._next_poll:
                self.link.write(DWM_LOC_GET_REQUEST)
                self._next_poll = now + self.cfg.poll_period_s
        elif self.cfg.protocol == "dwm1001-shell":
            if streaming:
                if now - self._last_valid <= self.cfg.shell_retry_s:
                    return
                self._shell_stage = 0                  # stream stopped (module reset?)
                self._session_t0 = now - self.cfg.shell_probe_s
            since = now - self._session_t0
            if self._shell_stage == 0 and since >= self.cfg.shell_probe_s:
                self.link.write(b"\r\r")        # enter the shell (two carriage returns)
                self._shell_stage = 1
            elif self._shell_stage == 1 and since >= self.cfg.shell_probe_s + 0.3:
                self.link.write(b"lec\r")       # start the CSV distance stream
                self._shell_stage = 2
            elif self._shell_stage == 2 and since >= self.cfg.shell_probe_s + self.cfg.shell_retry_s:
                self._session_t0 = now - self.cfg.shell_probe_s   # retry \r\r, lec
                self._shell_stage = 0

    # -- loop ----------------------------------------------------------------------------
    def step(self) -> list[RangeSample]:
        """One read: parse, stamp, map, hand to the sinks; raises UwbNoDataError."""
        data, reopened = self.link.read()
        now = self._mono()
        if reopened:
            self._new_session()
            return []
        if not self.link.connected:
            return []
        t_rx = self._wall()
        out: list[RangeSample] = []
        if data:
            self._bytes_since_valid += len(data)
            frames = self.parser.feed(data)
            if frames:
                self._last_valid = now
                self._bytes_since_valid = 0
                self._shell_stage = 3
            for frame in frames:
                for r in frame.readings:
                    sample = self._sample(r.node, r.peer, r.distance_m, r.quality, t_rx)
                    if sample is not None:
                        out.append(sample)
        for s in out:
            for sink in self.sinks:
                sink.write_range(s)
        self._drive_session(now, streaming=self._shell_stage == 3)
        if self.link.connected and now - self._last_valid > self.cfg.no_frame_timeout_s:
            raise UwbNoDataError(self.link.path, self.cfg.protocol, self.cfg.no_frame_timeout_s,
                                 self.link.baud, self._bytes_since_valid)
        return out

    def _sample(self, node_addr: str | None, peer_addr: str, distance_m: float,
                quality: int | None, t_rx: int) -> RangeSample | None:
        node = self.addresses.get(node_addr, node_addr) if node_addr else self.node
        node = re.sub(r"[^A-Za-z0-9_]", "_", node)
        peer = re.sub(r"[^A-Za-z0-9_]", "_", self.addresses.get(peer_addr, peer_addr))
        if peer == node:
            self.self_pairs += 1
            return None
        self.samples += 1
        self.per_peer[peer] += 1
        return RangeSample(node=node, peer=peer, distance_m=distance_m, t_receive_ns=t_rx,
                           quality=quality)

    def run(self, *, should_stop: Callable[[], bool] = lambda: False,
            max_duration_s: float | None = None,
            on_tick: Callable[[UwbDiagnostics], None] | None = None,
            tick_s: float = 5.0) -> UwbDiagnostics:
        """``step`` until ``should_stop()`` or ``max_duration_s``; Ctrl-C propagates."""
        t0 = self._mono()
        next_tick = t0 + tick_s
        while not should_stop():
            self.step()
            now = self._mono()
            if on_tick is not None and now >= next_tick:
                on_tick(self.diagnostics())
                next_tick = now + tick_s
            if max_duration_s is not None and now - t0 >= max_duration_s:
                break
        return self.diagnostics()

    def diagnostics(self) -> UwbDiagnostics:
        st = self.parser.stats
        return UwbDiagnostics(
            port=self.link.path, protocol=self.cfg.protocol, node=self.node, frames=st.frames,
            samples=self.samples, rejected=st.rejected, garbage_bytes=st.garbage_bytes,
            module_errors=st.module_errors, self_pairs_dropped=self.self_pairs,
            opens=self.link.opens, gaps=tuple(self.link.gaps), per_peer=dict(self.per_peer),
            connected=self.link.connected,
        )
