"""Per-edge range filter: VIO prediction, NLOS gating, restart after a jump."""

from __future__ import annotations

import numpy as np
import pytest

from covis.localization import RangeSmoother, RejectReason
from covis.localization.config import SmoothingConfig


def test_gate_rejects_injected_nlos() -> None:
    rng = np.random.default_rng(5)
    sm = RangeSmoother(SmoothingConfig(range_sigma_m=0.05, process_sigma_m_per_sqrt_s=0.005,
                                       gate_min_m=0.1))
    truth = 6.0
    nlos = rng.random(300) < 0.15
    nlos[:5] = False
    nlos_bias = rng.uniform(0.3, 1.0, 300)
    z = truth + rng.normal(0, 0.05, 300) + np.where(nlos, nlos_bias, 0.0)
    out = [sm.update((0, 1), 0.1 * k, float(v)) for k, v in enumerate(z)]
    rejected = np.array([o is RejectReason.INNOVATION_GATE for o in out])
    assert np.array_equal(rejected[nlos], np.ones(nlos.sum(), bool))     # every NLOS caught
    assert rejected[~nlos].mean() < 0.02                                  # few false alarms
    est = sm.estimates(30.0)[(0, 1)]
    assert abs(est.range_m - truth) < 0.03
    assert sm.rejected["innovation_gate"] == rejected.sum()
    # an unfiltered mean would be biased by the NLOS ranges
    assert abs(z.mean() - truth) > 2 * abs(est.range_m - truth)


def test_vio_prediction_tracks_motion_without_gating() -> None:
    sm = RangeSmoother(SmoothingConfig(range_sigma_m=0.05, process_sigma_m_per_sqrt_s=0.0,
                                       vio_sigma_m=0.01))
    rng = np.random.default_rng(2)
    r = 5.0
    for k in range(100):
        dr = 0.05   # the robots move apart 0.5 m/s, 0.1 s epochs, VIO says so
        r += dr
        if k:
            sm.predict((0, 1), 0.1 * k, dr, 2 * 0.01**2)
        assert sm.update((0, 1), 0.1 * k, r + rng.normal(0, 0.05)) is None
    assert abs(sm.estimates(9.9)[(0, 1)].range_m - r) < 0.05
    # without the VIO prediction the same motion trips the gate
    sm2 = RangeSmoother(SmoothingConfig(range_sigma_m=0.05, process_sigma_m_per_sqrt_s=0.0))
    r = 5.0
    res = []
    for k in range(100):
        r += 0.05
        res.append(sm2.update((0, 1), 0.1 * k, r + rng.normal(0, 0.05)))
    assert any(x is RejectReason.INNOVATION_GATE for x in res)


def test_restart_after_consecutive_gated_ranges() -> None:
    """A real jump is followed after a run of gated ranges; a longer run is needed for
    longer ranges (NLOS only lengthens a range)."""
    cfg = SmoothingConfig(range_sigma_m=0.02, process_sigma_m_per_sqrt_s=0.0, reinit_after=5,
                          reinit_after_up=12, gate_min_m=0.05, max_age_s=10.0)
    sm = RangeSmoother(cfg)
    for k in range(20):
        sm.update((0, 1), 0.1 * k, 3.0)
    for k in range(20, 25):      # shorter: restart after 5
        assert sm.update((0, 1), 0.1 * k, 2.0) is RejectReason.INNOVATION_GATE
    assert sm.estimates(2.5)[(0, 1)].range_m == pytest.approx(2.0)
    assert sm.update((0, 1), 2.6, 2.0) is None
    for k in range(27, 38):      # longer: 11 gated ranges are not enough
        assert sm.update((0, 1), 0.1 * k, 3.0) is RejectReason.INNOVATION_GATE
    assert sm.estimates(3.8)[(0, 1)].range_m == pytest.approx(2.0)
    sm.update((0, 1), 3.8, 3.0)  # the 12th
    assert sm.estimates(3.8)[(0, 1)].range_m == pytest.approx(3.0)


def test_duplicate_out_of_order_and_age() -> None:
    sm = RangeSmoother(SmoothingConfig(max_age_s=1.0))
    assert sm.update((0, 1), 1.0, 3.0) is None
    assert sm.update((0, 1), 1.0, 3.0) is RejectReason.DUPLICATE
    assert sm.update((0, 1), 0.5, 3.0) is RejectReason.OUT_OF_ORDER
    assert (0, 1) in sm.estimates(1.9)
    assert (0, 1) not in sm.estimates(2.1)
