"""The bus as a message source for the mission: sensor messages in, ``MissionEpoch`` out.

Two layers: :class:`EpochAssembler` is pure (messages with receive times in, epochs out;
no DDS, so its rules are unit-tested), :class:`BusSource` subscribes to a team's topics on
a :class:`covis.runtime.bus.Bus` and yields one epoch per ``epoch_s`` of local time.

Time.  Each robot stamps its messages with its own clock; this host's clock is the
reference.  For every robot, :class:`ClockOffsetEstimator` keeps the sliding-window
minimum of ``receive_ns - stamp_ns`` over its messages: the true offset plus the smallest
transport delay seen in the window (sub-millisecond on a LAN or loopback; on a link whose
minimum delay is d, the estimate is biased by +d).  A message's time in the mission is
its stamp plus its robot's offset.  A sample whose ``receive - stamp`` jumps more than
``max_offset_jump_s`` from the current estimate is dropped as ``bad_stamp`` (a garbage
stamp must not move the clock); the window lets a real clock change through after
``offset_window_s``.

Epochs.  Epoch k ends at ``T_k``; it is emitted once local time passes ``T_k`` plus the
grace (so messages in flight arrive: ``grace_s``, or up to ``max_grace_s`` when the ranges'
recent arrival delays are longer) and holds the messages with mission time in
``(T_{k-1}, T_k]``.  A range whose time is at or before an emitted epoch's end is
``late``.  Per range topic, a stamp equal to the last one is a ``duplicate``, an older one
``out_of_order``; the same two-way result on n_a/n_b and n_b/n_a (equal range, stamps
within ``duplicate_window_s``) is a ``duplicate``.  Garbage (a message of another type,
NaN/inf, negative, beyond ``max_range_m``, a node outside the team, a self pair) is counted
under its reason and dropped; nothing here raises on bad input.
"""

from __future__ import annotations

import heapq
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from covis.graph import RangeMeasurement
from covis.localization import LidarScan, LocalizationEpoch, VioSample
from covis.mission.messages import DepthFrame, MissionEpoch, MissionOutput
from covis.runtime import msgs
from covis.runtime.cdr import RangeFields
from covis.runtime.convert import (
    MessageError,
    check_range,
    depth_from_image,
    intrinsics_from_info,
    points_from_cloud,
    pose_from_odom,
    range_value,
)
from covis.runtime.topics import parse_range_topic, range_topic, robot_topic

__all__ = [
    "BusSource",
    "ClockOffsetEstimator",
    "EpochAssembler",
    "SourceConfig",
    "SourceStats",
    "TeamLayout",
]

Role = Literal["ugv", "mav", "anchor"]
T = TypeVar("T")


class SourceConfig(BaseModel):
    """How the bus source assembles epochs (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    epoch_s: float = Field(default=0.1, gt=0)
    grace_s: float = Field(default=0.03, ge=0)
    """``header`` / ``receive``: an epoch is emitted this long after its end, at least."""
    max_grace_s: float = Field(default=0.5, ge=0)
    """...at most this long: the grace follows the ranges' arrival delay (the 99th
    percentile of receive minus mission time over the last ``delay_window`` ranges: a
    jitter buffer), so a loaded host or link delays the epochs instead of making its
    ranges late."""
    delay_window: int = Field(default=500, gt=0)
    max_range_m: float = Field(default=100.0, gt=0)
    duplicate_window_s: float = Field(default=0.005, ge=0)
    offset_window_s: float = Field(default=10.0, gt=0)
    max_offset_jump_s: float = Field(default=1.0, gt=0)
    stamps: Literal["header", "receive", "sim"] = "header"
    """``receive``: ignore header stamps, time every message by its arrival.  ``sim``:
    lock-step on simulation time (``covis.runtime.lockstep``): header stamps are the
    shared simulation clock, an epoch is each robot's step marker of one tick."""
    wait_s: float = Field(default=3.0, gt=0)
    """``sim``: a robot silent (no beacon, no marker) this long (wall) is not waited for."""
    start_wait_s: float = Field(default=15.0, gt=0)
    """``sim``: the same for the first epoch (every robot of the team is waited for)."""
    skip_when_behind: bool = True
    """``header`` / ``receive``: a consumer late by more than one epoch gets the newest
    due epoch next, holding every message of the epochs it skipped (their ranges are fused
    as one batch); ``SourceStats.skipped`` counts the skipped epoch ends.  Off: every
    epoch is emitted, however late (a slow consumer falls further behind)."""
    drain_s: float = Field(default=0.1, ge=0)
    """``header`` / ``receive``: before emitting an epoch, wait (at most this long) for
    one whole intake pass that began after the epoch was due, so every sample the bus
    delivered by then is in it (a starved intake thread would otherwise make them late)."""
    max_queue: int = Field(default=100_000, gt=0)
    """Samples taken off the bus and not yet assembled, at most (beyond: the oldest are
    dropped as ``queue_full``).  The intake assembles as it takes, so this holds only
    what arrived while the consumer held the assembler."""


