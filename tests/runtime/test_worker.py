"""The newest-work stepper: submit never blocks, work that piles up is fused (nothing
dropped), the step never runs on stale work while newer is pending."""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import pytest

from covis.graph import RangeMeasurement
from covis.localization import LocalizationEpoch, VioSample
from covis.runtime.worker import NewestStepper, fuse_localization_epochs, newest_per_pair


def test_work_piling_up_during_a_step_is_fused_and_every_item_is_stepped_once() -> None:
    gate = threading.Event()
    seen: list[list[int]] = []

    def step(work: list[int]) -> int:
        gate.wait(10.0)                      # the first step blocks until released
        seen.append(work)
        return sum(work)

    results: list[int] = []
    st = NewestStepper(step, lambda a, b: a + b, lambda w, r: results.append(r))
    try:
        st.submit([0])
        # readiness: the worker took item 0 (nothing pending), then 1..9 arrive meanwhile
        assert st.idle(0.0) is False
        for _ in range(200):
            with st._cv:
                if not st._pending and st._busy:
                    break
            threading.Event().wait(0.005)
        for k in range(1, 10):
            st.submit([k])                   # never blocks although the step is stuck
        gate.set()
        assert st.idle(30.0)
    finally:
        st.close()
    assert seen == [[0], list(range(1, 10))]
    assert results == [0, 45] and st.steps == 2 and st.fused == 8 and st.submitted == 10
    assert st.latest == (list(range(1, 10)), 45) and st.error is None


def _until(cond, timeout_s: float = 30.0) -> bool:  # type: ignore[no-untyped-def]
    ev = threading.Event()
    for _ in range(int(timeout_s / 0.005)):
        if cond():
            return True
        ev.wait(0.005)
    return False


def _gated_step() -> tuple[threading.Event, list[list[int]], Callable[[list[int]], int]]:
    """A step that records the work it is handed and then waits at a gate (up to 10 s)."""
    gate = threading.Event()
    seen: list[list[int]] = []

    def step(work: list[int]) -> int:
        seen.append(work)
        gate.wait(10.0)
        return len(work)

    return gate, seen, step


def test_fuse_epochs_makes_every_step_take_that_many_items_and_idle_flushes_the_rest() -> None:
    gate, seen, step = _gated_step()
    st = NewestStepper(step, lambda a, b: a + b, fuse_epochs=3)
    try:
        for k in range(3):
            st.submit([k])
        assert _until(lambda: len(seen) == 1)     # the worker holds [0, 1, 2] at the gate
        st.submit([3])
        gate.set()
        assert _until(lambda: st.steps == 1)
        st.submit([4])                            # one item pending keeps the worker waiting
        st.submit([5])                            # the third: stepped
        assert _until(lambda: st.steps == 2)
        st.submit([6])
        assert st.idle(30.0)                      # idle steps the pending item whatever its size
    finally:
        st.close()
    assert seen == [[0, 1, 2], [3, 4, 5], [6]]
    assert st.steps == 3 and st.fused == 4 and st.submitted == 7
    with pytest.raises(ValueError, match="fuse_epochs"):
        NewestStepper(step, lambda a, b: a + b, fuse_epochs=0)


def test_max_epochs_drops_the_oldest_pending_items_so_a_step_after_a_stall_is_bounded() -> None:
    gate, seen, step = _gated_step()
    st = NewestStepper(step, lambda a, b: a + b, max_epochs=3)
    try:
        st.submit([0])
        assert _until(lambda: len(seen) == 1)     # stepping [0], held at the gate
        for k in range(1, 10):
            st.submit([k])                        # a stall's worth piles up: 9 items
        gate.set()
        assert st.idle(30.0)
    finally:
        st.close()
    assert seen == [[0], [7, 8, 9]]               # the newest 3; 1..6 dropped unstepped
    assert st.dropped == 6 and st.fused == 2 and st.steps == 2 and st.submitted == 10
    with pytest.raises(ValueError, match="max_epochs"):
        NewestStepper(step, lambda a, b: a + b, fuse_epochs=3, max_epochs=2)


def test_a_failing_step_is_kept_and_stops_the_worker() -> None:
    def step(work: int) -> int:
        raise ValueError("bad epoch")

    st = NewestStepper(step, lambda a, b: b)
    st.submit(1)
    assert st.idle(30.0)
    st.close()
    assert isinstance(st.error, ValueError) and st.steps == 0


