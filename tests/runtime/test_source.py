"""The bus source's rules: garbage counted and dropped, epochs hold exactly the good data,
clock offsets estimated from header stamps vs receive times."""

from __future__ import annotations

import itertools
import math
import threading
import time

import numpy as np
import pytest

from covis.mission.sources import MessageSource
from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.convert import cloud_msg, odom_msg, range_msg
from covis.runtime.source import (
    BusSource,
    ClockOffsetEstimator,
    EpochAssembler,
    SourceConfig,
    TeamLayout,
)
from covis.runtime.topics import range_topic, robot_topic

TEAM = TeamLayout({"u": "ugv", "m": "mav", "s": "anchor"})
S = 1_000_000_000
T0 = 1_700_000_000 * S   # absolute stamps: integer ns keep their precision


def _stamped(msg, t_ns):
    msg.header.stamp = msgs.time_from_ns(t_ns)
    return msg


def test_garbage_ranges_are_counted_and_dropped_and_good_ones_kept() -> None:
    asm = EpochAssembler(TEAM, SourceConfig(max_range_m=50.0))
    recv = T0 + 10_000_000
    good = [("u", "m", 3.0, T0 + 1_000_000), ("m", "s", 4.5, T0 + 2_000_000),
            ("u", "s", 5.0, T0 + 3_000_000)]
    for a, b, r, t in good:
        asm.add(range_topic(a, b), range_msg(a, b, r, t), t + 1_000_000)   # 1 ms transport
    bad = [
        (range_topic("u", "m"), range_msg("u", "m", math.nan, T0 + 4_000_000), "not_finite"),
        (range_topic("u", "m"), range_msg("u", "m", math.inf, T0 + 5_000_000), "not_finite"),
        (range_topic("u", "m"), range_msg("u", "m", -1.0, T0 + 6_000_000), "negative"),
        (range_topic("u", "m"), range_msg("u", "m", 80.0, T0 + 7_000_000), "out_of_range"),
        (range_topic("u", "m"), odom_msg("u", T0, np.zeros(3), np.array([1.0, 0, 0, 0])),
         "wrong_type"),
        (range_topic("u", "m"), "not a message", "wrong_type"),
        (range_topic("u", "x"), range_msg("u", "x", 1.0, T0 + 1), "unknown_node"),
        (range_topic("u", "u"), range_msg("u", "u", 1.0, T0 + 1), "self_pair"),
        # the same stamp again on a topic; an older one; the reverse-topic copy of a result
        (range_topic("u", "m"), range_msg("u", "m", 3.1, T0 + 1_000_000), "duplicate"),
        (range_topic("m", "s"), range_msg("m", "s", 4.4, T0 + 1_500_000), "out_of_order"),
        (range_topic("s", "u"), range_msg("s", "u", 5.0, T0 + 3_001_000), "duplicate"),
        ("/uwb/elsewhere", range_msg("u", "m", 1.0, T0), "unknown_topic"),
        (robot_topic("u", "odom"), range_msg("u", "m", 1.0, T0), "wrong_type"),
    ]
    for topic, msg, _ in bad:
        asm.add(topic, msg, recv)
    expected: dict[str, int] = {}
    for _, _, reason in bad:
        expected[reason] = expected.get(reason, 0) + 1
    assert dict(asm.stats.dropped) == expected
    epoch = asm.flush(T0 + 100_000_000)
    got = [(m.a, m.b, m.range_m) for m in epoch.localization.ranges]
    assert got == [(a, b, r) for a, b, r, _ in good]
    # a range timed before the epoch just emitted is late
    asm.add(range_topic("u", "m"), range_msg("u", "m", 3.2, T0 + 90_000_000), T0 + 91_000_000)
    assert asm.stats.dropped["late"] == 1
    assert asm.flush(T0 + 200_000_000).localization.ranges == ()


def test_epoch_times_follow_the_sender_clock_offset() -> None:
    asm = EpochAssembler(TEAM)
    offset = 300_000_000          # robot u's clock is 0.3 s behind this host
    for k in range(20):
        t_local = T0 + k * 10_000_000
        asm.add(range_topic("u", "m"), range_msg("u", "m", 2.0, t_local - offset),
                t_local + 1_000_000)   # 1 ms transport
    epoch = asm.flush(T0 + 200_000_000)
    t = np.array([m.t_s for m in epoch.localization.ranges])
    true = (T0 + np.arange(20) * 10_000_000) * 1e-9
    assert len(t) == 20 and np.max(np.abs(t - true)) < 2e-3