@dataclass(frozen=True)
class TeamLayout:
    """Who is on the bus: robot id -> role (the UWB node id is the robot id)."""

    roles: Mapping[str, Role]

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(self.roles)

    def with_role(self, role: Role) -> tuple[str, ...]:
        return tuple(r for r, k in self.roles.items() if k == role)

    def sensor_topics(self) -> dict[str, str]:
        """Topic -> ROS type of every sensor stream the mission consumes from this team."""
        out: dict[str, str] = {}
        for a in self.ids:
            for b in self.ids:
                if a != b:
                    out[range_topic(a, b)] = "sensor_msgs/msg/Range"
        for r, role in self.roles.items():
            if role in ("ugv", "mav"):
                out[robot_topic(r, "odom")] = "nav_msgs/msg/Odometry"
            if role == "ugv":
                out[robot_topic(r, "lidar/points")] = "sensor_msgs/msg/PointCloud2"
            if role == "mav":
                out[robot_topic(r, "rangefinder")] = "sensor_msgs/msg/Range"
                out[robot_topic(r, "depth/image")] = "sensor_msgs/msg/Image"
                out[robot_topic(r, "depth/camera_info")] = "sensor_msgs/msg/CameraInfo"
        return out


def _seconds(t_ns: int) -> float:
    """Integer nanoseconds as seconds, rounded to the nanosecond (the simulator's times)."""
    return round(t_ns * 1e-9, 9)


class ClockOffsetEstimator:
    """Per robot: sliding-window minimum of (receive - stamp), in integer nanoseconds."""

    RESET_AFTER = 20
    """Consecutive rejected samples after which the window restarts (the clock did jump,
    or the first sample was the garbage one)."""

    def __init__(self, window_s: float = 10.0, max_jump_s: float = 1.0) -> None:
        self._window_ns = round(window_s * 1e9)
        self._max_jump_ns = round(max_jump_s * 1e9)
        self._win: dict[str, deque[tuple[int, int]]] = {}
        self._rejected: Counter[str] = Counter()

    def add(self, robot: str, stamp_ns: int, recv_ns: int, earliest_ns: int | None = None
            ) -> bool:
        """Take one sample; False (sample ignored) if it jumps beyond ``max_jump_s``.

        ``earliest_ns``: the earliest the sample can have arrived, when ``recv_ns`` is when
        it was taken (a starved intake takes late what arrived in time); it is kept when
        any arrival in ``[earliest_ns, recv_ns]`` is within ``max_jump_s`` of the offset."""
        delta = recv_ns - stamp_ns
        lo = delta if earliest_ns is None else min(delta, earliest_ns - stamp_ns)
        win = self._win.setdefault(robot, deque())
        if win and (lo > win[0][1] + self._max_jump_ns
                    or delta < win[0][1] - self._max_jump_ns):
            self._rejected[robot] += 1
            if self._rejected[robot] < self.RESET_AFTER:
                return False
            win.clear()
        self._rejected[robot] = 0
        while win and win[-1][1] >= delta:      # monotone deque: the minimum sits in front
            win.pop()
        win.append((recv_ns, delta))
        while win[0][0] < recv_ns - self._window_ns and len(win) > 1:
            win.popleft()
        return True

    def offset_ns(self, robot: str) -> int | None:
        """Estimated (robot clock -> this clock) offset plus minimum delay; None if unseen."""
        win = self._win.get(robot)
        return win[0][1] if win else None

    def offsets_s(self) -> dict[str, float]:
        return {r: w[0][1] * 1e-9 for r, w in self._win.items() if w}


