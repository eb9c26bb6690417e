"""Time as integer nanoseconds: the results do not depend on the stamps' origin.

The same messages with zero-based stamps, with stamps shifted by 1.7e9 s (a recording's
absolute clock) and by a non-integer number of seconds give the same phase changes at
the same epochs and the same estimates (within 1e-9 m).  As floats, 1.7e9 s has a
resolution of 2.4e-7 s: without the integer stamps, ``t - t_phase`` of two such floats
misses the stamps' difference and the settle test lands an epoch late.
"""

from __future__ import annotations

import math
from dataclasses import replace
from decimal import ROUND_HALF_UP, Decimal

import numpy as np
import pytest
from _mission_scan import default_scan_run

from covis.graph import RangeMeasurement
from covis.localization import CollaborativeLocalizer, LocalizationEpoch, LocalizerConfig
from covis.localization.tracker import TrackerNode
from covis.localization.tracker_localizer import TrackerLocalizer
from covis.mission import MissionEpoch, MissionOutput, MissionPhase, drive
from covis.stamps import Elapsed, stamp_ns, stamp_text

SHIFTS_NS = (1_700_000_000 * 10**9, 1_700_000_000 * 10**9 + 123_456_789)


def _at(t_ns: int) -> dict[str, object]:
    """A message's stamp fields as a source gives them: integer ns and float seconds."""
    return {"t_ns": t_ns, "t_s": t_ns * 1e-9}


def _shift_loc(loc: LocalizationEpoch, off_ns: int) -> LocalizationEpoch:
    def moved(m):  # type: ignore[no-untyped-def]
        return replace(m, **_at(stamp_ns(m.t_ns, m.t_s) + off_ns))

    return replace(loc, **_at(stamp_ns(loc.t_ns, loc.t_s) + off_ns),
                   ranges=tuple(moved(r) for r in loc.ranges),
                   vio={k: moved(v) for k, v in loc.vio.items()},
                   lidar=tuple(moved(s) for s in loc.lidar))


def _shift(e: MissionEpoch, off_ns: int) -> MissionEpoch:
    return MissionEpoch(localization=_shift_loc(e.localization, off_ns),
                        depth=tuple(replace(f, **_at(stamp_ns(f.t_ns, f.t_s) + off_ns))
                                    for f in e.depth),
                        t_ns=e.stamp_ns + off_ns)


def test_stamp_text_and_elapsed_are_exact() -> None:
    rng = np.random.default_rng(3)
    for t_ns in [0, 1, 499, 500, 1_500, 1_748_736_000_123_456_500,
                 *rng.integers(0, 4 * 10**18, 200).tolist()]:
        for d in (0, 3, 6, 9):
            want = (Decimal(t_ns) / 10**9).quantize(Decimal(1).scaleb(-d), ROUND_HALF_UP)
            assert stamp_text(int(t_ns), d) == format(want, "f"), (t_ns, d)
    clock = Elapsed()
    t0 = 1_700_000_000_123_456_789
    assert clock.s(t0) == 0.0 and clock.t0_ns == t0
    assert clock.s(t0 + 1_000_000_000) == 1.0               # exactly: (1e9) * 1e-9
    steps = [k * 100_000_000 for k in range(1, 200)]          # 0.1 s epochs
    assert all(clock.s(t0 + d) == d / 1e9 for d in steps)
    assert any((t0 + d) * 1e-9 - t0 * 1e-9 != d / 1e9 for d in steps)  # float seconds
    assert stamp_ns(None, 2.5) == 2_500_000_000 and stamp_ns(7, 2.5) == 7


def _static_epochs(rng: np.random.Generator, moving: bool) -> list[LocalizationEpoch]:
    """Ranges among four surveyed-looking nodes and a tag on a circle, stamped within
    each 0.1 s epoch, noisy (seeded)."""
    anchors = {"a1": (0.0, 0.0), "a2": (6.0, 0.0), "a3": (0.5, 5.0), "a4": (6.5, 5.5)}
    out = []
    for k in range(60):
        end_ns = (k + 1) * 100_000_000
        ph = 0.3 * k * 0.1 if moving else 0.0
        pos = {**anchors, "T": (3.0 + math.cos(ph), 2.5 + math.sin(ph))}
        ranges = []
        names = sorted(pos)
        for i, a in enumerate(names):
            for j, b in enumerate(names[i + 1:]):
                t_ns = end_ns - 90_000_000 + 1_000_003 * (5 * i + j)
                r = math.dist(pos[a], pos[b]) + float(rng.normal(0.0, 0.03))
                ranges.append(RangeMeasurement(a=a, b=b, range_m=r, **_at(t_ns)))  # type: ignore[arg-type]
        out.append(LocalizationEpoch(ranges=tuple(ranges), **_at(end_ns)))  # type: ignore[arg-type]
    return out