def test_vio_rangefinder_lidar_and_depth_reach_the_epoch() -> None:
    asm = EpochAssembler(TEAM)
    q = np.array([math.cos(0.2), 0.0, 0.0, math.sin(0.2)])
    asm.add(robot_topic("u", "odom"), odom_msg("u", T0, np.array([1.0, 2.0, 0.0]), q), T0)
    asm.add(robot_topic("m", "rangefinder"), _stamped(msgs.Range(range=1.25), T0), T0)
    pts = np.array([[1.0, 0.0, 0.5], [2.0, -1.0, 0.25]])
    asm.add(robot_topic("u", "lidar/points"), cloud_msg(pts, T0, "u/lidar"), T0)
    from covis.runtime.convert import camera_info_msg, depth_image_msg

    depth = np.array([[1.0, 2.0, 0.0], [0.5, 4.0, 3.0]])
    asm.add(robot_topic("m", "depth/image"), depth_image_msg(depth, T0, "m/cam"), T0)
    assert asm.stats.dropped["depth_without_camera_info"] == 1
    asm.add(robot_topic("m", "depth/camera_info"),
            camera_info_msg(100.0, 110.0, 1.0, 0.5, 3, 2, T0, "m/cam"), T0)
    asm.add(robot_topic("m", "depth/image"), depth_image_msg(depth, T0 + 1, "m/cam"), T0)
    ep = asm.flush(T0 + S // 10)
    loc = ep.localization
    np.testing.assert_allclose(loc.vio["u"].position_xyz, [1.0, 2.0, 0.0])
    np.testing.assert_allclose(loc.vio["u"].orientation_wxyz, q)
    assert loc.rangefinder_m == {"m": 1.25}
    np.testing.assert_allclose(loc.lidar[0].points_xyz, pts, atol=1e-6)
    (frame,) = ep.depth
    np.testing.assert_allclose(frame.depth_m, depth, atol=1e-6)
    assert (frame.fx, frame.fy, frame.cx, frame.cy) == (100.0, 110.0, 1.0, 0.5)
    # next epoch: a MAV without a range finder reading has None (a dropout), not a stale value
    assert asm.flush(T0 + 2 * S // 10).localization.rangefinder_m == {"m": None}


def test_each_epoch_gets_its_own_vio_when_several_ticks_arrive_before_a_flush() -> None:
    """A consumer behind by several ticks (a hot standby) adds their messages before it
    flushes the first: each epoch still holds the VIO and range-finder reading of its own
    tick (it used to keep only the newest per robot: the earlier epochs had none, and the
    standby's run differed from the primary's)."""
    for stamps in ("header", "sim"):
        asm = EpochAssembler(TEAM, SourceConfig(stamps=stamps))
        t0 = T0 if stamps == "header" else 0
        q = np.array([1.0, 0.0, 0.0, 0.0])
        for k in range(3):                       # three ticks' messages, no flush between
            t = t0 + k * S // 10
            asm.add(robot_topic("u", "odom"), odom_msg("u", t, np.array([k, 0.0, 0.0]), q), t)
            asm.add(robot_topic("m", "rangefinder"),
                    _stamped(msgs.Range(range=1.0 + k, max_range=10.0), t), t)
        for k in range(3):
            loc = asm.flush(t0 + k * S // 10).localization
            assert loc.vio["u"].position_xyz[0] == k, (stamps, k)
            assert loc.rangefinder_m == {"m": 1.0 + k}
        assert asm.flush(t0 + 3 * S // 10).localization.vio == {}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clock_offsets_up_to_half_a_second_are_estimated_within_10_ms(seed: int) -> None:
    rng = np.random.default_rng(seed)
    est = ClockOffsetEstimator(window_s=10.0)
    offsets = dict(zip("abcde", rng.uniform(-0.5, 0.5, size=5) * S, strict=True))
    for k in range(300):                       # 30 s at 10 Hz per robot
        t_local = T0 + k * 100_000_000
        for r, off in offsets.items():
            delay = 500_000 + rng.exponential(3_000_000)      # 0.5 ms + Exp(3 ms)
            if rng.random() < 0.05:
                delay += 80_000_000                              # congestion spikes
            stamp = t_local - round(off)
            est.add(r, stamp, round(t_local + delay))
            if rng.random() < 0.01:                              # garbage stamps
                est.add(r, stamp + 100 * S, round(t_local + delay))
    for r, off in offsets.items():
        got = est.offset_ns(r)
        assert got is not None and abs(got - off) < 10_000_000, (r, got, off)


def test_a_clock_that_really_jumps_is_followed() -> None:
    est = ClockOffsetEstimator(window_s=2.0)
    for k in range(100):
        t = T0 + k * 100_000_000
        off = 0 if k < 50 else 3 * S            # the robot's clock jumps by 3 s
        est.add("a", t - off, t + 1_000_000)
    assert abs(est.offset_ns("a") - (3 * S + 1_000_000)) < 1_000_000


def test_a_starved_intake_keeps_what_arrived_in_time_and_its_offset() -> None:
    """Samples taken 2.5 s late (the intake was starved) that arrived in time are kept,
    and the offset stays the true one; without the earliest-arrival bound they look like a
    jump of up to 2.5 s (the 15 sent more than 1 s before the take are dropped as
    bad_stamp).  Garbage stamps are still rejected."""
    plain, bounded = ClockOffsetEstimator(), ClockOffsetEstimator()
    off = 200_000_000                           # the robot's clock is 0.2 s behind
    for k in range(50):                         # 5 s of samples taken on arrival (1 ms)
        t = T0 + k * 100_000_000
        plain.add("a", t - off, t + 1_000_000)
        bounded.add("a", t - off, t + 1_000_000, t)
    pass_start = T0 + 50 * 100_000_000          # the last pass before the stall began here
    taken = pass_start + 2_500_000_000          # ... and the next one took 2.5 s later
    kept_plain = kept_bounded = 0
    for k in range(25):                         # 25 samples sent during the stall
        stamp = pass_start + k * 100_000_000 - off
        kept_plain += plain.add("a", stamp, taken)
        kept_bounded += bounded.add("a", stamp, taken, pass_start)
    assert kept_bounded == 25 and abs(bounded.offset_ns("a") - (off + 1_000_000)) < 1_000
    assert kept_plain == 10                     # those sent over 1 s before the take: lost
    # a stamp 100 s off is garbage whatever the bound
    assert not bounded.add("a", taken - off + 100 * S, taken + 1_000_000, pass_start)
    assert not bounded.add("a", taken - off - 100 * S, taken + 1_000_000, pass_start)


def test_fuzzed_messages_never_raise() -> None:
    rng = np.random.default_rng(5)
    asm = EpochAssembler(TEAM)
    topics = [range_topic("u", "m"), robot_topic("m", "odom"), robot_topic("u", "lidar/points"),
              robot_topic("m", "depth/image"), robot_topic("m", "rangefinder"), "/x"]
    weird = [None, 3, b"\x00", msgs.Range(range=float("nan")), msgs.Odometry(),
             msgs.PointCloud2(width=5, height=1, point_step=12, data=b"\x01\x02"),
             msgs.Image(height=4, width=4, step=1, encoding="32FC1", data=b"12"),
             msgs.Image(height=1, width=1, step=4, encoding="rgb8", data=b"1234"),
             _stamped(msgs.Range(range=2.0), -5)]
    for k in range(300):
        asm.add(topics[k % len(topics)], weird[int(rng.integers(len(weird)))],
                T0 + k * 1_000_000)
    asm.flush(T0 + S)
    assert sum(asm.stats.dropped.values()) > 0


def test_bus_source_over_dds_with_an_offset_sender_clock(bus_config) -> None:
    offset_ns = -400_000_000                     # sender's clock 0.4 s ahead of ours
    team = TeamLayout({"a": "anchor", "b": "anchor"})
    with Bus(bus_config) as bus:
        src = BusSource(bus, team, SourceConfig(epoch_s=0.1))
        w = bus.writer(range_topic("a", "b"), msgs.Range)
        sent: list[int] = []
        stop = threading.Event()

        def publish() -> None:
            while not stop.is_set():
                t_local = time.time_ns()
                w.write(range_msg("a", "b", 7.5, t_local - offset_ns))
                sent.append(t_local)
                time.sleep(0.01)

        # readiness: the source's reader matched (deadline: only catches a hang)
        assert w.wait_matched(1, 120.0)
        th = threading.Thread(target=publish)
        th.start()
        try:
            # the mission's source protocol: epochs() and act()
            assert isinstance(src, MessageSource)
            epochs = list(itertools.islice(src.epochs(), 20))
        finally:
            stop.set()
            th.join()
    got = [m for e in epochs if e is not None for m in e.localization.ranges]
    assert len(got) > 30 and all(m.range_m == 7.5 for m in got)
    assert abs(src.assembler.clock.offset_ns("a") - offset_ns) < 10_000_000
    # every range lands within 10 ms of the local time it was sent at
    t_sent = np.array(sent) * 1e-9
    for m in got:
        assert np.min(np.abs(t_sent - m.t_s)) < 0.01
    # nothing is malformed, duplicated or out of order; on a starved machine the intake may
    # fall behind an epoch already emitted ("late"), never for most of them
    dropped = dict(src.stats.dropped)
    late = dropped.pop("late", 0)
    assert dropped == {} and late < 0.2 * len(sent), (dropped, late, len(sent))


@pytest.mark.parametrize("skip", [True, False])
def test_a_consumer_behind_skips_to_the_newest_epoch_and_loses_no_range(bus_config,
                                                                        skip: bool) -> None:
    """A consumer that takes 0.35 s per 0.1 s epoch: with skipping, each epoch it gets is
    the newest due one (>= 2 epoch ends skipped each time, counted) and holds every range
    since the last; without, the epochs come one by one and fall behind the clock."""
    team = TeamLayout({"a": "anchor", "b": "anchor"})
    epoch_ns = 100_000_000
    with Bus(bus_config) as bus:
        src = BusSource(bus, team, SourceConfig(epoch_s=0.1, skip_when_behind=skip))
        w = bus.writer(range_topic("a", "b"), msgs.Range)
        sent: list[float] = []
        stop = threading.Event()

        def publish() -> None:
            k = 0
            while not stop.is_set():
                r = 1.0 + 0.001 * k
                t_ns = time.time_ns()
                w.write(range_msg("a", "b", r, t_ns))
                sent.append((t_ns, float(np.float32(r))))
                k += 1
                time.sleep(0.01)

        assert w.wait_matched(1, 120.0)              # readiness (deadline: only a hang)
        th = threading.Thread(target=publish)
        th.start()
        epochs = []
        lag_ns = []
        skipped0 = 0
        try:
            for k in range(6):
                ep = src.next_epoch()
                assert ep is not None and ep.t_ns is not None
                if k == 0:
                    skipped0 = src.stats.skipped
                epochs.append(ep)
                lag_ns.append(time.time_ns() - ep.t_ns)
                time.sleep(0.35)                     # the slow mission step
        finally:
            stop.set()
            th.join()
    ends = [e.t_ns for e in epochs]
    assert all(t % epoch_ns == 0 for t in ends) and ends == sorted(set(ends))
    gaps = [(b - a) // epoch_ns for a, b in itertools.pairwise(ends)]
    if skip:
        assert all(g >= 3 for g in gaps), gaps       # 0.35 s late: >= 2 ends skipped
        assert src.stats.skipped - skipped0 == sum(g - 1 for g in gaps)
    else:
        assert gaps == [1] * len(gaps) and src.stats.skipped == 0
        assert lag_ns[-1] > lag_ns[0] + 1e9          # falls ~0.25 s further behind per step
    # every range of the span the epochs cover is in exactly one of them (fused, not
    # lost); a range can miss only as "late" (arrived after its epoch was emitted)
    got = [m.range_m for e in epochs[1:] for m in e.localization.ranges]
    assert len(got) == len(set(got)) > 5
    span = {r for t, r in sent if ends[0] + 20_000_000 < t <= ends[-1] - 20_000_000}
    dropped = dict(src.stats.dropped)
    late = dropped.pop("late", 0)
    assert dropped == {} and len(span - set(got)) <= late < 0.2 * len(sent), (
        dropped, late, len(span - set(got)), len(sent))


def test_the_grace_follows_the_arrival_delays_within_its_bounds() -> None:
    """Jitter buffer: the grace is the 99th percentile of receive minus mission time over
    the recent ranges, between grace_s and max_grace_s."""
    team = TeamLayout({"a": "anchor", "b": "anchor"})
    cfg = SourceConfig(stamps="receive", grace_s=0.03, max_grace_s=0.5, delay_window=100)
    asm = EpochAssembler(team, cfg)
    assert asm.grace_ns() == 30_000_000                  # nothing seen yet: the floor
    # "receive" stamps: mission time is the arrival, delay 0 -> the floor
    for k in range(50):
        asm.add(range_topic("a", "b"), _stamped(range_msg("a", "b", 5.0, T0), T0 + k), T0 + k)
    assert asm.grace_ns() == 30_000_000
    # header stamps, a sender whose messages arrive 1 ms .. 200 ms after their stamp (the
    # offset estimator's minimum takes the 1 ms): the grace is their 99th percentile
    asm = EpochAssembler(team, SourceConfig(grace_s=0.03, max_grace_s=0.5, delay_window=100))
    rng = np.random.default_rng(3)
    delays = np.concatenate([[1_000_000], rng.integers(1_000_000, 200_000_000, 99)])
    for k, d in enumerate(delays):
        t = T0 + k * 10_000_000
        asm.add(range_topic("a", "b"), _stamped(range_msg("a", "b", 5.0, t), t), t + int(d))
    expect = np.sort(delays - 1_000_000)[99]
    assert asm.grace_ns() == max(int(expect), 30_000_000)
    assert 150_000_000 < asm.grace_ns() <= 200_000_000
    asm2 = EpochAssembler(team, SourceConfig(grace_s=0.03, max_grace_s=0.1, delay_window=100))
    for k, d in enumerate(delays):
        t = T0 + k * 10_000_000
        asm2.add(range_topic("a", "b"), _stamped(range_msg("a", "b", 5.0, t), t), t + int(d))
    assert asm2.grace_ns() == 100_000_000                # capped


def test_a_wake_ends_the_waiters_wait_at_once_and_only_that_one(bus_config) -> None:
    """``Waiter.wake`` returns a wait on a quiet bus without a reader (no data: empty),
    and is reset by it: the next wait blocks for its timeout again."""
    from covis.runtime.bus import Waiter

    with Bus(bus_config) as bus:
        waiter = Waiter(bus, [bus.reader(range_topic("a", "b"), msgs.Range)])
        threading.Timer(0.2, waiter.wake).start()
        t0 = time.monotonic()
        assert waiter.wait_ready(60.0) == []
        woken_after = time.monotonic() - t0
        t0 = time.monotonic()
        assert waiter.wait(0.3) is False
        blocked = time.monotonic() - t0
    assert 0.19 < woken_after < 30.0, woken_after     # the wake, not the 60 s timeout
    assert blocked >= 0.29, blocked                   # the guard was reset


def test_an_epoch_on_a_quiet_bus_is_not_held_by_the_intakes_idle_wait(bus_config,
                                                                     monkeypatch) -> None:
    """The drain barrier before an epoch (every sample delivered by then is assembled)
    wakes the intake instead of waiting for its passes: with an idle wait of 20 s per
    pass, an epoch due on a quiet bus comes after its grace, not after the 20-40 s two
    idle passes took before (the cause of an end-to-end latency of two epochs instead of
    one in the load benchmark: 50-100 ms of drain with the 50 ms idle wait)."""
    monkeypatch.setattr(BusSource, "IDLE_WAIT_S", 20.0)
    team = TeamLayout({"a": "anchor", "b": "anchor"})
    with Bus(bus_config) as bus:
        src = BusSource(bus, team, SourceConfig(epoch_s=0.1, drain_s=60.0))
        w = bus.writer(range_topic("a", "b"), msgs.Range)
        assert w.wait_matched(1, 120.0)              # readiness (deadline: only a hang)
        t_ns = time.time_ns()
        w.write(range_msg("a", "b", 4.25, t_ns))    # one range, then silence
        got = []
        t0 = time.monotonic()
        while not got and time.monotonic() < t0 + 20.0:
            ep = src.next_epoch()
            assert ep is not None
            got = [m.range_m for m in ep.localization.ranges]
        waited = time.monotonic() - t0
        asked, done = src._drain_asked, src._drain_done
    assert got == [4.25]
    assert done >= asked > 0                         # each barrier met, not timed out
    assert waited < 15.0, waited                     # old barrier: >= 20 s per epoch