@dataclass
class SourceStats:
    """Counters: messages accepted per kind, dropped per reason."""

    accepted: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    epochs: int = 0
    skipped: int = 0
    """Epoch ends skipped by a consumer that was behind (their messages went into the
    next epoch emitted: ``SourceConfig.skip_when_behind``)."""


class EpochAssembler:
    """Messages (with receive times) in, ``MissionEpoch`` per epoch out; never raises on input."""

    def __init__(self, team: TeamLayout, config: SourceConfig | None = None) -> None:
        self.team = team
        self.config = config if config is not None else SourceConfig()
        self.clock = ClockOffsetEstimator(self.config.offset_window_s,
                                          self.config.max_offset_jump_s)
        self.stats = SourceStats()
        self._nodes = set(team.ids)
        self._mavs = team.with_role("mav")
        self._last_end_ns: int | None = None
        # heap by time: (t_ns, seq, team order of end a, of end b, the range in team order)
        self._ranges: list[tuple[int, int, int, int, RangeMeasurement]] = []
        self._seq = 0
        self._last_stamp: dict[str, int] = {}
        self._last_pair: dict[tuple[str, str], tuple[int, float, str]] = {}
        # per robot, every VIO sample / range-finder reading not yet in an epoch, by time:
        # an epoch takes the newest up to its end (later ones wait for theirs, so a
        # consumer that assembles several ticks' messages at once still gives each tick
        # its own reading)
        self._vio: dict[str, list[tuple[int, VioSample]]] = {}
        self._rf: dict[str, list[tuple[int, float | None]]] = {}
        self._lidar: list[tuple[int, LidarScan]] = []
        self._depth: list[tuple[int, DepthFrame]] = []
        self._intrinsics: dict[str, tuple[float, float, float, float]] = {}
        self._order = {r: k for k, r in enumerate(team.ids)}
        self._dup_window_ns = self.config.duplicate_window_s * 1e9
        self._pairs: dict[str, tuple[str, str] | None] = {}
        self.earliest_ns: int | None = None
        """The earliest the messages now being added can have arrived (``BusSource``: the
        start of the intake pass before the one that took them), for the clock offsets'
        jump test (:meth:`ClockOffsetEstimator.add`); None: at their receive time."""
        self._delays_ns: deque[int] = deque(maxlen=self.config.delay_window)
        # lock-step (stamps "sim"): step markers and what arrived, per (robot, stamp)
        self._markers: dict[int, dict[str, int]] = {}
        self._first_marker_ns: dict[int, int] = {}
        self._arrived: Counter[tuple[str, int]] = Counter()
        self._last_marker_ns: dict[str, int] = {}
        self._newest_mark_ns: dict[str, int] = {}      # robot -> newest tick it marked
        self.absent: set[str] = set()
        """``sim``: robots left out of the last epoch (no marker in time)."""

    # -- intake ------------------------------------------------------------------------
    def _pair(self, topic: str) -> tuple[str, str] | None:
        """``parse_range_topic``, remembered per topic (it runs for every message)."""
        try:
            return self._pairs[topic]
        except KeyError:
            if len(self._pairs) > 100_000:        # garbage topics must not grow it forever
                self._pairs.clear()
            pair = self._pairs[topic] = parse_range_topic(topic)
            return pair

    def _drop(self, reason: str) -> None:
        self.stats.dropped[reason] += 1

    def _time_ns(self, robot: str, msg: object, recv_ns: int) -> int | None:
        """The message's time on this host's clock (None: dropped as bad_stamp)."""
        if self.config.stamps == "receive":
            return recv_ns
        if isinstance(msg, RangeFields):
            return self._stamp_time_ns(robot, msg.stamp_ns, recv_ns)
        hdr = getattr(msg, "header", None)
        if hdr is None:
            return recv_ns
        return self._stamp_time_ns(robot, msgs.ns_from_time(hdr.stamp), recv_ns)

    def _stamp_time_ns(self, robot: str, stamp: int, recv_ns: int) -> int | None:
        """A header stamp's time on this host's clock (None: dropped as bad_stamp)."""
        if self.config.stamps == "receive":
            return recv_ns
        if self.config.stamps == "sim":
            if stamp < 0:
                self._drop("bad_stamp")
                return None
            return stamp
        if stamp <= 0:
            self._drop("bad_stamp")
            return None
        if not self.clock.add(robot, stamp, recv_ns, self.earliest_ns):
            self._drop("bad_stamp")
            return None
        off = self.clock.offset_ns(robot)
        return stamp + (off if off is not None else 0)

    def add(self, topic: str, msg: object, recv_ns: int) -> None:
        """One message as it arrived (any topic, any object: bad ones are counted)."""
        try:
            self._add(topic, msg, recv_ns)
        except MessageError as exc:
            self._drop(exc.reason)
        except (AttributeError, TypeError, ValueError, OverflowError):
            self._drop("malformed")

    def add_marker(self, robot: str, t_ns: int, n_messages: int, recv_ns: int) -> None:
        """Lock-step: ``robot`` published ``n_messages`` for the epoch at ``t_ns``."""
        if robot not in self._nodes:
            self._drop("unknown_node")
            return
        self._last_marker_ns[robot] = recv_ns        # alive (waited for from now on)
        if n_messages < 0:                            # a beacon: alive, nothing else
            return
        if self._last_end_ns is not None and t_ns <= self._last_end_ns:
            self._drop("late")
            return
        self._markers.setdefault(t_ns, {})[robot] = n_messages
        self._first_marker_ns.setdefault(t_ns, recv_ns)
        self._newest_mark_ns[robot] = max(t_ns, self._newest_mark_ns.get(robot, t_ns))

    def _count_arrival(self, topic: str, msg: object) -> None:
        pair = self._pair(topic)
        robot = pair[0] if pair is not None else topic.split("/")[1] if topic.count("/") >= 2 else ""
        try:
            stamp = (msg.stamp_ns if isinstance(msg, RangeFields)
                     else msgs.ns_from_time(msg.header.stamp))   # type: ignore[attr-defined]
        except (AttributeError, TypeError, ValueError, OverflowError):
            return
        self._arrived[(robot, stamp)] += 1

    def alive(self, now_ns: int) -> set[str]:
        """Lock-step: robots whose beacon or marker arrived within ``wait_s`` (generous: a
        starved process's beacon may be late; a killed robot costs one such wait)."""
        wait_ns = self.config.wait_s * 1e9
        return {r for r, seen in self._last_marker_ns.items() if now_ns - seen <= wait_ns}

    def ready(self, now_ns: int) -> int | None:
        """Lock-step: the stamp of the next complete epoch, else None.  Complete: every
        robot alive (beacon or marker within ``wait_s``; every robot of the team, for the
        first epoch, for at most ``start_wait_s``) sent its marker and the messages it
        announced; a robot that already marked a later tick is not waited for."""
        pending = sorted(t for t in self._markers
                         if self._last_end_ns is None or t > self._last_end_ns)
        if not pending:
            return None
        t = pending[0]
        marks = self._markers[t]
        complete = {r for r, n in marks.items() if self._arrived[(r, t)] >= n}
        first = self._last_end_ns is None
        starting = first and now_ns - self._first_marker_ns[t] <= self.config.start_wait_s * 1e9
        expected = set(self._nodes) if starting else self.alive(now_ns)
        # a robot with no marker for t but one for a later tick skipped t (it joined, or
        # came back, after t was stepped; this node joined before): its markers come in
        # order on one reliable writer, so the one for t is not coming
        expected -= {r for r, newest in self._newest_mark_ns.items()
                     if newest > t and r not in marks}
        if not expected <= complete:
            return None
        self.absent = set(self._nodes) - set(marks)
        return t

    def _add(self, topic: str, msg: object, recv_ns: int) -> None:
        if self.config.stamps == "sim":
            self._count_arrival(topic, msg)
        pair = self._pair(topic)
        if pair is not None:
            self._add_range(topic, pair, msg, recv_ns)
            return
        parts = topic.split("/", 2)
        robot, stream = (parts[1], parts[2]) if len(parts) == 3 else ("", "")
        if robot not in self._nodes:
            self._drop("unknown_topic")
            return
        t_ns = self._time_ns(robot, msg, recv_ns)
        if t_ns is None:
            return
        if stream == "odom":
            p, q = pose_from_odom(msg)
            _hold(self._vio, robot, (t_ns, VioSample(_seconds(t_ns), p, q, t_ns=t_ns)))
        elif stream == "rangefinder":
            try:
                h: float | None = range_value(msg, max_range_m=self.config.max_range_m)
            except MessageError as exc:
                if exc.reason == "wrong_type":
                    raise
                h = None                         # no return this time: a dropout, not garbage
            _hold(self._rf, robot, (t_ns, h if h is not None and h > 0 else None))
        elif stream == "lidar/points":
            pts = points_from_cloud(msg)
            self._lidar.append((t_ns, LidarScan(ugv=robot, t_s=_seconds(t_ns), points_xyz=pts,
                                                visible_mavs=(), t_ns=t_ns)))
        elif stream == "depth/camera_info":
            self._intrinsics[robot] = intrinsics_from_info(msg)
        elif stream == "depth/image":
            if robot not in self._intrinsics:
                raise MessageError("depth_without_camera_info")
            fx, fy, cx, cy = self._intrinsics[robot]
            self._depth.append((t_ns, DepthFrame(mav=robot, t_s=_seconds(t_ns),
                                                 depth_m=depth_from_image(msg),
                                                 fx=fx, fy=fy, cx=cx, cy=cy, t_ns=t_ns)))
        else:
            self._drop("unknown_topic")
            return
        self.stats.accepted[stream] += 1

    def _add_range(self, topic: str, pair: tuple[str, str], msg: object, recv_ns: int) -> None:
        """A range message (a ``msgs.Range``, or its :class:`RangeFields` from the bus's
        field decoder: the same checks)."""
        a, b = pair
        if a not in self._nodes or b not in self._nodes:
            raise MessageError("unknown_node", topic)
        if a == b:
            raise MessageError("self_pair", topic)
        if isinstance(msg, RangeFields):
            r, stamp = check_range(msg.range_m, self.config.max_range_m), msg.stamp_ns
        else:
            r = range_value(msg, max_range_m=self.config.max_range_m)
            assert isinstance(msg, msgs.Range)
            stamp = msgs.ns_from_time(msg.header.stamp)
        last = self._last_stamp.get(topic)
        if last is not None and stamp < last:
            raise MessageError("out_of_order", topic)
        if last is not None and stamp == last:
            raise MessageError("duplicate", topic)
        key = (min(a, b), max(a, b))
        prev = self._last_pair.get(key)
        if (prev is not None and prev[2] != topic and prev[1] == r
                and abs(prev[0] - stamp) <= self._dup_window_ns):
            self._last_stamp[topic] = stamp
            raise MessageError("duplicate", topic)
        t_ns = self._stamp_time_ns(a, stamp, recv_ns)
        if t_ns is None:
            return
        if self._last_end_ns is not None and t_ns <= self._last_end_ns:
            self._last_stamp[topic] = stamp
            raise MessageError("late", topic)
        self._last_stamp[topic] = stamp
        self._last_pair[key] = (stamp, r, topic)
        self._delays_ns.append(recv_ns - t_ns)
        self._seq += 1
        oa, ob = self._order[a], self._order[b]
        if oa > ob:                               # canonical: the ends in team order
            a, b, oa, ob = b, a, ob, oa
        heapq.heappush(self._ranges, (t_ns, self._seq, oa, ob,
                                      RangeMeasurement(a, b, r, None, _seconds(t_ns), t_ns)))
        self.stats.accepted["range"] += 1

    def grace_ns(self) -> int:
        """How long after its end an epoch is emitted (see ``SourceConfig.max_grace_s``)."""
        lo, hi = round(self.config.grace_s * 1e9), round(self.config.max_grace_s * 1e9)
        if len(self._delays_ns) < 20:
            return lo
        d = sorted(self._delays_ns)
        return min(max(d[(99 * len(d)) // 100], lo), max(hi, lo))

    # -- output ------------------------------------------------------------------------
    def flush(self, end_ns: int) -> MissionEpoch:
        """The epoch ending at ``end_ns`` (this host's clock): everything timed up to it.

        Within the epoch, messages are in team order (ranges by pair in the team's robot
        order, each pair's ends in that order; VIO, scans and depth frames by robot), not
        in arrival order, so the same messages give the same epoch."""
        canon = []
        while self._ranges and self._ranges[0][0] <= end_ns:   # O(k log n): no rescans
            t, _, oa, ob, m = heapq.heappop(self._ranges)
            canon.append((t, oa, ob, m))
        order = self._order
        canon.sort(key=lambda x: x[:3])
        vio = {r: v for r, v in sorted(_take_newest(self._vio, end_ns).items(),
                                       key=lambda x: order[x[0]])}
        rf_now = _take_newest(self._rf, end_ns)
        rf = {m: rf_now.get(m) for m in self._mavs}
        lidar = tuple(s for t, s in sorted((x for x in self._lidar if x[0] <= end_ns),
                                           key=lambda x: (x[0], order[x[1].ugv])))
        self._lidar = [x for x in self._lidar if x[0] > end_ns]
        depth = tuple(d for t, d in sorted((x for x in self._depth if x[0] <= end_ns),
                                           key=lambda x: (x[0], order[x[1].mav])))
        self._depth = [x for x in self._depth if x[0] > end_ns]
        self._last_end_ns = end_ns
        for t in [t for t in self._markers if t <= end_ns]:
            del self._markers[t]
            self._first_marker_ns.pop(t, None)
        for key in [k for k in self._arrived if k[1] <= end_ns]:
            del self._arrived[key]
        self.stats.epochs += 1
        loc = LocalizationEpoch(t_s=_seconds(end_ns), ranges=tuple(x[3] for x in canon),
                                vio=vio, rangefinder_m=rf, lidar=lidar, t_ns=end_ns)
        return MissionEpoch(localization=loc, depth=depth, t_ns=end_ns)


HELD_PER_ROBOT = 1000
"""VIO samples / range-finder readings held per robot for epochs not yet emitted, at
most (beyond: the oldest go; a garbage stamp far in the future must not grow it)."""


def _hold(held: dict[str, list[tuple[int, T]]], robot: str, item: tuple[int, T]) -> None:
    q = held.setdefault(robot, [])
    q.append(item)
    if len(q) > HELD_PER_ROBOT:
        del q[0]


def _take_newest(held: dict[str, list[tuple[int, T]]], end_ns: int) -> dict[str, T]:
    """Per robot, the newest value timed up to ``end_ns`` (the last to arrive among equal
    times); it and the older ones leave ``held``, later ones stay."""
    out: dict[str, T] = {}
    for r in list(held):
        due = [(t, k) for k, (t, _) in enumerate(held[r]) if t <= end_ns]
        if not due:
            continue
        out[r] = held[r][max(due)[1]][1]
        rest = [x for x in held[r] if x[0] > end_ns]
        if rest:
            held[r] = rest
        else:
            del held[r]
    return out


def _robots_of(topic: str) -> tuple[str, ...]:
    """The robots a message on ``topic`` is from or about (a range: both ends)."""
    pair = parse_range_topic(topic)
    if pair is not None:
        return pair
    parts = topic.strip("/").split("/")
    if topic.startswith("/sim/step/"):
        return (parts[-1],)
    return (parts[0],) if len(parts) >= 2 else ()


class BusSource:
    """A team's sensor streams on the bus as a :class:`covis.mission.MessageSource`.

    ``epochs()`` yields ``MissionEpoch``s: on this host's clock, one per ``epoch_s``
    (stamps ``header`` / ``receive``), or lock-stepped, one per simulation tick once every
    live robot's step marker and messages arrived (stamps ``sim``).  ``act(output)`` hands
    the mission's answer to ``on_output(epoch, output)`` (the team node publishes it).
    An intake thread takes the samples as they arrive, stamps their receive time and
    assembles them (so a mission step that takes long does not make messages look late,
    move the clock offsets, or pile up unassembled: the queue between the two is bounded
    by ``max_queue``).  On the wall clock a consumer that is behind skips to the newest
    due epoch (``skip_when_behind``): the epoch it gets holds every message since the
    last one it took, so the ranges of the skipped epochs are fused as one batch and the
    consumer never falls more than one step behind the bus.  ``now_ns`` is the local
    clock (wall time by default).  The stream ends at ``stop()``.
    """

    BATCH_S = 0.01
    """After a pass over the readers, the intake waits this long before the next one."""
    IDLE_WAIT_S = 0.05
    """A pass waits at most this long for data (it re-checks ``stop()`` after it; a drain
    wakes it at once)."""

    def __init__(self, bus: object, team: TeamLayout, config: SourceConfig | None = None,
                 now_ns: Callable[[], int] = time.time_ns, sensor_qos: str | None = None,
                 on_output: Callable[[MissionEpoch, MissionOutput], None] | None = None
                 ) -> None:
        from covis.runtime.bus import Bus, Waiter
        from covis.runtime.lockstep import step_topic
        from covis.runtime.msgs import MESSAGE_TYPES
        from covis.runtime.qos import QosProfile

        assert isinstance(bus, Bus)
        self.assembler = EpochAssembler(team, config)
        self.config = self.assembler.config
        self.lockstep = self.config.stamps == "sim"
        self._now_ns = now_ns
        self._on_output = on_output
        # best effort (matches any writer) with a deep reader history: a busy team process
        # must not lose the messages of an epoch it has not taken yet; lock-step: reliable
        default = QosProfile.RELIABLE_DEEP if self.lockstep else QosProfile.RECORD
        profile = QosProfile(sensor_qos) if sensor_qos is not None else default
        self.readers = [bus.reader(t, MESSAGE_TYPES[ty], profile)
                        for t, ty in team.sensor_topics().items()]
        self._marker_topics: set[str] = set()
        if self.lockstep:
            for r in team.ids:
                self._marker_topics.add(step_topic(r))
                self.readers.append(bus.reader(step_topic(r), msgs.DiagnosticArray,
                                               QosProfile.RELIABLE_DEEP))
        self._waiter = Waiter(bus, self.readers)
        self._robots_of = {r.topic: _robots_of(r.topic) for r in self.readers}
        self.heard_ns: dict[str, int] = {}
        """Robot -> when (this host's clock) a message from or about it last arrived."""
        self._stopped = False
        self._next_end_ns: int | None = None
        self._queue: deque[tuple[str, object, int, int | None]] = deque()
        self._pass_ns: int | None = None     # when the previous intake pass began
        self._lock = threading.Lock()        # the assembler: intake thread vs consumer
        # the drain barrier: drain requests made, and the newest one an intake pass that
        # looked at the readers after it was made has assembled
        self._drain_asked = 0
        self._drain_done = 0
        self._pass_done = threading.Condition()
        self._arrived = threading.Event()
        self.current: MissionEpoch | None = None
        """The epoch last yielded (``act`` answers it)."""
        self.taken = 0
        """Samples the intake took off the bus (delivered by DDS), assembled or not yet."""
        self._thread = threading.Thread(target=self._intake, name="covis-bus-intake",
                                        daemon=True)
        self._thread.start()
        bus.on_close(self.stop)

    @property
    def stats(self) -> SourceStats:
        return self.assembler.stats

    def stop(self) -> None:
        self._stopped = True
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)

    def _intake(self) -> None:
        while not self._stopped:
            asked = self._drain_asked        # requests made before this pass looks
            took = self._intake_pass(0.0 if asked > self._drain_done else self.IDLE_WAIT_S)
            with self._pass_done:
                self._drain_done = max(self._drain_done, asked)
                self._pass_done.notify_all()
            if took and not self.lockstep and self._drain_asked <= self._drain_done:
                time.sleep(self.BATCH_S)

    def _drain(self) -> None:
        """Wait (at most ``drain_s``) until an intake pass that looked at the readers after
        now has assembled what it took: every sample the bus delivered by now is in.

        The intake is woken (:meth:`covis.runtime.bus.Waiter.wake`) rather than waited
        for: it used to wait out its idle timeout (``IDLE_WAIT_S``, up to twice), which on
        a quiet bus delayed every epoch by 50-100 ms beyond its grace."""
        with self._pass_done:
            self._drain_asked += 1
            target = self._drain_asked
            self._waiter.wake()
            self._pass_done.wait_for(lambda: self._drain_done >= target or self._stopped,
                                     timeout=self.config.drain_s)

    def _intake_pass(self, timeout_s: float) -> bool:
        """Take from the readers that have data (waiting at most ``timeout_s`` for some)
        and assemble; False if none had any."""
        ready = self._waiter.wait_ready(timeout_s)
        # what this pass takes arrived after the previous pass began (it took the rest)
        lo, self._pass_ns = self._pass_ns, time.time_ns()
        if not ready:
            return False
        for r in ready:
            got, recv_ns = r.take_fields()
            if not got:
                continue
            self.taken += len(got)
            over = len(self._queue) + len(got) - self.config.max_queue
            if over > 0:                          # bounded: the oldest go first
                self._drop_oldest(over)
            topic = r.topic
            self._queue.extend((topic, m, recv_ns, lo) for m in got)
            for robot in self._robots_of[topic]:
                self.heard_ns[robot] = recv_ns
        # wall clock: assemble now unless the consumer holds the assembler (then it does);
        # lock-step: the consumer assembles (an epoch waits for its markers anyway)
        if not self.lockstep and self._lock.acquire(blocking=False):
            try:
                self._poll()
            finally:
                self._lock.release()
        if self.lockstep:
            self._arrived.set()
        return True

    def _drop_oldest(self, n: int) -> None:
        dropped = 0
        try:
            for _ in range(n):
                self._queue.popleft()
                dropped += 1
        except IndexError:                            # the consumer emptied it meanwhile
            pass
        with self._lock:
            self.assembler.stats.dropped["queue_full"] += dropped

    def dropped(self) -> dict[str, int]:
        """A copy of the drop counters (safe from any thread: the intake updates them)."""
        with self._lock:
            return dict(self.assembler.stats.dropped)

    def poll(self) -> int:
        """Hand everything the intake took so far to the assembler; how many."""
        with self._lock:
            return self._poll()

    def _poll(self) -> int:
        from covis.runtime.lockstep import step_fields

        n = 0
        while self._queue:
            topic, msg, recv_ns, lo = self._queue.popleft()
            self.assembler.earliest_ns = lo
            if topic in self._marker_topics:
                mark = step_fields(msg)
                if mark is None:
                    self.assembler.stats.dropped["malformed"] += 1
                else:
                    self.assembler.add_marker(*mark, recv_ns=recv_ns)
            else:
                self.assembler.add(topic, msg, recv_ns)
            n += 1
        return n

    def next_epoch(self) -> MissionEpoch | None:
        """Block until the next epoch is due and return it (None once stopped)."""
        if self.lockstep:
            while not self._stopped:
                self._arrived.clear()
                with self._lock:
                    self._poll()
                    t = self.assembler.ready(self._now_ns())
                    if t is not None:
                        self.current = self.assembler.flush(t)
                        return self.current
                self._arrived.wait(0.05)          # new samples, or re-check who is alive
            return None
        epoch_ns = round(self.config.epoch_s * 1e9)
        if self._next_end_ns is None:
            self._next_end_ns = (self._now_ns() // epoch_ns + 1) * epoch_ns
        while not self._stopped:
            with self._lock:
                grace_ns = self.assembler.grace_ns()
            wait_ns = self._next_end_ns + grace_ns - self._now_ns()
            if wait_ns <= 0:
                break
            time.sleep(min(wait_ns * 1e-9, 0.01))
        if self._stopped:
            return None
        self._drain()
        with self._lock:
            self._poll()
            end_ns = self._next_end_ns
            if self.config.skip_when_behind:     # the newest end whose grace has passed
                newest = (self._now_ns() - grace_ns) // epoch_ns * epoch_ns
                if newest > end_ns:
                    self.assembler.stats.skipped += (newest - end_ns) // epoch_ns
                    end_ns = newest
            self.current = self.assembler.flush(end_ns)
        self._next_end_ns = end_ns + epoch_ns
        return self.current

    # -- the MessageSource protocol ------------------------------------------------------
    def epochs(self) -> Iterator[MissionEpoch]:
        while True:
            epoch = self.next_epoch()
            if epoch is None:
                return
            yield epoch

    def act(self, output: MissionOutput) -> None:
        if self._on_output is not None and self.current is not None:
            self._on_output(self.current, output)

    def __iter__(self) -> Iterator[MissionEpoch]:
        return self.epochs()
