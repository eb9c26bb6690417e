"""The newest-work stepper: submit never blocks, work that piles up is fused (nothing
dropped), the step never runs on stale work while newer is pending."""

from __future__ import annotations

import threading

import numpy as np

from covis.graph import RangeMeasurement
from covis.localization import LocalizationEpoch, VioSample
from covis.runtime.worker import NewestStepper, fuse_localization_epochs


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
                if st._pending is None and st._busy:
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