def _worst(a: list, b: list) -> float:  # type: ignore[type-arg]
    worst = 0.0
    for ra, rb in zip(a, b, strict=True):
        assert ra.state is rb.state
        assert ra.positions_xy.keys() == rb.positions_xy.keys()
        for n in ra.positions_xy:
            worst = max(worst, float(np.max(np.abs(np.asarray(ra.positions_xy[n])
                                                   - np.asarray(rb.positions_xy[n])))))
    return worst


@pytest.mark.parametrize("off_ns", SHIFTS_NS)
def test_localizers_do_not_depend_on_the_stamps_origin(off_ns: int) -> None:
    epochs = _static_epochs(np.random.default_rng(0), moving=True)
    shifted = [_shift_loc(e, off_ns) for e in epochs]
    nodes = ("a1", "a2", "a3", "a4", "T")

    def collab() -> CollaborativeLocalizer:
        return CollaborativeLocalizer(nodes, "a1", "a2", config=LocalizerConfig())

    ca, cb = collab(), collab()
    res_a = [ca.step(e) for e in epochs]
    res_b = [cb.step(e) for e in shifted]
    assert any(r.positions_xy for r in res_a)
    assert _worst(res_a, res_b) < 1e-9
    assert [r.t_ns for r in res_b] == [e.t_ns for e in shifted]     # the source's clock

    def tracker() -> TrackerLocalizer:
        return TrackerLocalizer([TrackerNode(n) for n in nodes])

    ta, tb = tracker(), tracker()
    res_a = [ta.step(e) for e in epochs]
    res_b = [tb.step(e) for e in shifted]
    assert any(r.positions_xy for r in res_a)
    assert _worst(res_a, res_b) < 1e-9


def phases_of(outs: list[MissionOutput]) -> set[MissionPhase]:
    return {o.phase for o in outs}


def _changes(outs: list[MissionOutput]) -> list[tuple[int, tuple[str, ...]]]:
    return [(k, o.events) for k, o in enumerate(outs) if o.events]


def test_mission_phases_and_estimates_do_not_depend_on_the_stamps_origin() -> None:
    _, fresh, live = default_scan_run()
    m0 = fresh()
    outs = list(drive(m0, live))
    starts_ns, starts_s = m0.result().phase_starts_ns, m0.result().phase_starts_s
    assert set(starts_ns) == set(starts_s) >= {p.value for p in phases_of(outs)}
    assert all(abs(starts_ns[k] / 1e9 - starts_s[k]) < 1e-9 for k in starts_s)
    phases = {o.phase for o in outs}
    assert {MissionPhase.LOCALIZE, MissionPhase.TAKE_OFF, MissionPhase.ORIENT,
            MissionPhase.CALIBRATE, MissionPhase.UGV_SCAN} <= phases
    for off_ns in SHIFTS_NS:
        m = fresh()
        shifted = [m.step(_shift(e, off_ns)) for e in live.epochs_seen]
        assert _changes(shifted) == _changes(outs)           # the same epochs
        assert m.result().phase_starts_ns == {k: v + off_ns for k, v in starts_ns.items()}
        assert [o.t_ns for o in shifted] == [o.t_ns + off_ns for o in outs]  # type: ignore[operator]
        worst = 0.0
        for a, b in zip(outs, shifted, strict=True):
            assert a.localization.poses.keys() == b.localization.poses.keys()
            for r, pose in a.localization.poses.items():
                worst = max(worst, float(np.max(np.abs(
                    np.asarray(pose.position_xyz) - b.localization.poses[r].position_xyz))))
            assert a.frames.keys() == b.frames.keys()
            for r, fo in a.frames.items():
                assert fo.known == b.frames[r].known
        assert worst < 1e-9, (off_ns, worst)
