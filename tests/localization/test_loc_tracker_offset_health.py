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


def _run(seed: int, duration_s: float) -> tuple[list[tuple[float, TrackerState, tuple[str, ...]]],
                                                float]:
    """(error after alignment, state, offsets off their prior) per epoch after 2 s; CRLB."""
    team = driving_team(np.random.default_rng(seed), duration_s=duration_s, park_s=1e3,
                        nlos_rate=0.0)
    names = sorted(team.truth_xy_yaw)
    est = track([TrackerNode(k) for k in names], [RangeSample(*r) for r in team.ranges],
                NS // 10, config=PER_NODE, t_start_ns=0)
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
