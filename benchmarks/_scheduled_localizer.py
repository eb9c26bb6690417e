"""Scheduled ranging through the collaborative localizer (the localization benchmark's part 4).

Moving robots (as in ``bench_schedule_sim``), their ranges simulated by
``covis.sim.uwb.UwbModel`` on one channel (1 ms per exchange) for the pairs a scheme
requests each cycle, and fed as epochs to ``covis.localization.CollaborativeLocalizer``
(default config, ranges only). The schemes plan from the localizer's own estimate (its
``positions_xy``), never from the truth, which only scores (aligned RMSE per cycle).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.bench_schedule_sim import (
    PairPicker,
    _aligned_rmse,
    _candidates,
    _move,
    moving_team,
)
from covis.graph import RangeMeasurement
from covis.localization import CollaborativeLocalizer, LocalizationEpoch

N_ROBOTS = 20
SIDE_M = 40.0
SPEED_M_S = 0.2
RATE_HZ = 10.0
DURATION_S = 10.0
WARMUP_S = 3.0
SIGMA_M = 0.1
BUDGETS = (370.0, 1000.0)
SEEDS = (0,)


def run_scheme(scheme: str, seed: int, budget: float) -> tuple[list[float], int, int]:
    """Per-cycle aligned RMSE after the warm-up, ranges requested, ranges received.

    ``scheme``: ``schedule`` (``plan_schedule`` at ``budget``, planned once a second),
    ``round_robin`` (the candidate pairs in turn, ``budget / rate`` per cycle) or
    ``all_pairs`` (every pair every cycle, as without a schedule: the channel loses the
    requests beyond its air time; ``budget`` unused). The first cycle ranges every pair
    in all schemes (no estimate to plan from yet)."""
    team = moving_team(seed, N_ROBOTS, SIGMA_M, RATE_HZ)
    ids, truth, heading, uwb = team.ids, team.truth, team.heading, team.uwb
    loc = CollaborativeLocalizer(ids, ids[0], ids[1])
    dt = 1.0 / RATE_HZ
    picker = PairPicker(scheme, budget, RATE_HZ, SIGMA_M)
    all_pairs = np.stack(np.triu_indices(N_ROBOTS, 1), axis=1).astype(np.int64)
    est: np.ndarray | None = None
    errors: list[float] = []
    requested = received = 0
    for c in range(round(DURATION_S * RATE_HZ)):
        t = c * dt
        if c:
            truth, heading = _move(truth, heading, team.rng_motion, dt, SPEED_M_S)
        if est is None or scheme == "all_pairs":
            # no estimate yet: every pair, the channel drops the excess
            pairs = [(int(a), int(b)) for a, b in all_pairs]
        else:
            pairs = picker.pairs(c, est, _candidates(est, uwb.max_range_m))
        xyz = {ids[i]: np.array([truth[i, 0], truth[i, 1], 0.0]) for i in range(N_ROBOTS)}
        got = uwb.simulate(team.world, xyz, team.rng_uwb, [(ids[a], ids[b]) for a, b in pairs])
        ranges = tuple(RangeMeasurement(ids[a], ids[b], float(z), SIGMA_M, t)
                       for (a, b), z, ok in zip(pairs, got.measured_m, got.received, strict=True)
                       if ok)
        requested += len(pairs)
        received += len(ranges)
        res = loc.step(LocalizationEpoch(t_s=t, ranges=ranges))
        if len(res.positions_xy) == N_ROBOTS:
            est = np.array([res.positions_xy[i] for i in ids], dtype=float)
            if t >= WARMUP_S - 1e-9:
                errors.append(_aligned_rmse(est, truth))
        elif t >= WARMUP_S - 1e-9:
            errors.append(float("inf"))
    return errors, requested, received


def bench_scheduled(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    """Rows of the localization benchmark: RMSE per scheme and budget, ratio to round-robin."""
    results: dict[tuple[str, float], float] = {}
    cases = [(s, b) for b in BUDGETS for s in ("schedule", "round_robin")]
    cases.append(("all_pairs", 1000.0))
    for scheme, budget in cases:
        errs: list[float] = []
        got = asked = 0
        for seed in SEEDS:
            e, rq, rc = run_scheme(scheme, seed, budget)
            errs += e
            asked += rq
            got += rc
        err = np.asarray(errs)
        rmse = float(np.sqrt(np.mean(err**2)))
        results[(scheme, budget)] = rmse
        rows.append({"task": f"scheduled N={N_ROBOTS} {scheme}"
                             + ("" if scheme == "all_pairs" else f" {budget:g}/s"),
                     "value": rmse, "unit": "m RMSE", "baseline": None, "ratio": None,
                     "target": ("schedule <= round-robin" if scheme == "schedule"
                                else "peer"), "pass": None,
                     "received_per_s": got / (DURATION_S * len(SEEDS)),
                     "requested_per_s": asked / (DURATION_S * len(SEEDS))})
    for row in rows[-len(cases):]:
        if " schedule " in row["task"]:
            budget = float(row["task"].rsplit(" ", 1)[1].rstrip("/s"))
            rr = results[("round_robin", budget)]
            row.update(baseline=rr, ratio=row["value"] / rr, **{"pass": row["value"] <= rr})
    summary["scheduled_schedule_vs_round_robin"] = {
        f"{b:g}/s": results[("schedule", b)] / results[("round_robin", b)] for b in BUDGETS}
    summary["scheduled_all_pairs_rmse_m"] = results[("all_pairs", 1000.0)]