def _vio(t: float, x: float) -> VioSample:
    return VioSample(t, np.array([x, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))


def test_fused_localization_epochs_hold_every_range_and_the_newest_samples() -> None:
    r = [RangeMeasurement(a="a", b="b", range_m=1.0 + k, t_s=0.05 + 0.1 * k) for k in range(3)]
    e1 = LocalizationEpoch(t_s=0.1, ranges=(r[0],), vio={"m": _vio(0.1, 1.0), "u": _vio(0.1, 5.0)},
                           rangefinder_m={"m": 2.0, "n": 3.0}, t_ns=100_000_000)
    e2 = LocalizationEpoch(t_s=0.2, ranges=(r[1], r[2]), vio={"m": _vio(0.2, 2.0)},
                           rangefinder_m={"m": None, "n": 4.0}, t_ns=200_000_000)
    f = fuse_localization_epochs(e1, e2)
    assert f.t_s == 0.2 and f.t_ns == 200_000_000 and f.ranges == tuple(r)
    assert float(f.vio["m"].position_xyz[0]) == 2.0 and float(f.vio["u"].position_xyz[0]) == 5.0
    # a dropout (None) does not hide the earlier reading of the fused span
    assert f.rangefinder_m == {"m": 2.0, "n": 4.0}


# -- the step in a child process ---------------------------------------------------------

_POS = np.array([[0.0, 0.0], [8.0, 0.0], [0.0, 7.0], [5.0, 4.0], [2.0, 9.0]])


def _tracker_step():  # type: ignore[no-untyped-def]
    """Factory (runs in the child): a range tracker over five nodes, three surveyed."""
    from covis.localization.tracker import TrackerConfig, TrackerNode
    from covis.localization.tracker_localizer import TrackerLocalizer

    nodes = [TrackerNode(f"n{k}", (float(p[0]), float(p[1]), 0.0)) if k < 3
             else TrackerNode(f"n{k}") for k, p in enumerate(_POS)]
    return TrackerLocalizer(nodes, TrackerConfig(range_sigma_m=0.1)).step


def _epochs(n: int) -> list[LocalizationEpoch]:
    rng = np.random.default_rng(7)
    out = []
    for k in range(n):
        t_ns = (k + 1) * 100_000_000
        ranges = tuple(
            RangeMeasurement(f"n{i}", f"n{j}",
                             float(np.hypot(*(_POS[i] - _POS[j])) + rng.normal(0.0, 0.05)),
                             t_s=t_ns * 1e-9 - 0.05, t_ns=t_ns - 50_000_000)
            for i in range(5) for j in range(i + 1, 5))
        out.append(LocalizationEpoch(t_s=t_ns * 1e-9, ranges=ranges, t_ns=t_ns))
    return out


def _failing_step():  # type: ignore[no-untyped-def]
    def step(work: int) -> int:
        if work < 0:
            raise ValueError(f"bad work {work}")
        return 2 * work
    return step


def test_newest_per_pair_keeps_the_last_range_of_each_pair_in_order() -> None:
    """Against a brute force: per unordered pair, the range with the largest stamp (the
    last of equal stamps); the kept ones in the epoch's order; the rest of the epoch as
    it was."""
    rng = np.random.default_rng(5)
    nodes = ["a", "b", "c", "d", "e"]
    for _ in range(50):
        ranges = []
        for _ in range(int(rng.integers(1, 40))):
            a, b = rng.choice(nodes, 2, replace=False)
            t_ns = int(rng.integers(0, 5)) * 100_000_000
            ranges.append(RangeMeasurement(str(a), str(b), float(rng.uniform(1, 9)),
                                           t_s=t_ns * 1e-9, t_ns=t_ns))
        vio = {"a": VioSample(0.5, np.zeros(3), np.array([1.0, 0, 0, 0]))}
        ep = LocalizationEpoch(t_s=0.5, ranges=tuple(ranges), vio=vio, t_ns=500_000_000)
        out = newest_per_pair(ep)
        want = []
        for k, m in enumerate(ranges):
            same = [j for j, x in enumerate(ranges) if {x.a, x.b} == {m.a, m.b}]
            best = max(same, key=lambda j: (ranges[j].t_ns, j))
            if best == k:
                want.append(m)
        assert list(out.ranges) == want
        assert out.vio is ep.vio and out.t_ns == ep.t_ns
        assert len({frozenset((m.a, m.b)) for m in out.ranges}) == len(out.ranges)
    once = LocalizationEpoch(t_s=0.1, ranges=(RangeMeasurement("a", "b", 1.0),
                                              RangeMeasurement("c", "b", 2.0)), t_ns=10**8)
    assert newest_per_pair(once) is once


def test_a_step_in_a_child_process_gives_the_in_process_results() -> None:
    from covis.runtime.worker import ChildStep

    epochs = _epochs(25)                    # past the tracker's 1 s of initial ranges
    here = _tracker_step()
    expect = [here(ep) for ep in epochs]
    child = ChildStep(_tracker_step, name="covis-test-tracker")
    try:
        got: list = []
        st = NewestStepper(child, fuse_localization_epochs, lambda w, r: got.append(r))
        for ep in epochs:                    # one at a time: no fusion, the same inputs
            st.submit(ep)
            assert st.idle(120.0)
        st.close()
    finally:
        child.close()
    assert st.error is None and st.steps == len(epochs)
    assert [r.state for r in got] == [r.state for r in expect]
    assert expect[-1].state.value == "LOCALIZED"
    for g, e in zip(got, expect, strict=True):
        assert g.positions_xy.keys() == e.positions_xy.keys()
        for r in e.positions_xy:
            assert np.array_equal(g.positions_xy[r], e.positions_xy[r])
    assert child.cpu_s > 0.0


def test_a_failing_or_dead_child_step_raises_step_error() -> None:
    import os
    import signal

    from covis.runtime.worker import ChildStep, StepError

    child = ChildStep(_failing_step, name="covis-test-failing")
    try:
        assert child(21) == 42
        with pytest.raises(StepError, match="ValueError: bad work -1"):
            child(-1)
        assert child(1) == 2                 # an error does not end the child
        assert child.pid is not None
        os.kill(child.pid, signal.SIGKILL)
        with pytest.raises(StepError, match="died"):
            child(3)
    finally:
        child.close()
