"""Health with offset states: a per-node offset that absorbs the residuals is not LOCALIZED.

The trap (seen on TIERS case 4 with ``bias: per_node``): a parked team whose ranges carry
per-pair constant offsets (not per-node ones) lets a node's offset state run away against a
radial shift of the node; the innovations stay small (the offset absorbs them), so the
median-NIS test passes while the node is far off.  Known answer: the generator's antenna
positions, and the single-epoch CRLB of the layout with each range's error variance the
white part plus the (constant, never averaging out) per-pair part.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.evaluation import align_2d
from covis.graph import crlb_anchor_free
from covis.localization.tracker import (
    RangeSample,
    TrackerConfig,
    TrackerNode,
    TrackerState,
    track,
)
from covis.sim.uwb_bag import driving_team

NS = 1_000_000_000

#: per-node offset states, the case-4 common offset (0.27 m) split in two, prior 0.05 m
PER_NODE = TrackerConfig(bias="per_node", bias_prior_m=0.27, bias_prior_sigma_m=0.05)


def _run(seed: int, duration_s: float, config: TrackerConfig = PER_NODE
         ) -> tuple[list[tuple[float, TrackerState, tuple[str, ...]]], float]:
    """(error after alignment, state, offsets off their prior) per epoch after 2 s; CRLB."""
    team = driving_team(np.random.default_rng(seed), duration_s=duration_s, park_s=1e3,
                        nlos_rate=0.0)
    names = sorted(team.truth_xy_yaw)
    est = track([TrackerNode(k) for k in names], [RangeSample(*r) for r in team.ranges],
                NS // 10, config=config, t_start_ns=0)
    p = np.stack([team.antenna_xy(k)[0] for k in names])
    e = np.array(np.triu_indices(len(names), 1)).T
    sigma = math.hypot(0.030, 0.086)    # driving_team's white sigma and pair-offset spread
    crlb = float(np.sqrt(np.mean(crlb_anchor_free(p, e, np.full(len(e), sigma)) ** 2)))
    out = []
    for es in est:
        if es.t_ns < 2 * NS or not es.positions_xy:
            continue
        err = align_2d(np.stack([es.positions_xy[k] for k in names]), p).errors_m
        out.append((float(np.sqrt(np.mean(err**2))), es.state, es.offsets_off_prior))
    return out, crlb


def test_runaway_per_node_offset_is_not_localized() -> None:
    rows, crlb = _run(1, 20.0)
    errs = np.array([r[0] for r in rows])
    # the trap is real: the estimate ends far beyond 5x the CRLB (node 6's offset runs
    # away from its 0.135 +- 0.05 m prior to about 0.9 m) ...
    assert np.sum(errs > 5 * crlb) >= 20
    # ... and no such epoch is LOCALIZED; the state names the offset that left its prior
    assert not any(e > 5 * crlb and s is TrackerState.LOCALIZED for e, s, _ in rows)
    late = [r for r in rows if r[0] > 5 * crlb]
    assert all(s is TrackerState.INCONSISTENT and "6" in off for _, s, off in late)


def test_offsets_within_their_prior_stay_localized() -> None:
    rows, crlb = _run(2, 12.0)
    # this seed's offsets stay near their prior: the offset test must not fire
    assert max(r[0] for r in rows) < 3 * crlb
    assert sum(s is TrackerState.LOCALIZED for _, s, _ in rows) >= 0.9 * len(rows)
    assert not any(off for _, _, off in rows)


def test_offset_trade_ratio_closed_form() -> None:
    """A free node at the origin with three exactly surveyed anchors at unit distance, in
    directions -a, 0, +a, and one offset on all its ranges (prior sigma ``sb``): with
    A = sum u u^T / s^2, b = sum u / s^2, c = 3 / s^2 + 1 / sb^2, the x variance is
    1 / (A_xx - b_x^2 / c) with the offset free, 1 / A_xx with it known; y is untouched."""
    from covis.localization.tracker_health import offset_trade_ratio

    s, sb = 0.1, 0.3
    for a in (0.3, 1.0, 2.0 * math.pi / 3):
        xy = np.array([[0.0, 0.0], [math.cos(-a), math.sin(-a)], [1.0, 0.0],
                       [math.cos(a), math.sin(a)]])
        edges = np.array([[0, 1], [0, 2], [0, 3]])
        got = offset_trade_ratio(xy, edges, s, [np.array([0])] * 3, 1, sb,
                                 [None, 1e-6, 1e-6, 1e-6])
        axx, ayy = (1 + 2 * math.cos(a) ** 2) / s**2, 2 * math.sin(a) ** 2 / s**2
        bx, c = (1 + 2 * math.cos(a)) / s**2, 3 / s**2 + 1 / sb**2
        want = (1 / (axx - bx**2 / c) + 1 / ayy) / (1 / axx + 1 / ayy)
        assert got[0] == pytest.approx(want, rel=1e-6)
    # the centre of an equilateral triangle (a = 120 deg): the offset does not trade at all
    assert want == pytest.approx(1.0)


def test_offset_trading_inside_its_prior_is_not_localized() -> None:
    """The runaway of seed 1 with a prior wide enough (0.5 m) to hold it: node 6's offset
    ends about 1.1 m from its prior (2.2 prior sigmas, below the prior test's limit), the
    team 0.39 m off (6.5x the CRLB).  The prior test and the NIS test pass; the offset
    trade test says the per-node offsets, not the ranges, fix nodes 1, 5, 6 and 7."""
    rows, crlb = _run(1, 20.0, PER_NODE.model_copy(update={"bias_prior_sigma_m": 0.5}))
    errs = np.array([r[0] for r in rows])
    assert np.sum(errs > 5 * crlb) >= 100                 # the trap is real
    assert not any(off for _, _, off in rows)             # inside its prior
    assert not any(e > 5 * crlb and s is TrackerState.LOCALIZED for e, s, _ in rows)
    assert all(s is TrackerState.AMBIGUOUS for e, s, _ in rows if e > 5 * crlb)
