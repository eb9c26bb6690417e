"""Rigidity-aware ranging schedule against round-robin and random pairs at the same budget.

Teams: N robots uniform over a square whose side is the radio range (40 m); the candidate
pairs are those within 40 m (all of them here, so out-of-range pairs play no part). One
channel, budgets as in the issue: N = 20 at 370 ranges/s and 10 Hz (37 = 2N - 3 pairs per
cycle), N = 50 at 1000 ranges/s and 5 Hz (200 per cycle), N = 200 at 1000 ranges/s and
``--rate auto``; in space (dim 3, a cube of side 40 m), N = 20 at 540 ranges/s and 10 Hz
(54 = 3N - 6 pairs per cycle), seeds 0 and 1, judged on the same targets. Noise: sigma = 0.1 m for every pair ("const"), and sigma(d) = 0.05 m +
0.01 d ("dist"). Seeds 0..2 for N <= 50, seed 0 at N = 200.

Per team: the schedule (``plan_schedule``, cold) and its quality (``schedule_quality``:
the worst single cycle and one second), round-robin (every candidate in turn, same cycle
size) and uniformly random cycles (``RANDOM_DRAWS`` draws of one cycle, seeded: the
fraction that is infinitesimally rigid and the median team CRLB of the rigid ones).
Targets: every cycle rigid; worst single-cycle team CRLB <= 0.85x the median of random
rigid cycles; one second within 1.05x of round-robin's (const) and <= 0.9x (dist).
Refresh (N = 50): the team moves by a 0.3 m random step per cycle, ``plan_schedule(...,
previous=...)`` is timed over 10 steps (CPU, median); target < 10 ms; cold solve < 1 s.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from benchmarks._common import BenchResult
from covis.graph.schedule import (
    auto_rate_hz,
    counts_of,
    cycle_quality,
    cycles_per_second,
    plan_schedule,
    random_cycles,
    round_robin_cycles,
    schedule_quality,
)

RADIO_M = 40.0
CASES = ((20, 370.0, 10.0, (0, 1, 2), 2), (50, 1000.0, 5.0, (0, 1, 2), 2),
         (200, 1000.0, None, (0,), 2), (20, 540.0, 10.0, (0, 1), 3))


def team(n: int, seed: int, dim: int = 2) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, RADIO_M, (n, dim))
    iu = np.triu_indices(n, 1)
    d = np.linalg.norm(p[iu[0]] - p[iu[1]], axis=1)
    keep = d <= RADIO_M
    return p, np.stack([iu[0][keep], iu[1][keep]], axis=1).astype(np.int64)


def sigmas(p: np.ndarray, e: np.ndarray, model: str) -> np.ndarray:
    if model == "const":
        return np.full(len(e), 0.1)
    return 0.05 + 0.01 * np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)


def _refresh_ms(p: np.ndarray, e: np.ndarray, s: np.ndarray, budget: float, rate: float,
                plan: Any, seed: int) -> tuple[float, bool]:
    rng = np.random.default_rng(100 + seed)
    times, rigid = [], True
    q = p.copy()
    for _ in range(10):
        q = q + rng.normal(0.0, 0.3 / np.sqrt(2), q.shape)
        t0 = time.process_time()
        plan = plan_schedule(q, e, s, budget, rate, previous=plan)
        times.append(1e3 * (time.process_time() - t0))
    worst, _ = schedule_quality(q, e, s, plan.cycles, rate)
    rigid = worst.infinitesimally_rigid
    return float(np.median(times)), rigid


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    load0 = os.getloadavg()[0]
    for n, budget, rate_in, seeds, dim in CASES:
        for seed in seeds:
            p, e = team(n, seed, dim)
            rate = auto_rate_hz(n, budget, dim) if rate_in is None else rate_in
            for model in ("const", "dist"):
                s = sigmas(p, e, model)
                t0 = time.process_time()
                plan = plan_schedule(p, e, s, budget, rate)
                cold_ms = 1e3 * (time.process_time() - t0)
                worst, second = schedule_quality(p, e, s, plan.cycles, rate)
                m, n_cyc = plan.pairs_per_cycle, cycles_per_second(rate)
                rr_worst, rr_second = schedule_quality(
                    p, e, s, round_robin_cycles(len(e), m, n_cyc), rate)
                rng = np.random.default_rng(seed)
                draws = 200 if n <= 20 else (60 if n <= 50 else 10)
                rand = [cycle_quality(p, e, s, counts_of(random_cycles(rng, len(e), m, 1),
                                                         len(e))) for _ in range(draws)]
                rigid = [q.crlb_team_rmse_m for q in rand if q.crlb_team_rmse_m is not None]
                med = float(np.median(rigid)) if rigid else None
                row: dict[str, Any] = {
                    "N": n, "dim": dim, "seed": seed, "sigma": model, "rate_hz": rate, "per_cycle": m,
                    "candidates": len(e), "every_cycle_rigid": worst.infinitesimally_rigid,
                    "cycle_crlb_m": worst.crlb_team_rmse_m,
                    "random_rigid_frac": len(rigid) / draws,
                    "random_rigid_median_m": med,
                    "cycle_vs_random": (worst.crlb_team_rmse_m / med
                                        if med and worst.crlb_team_rmse_m else None),
                    "second_crlb_m": second.crlb_team_rmse_m,
                    "rr_second_crlb_m": rr_second.crlb_team_rmse_m,
                    "rr_every_cycle_rigid": rr_worst.infinitesimally_rigid,
                    "second_vs_rr": (second.crlb_team_rmse_m / rr_second.crlb_team_rmse_m
                                     if second.crlb_team_rmse_m and rr_second.crlb_team_rmse_m
                                     else None),
                    "cold_cpu_ms": cold_ms,
                }
                if n == 50 and dim == 2:
                    row["refresh_cpu_ms"], row["refresh_rigid"] = _refresh_ms(
                        p, e, s, budget, rate, plan, seed)
                rows.append(row)

    def ok(r: dict[str, Any]) -> bool:
        limit = 1.05 if r["sigma"] == "const" else 0.9
        return bool(r["every_cycle_rigid"] and r["cycle_vs_random"] is not None
                    and r["cycle_vs_random"] <= 0.85 and r["second_vs_rr"] is not None
                    and r["second_vs_rr"] <= limit) or (
            r["random_rigid_frac"] == 0.0 and r["every_cycle_rigid"]
            and r["second_vs_rr"] is not None and r["second_vs_rr"] <= limit)

    refresh = [r["refresh_cpu_ms"] for r in rows if "refresh_cpu_ms" in r]
    cold50 = [r["cold_cpu_ms"] for r in rows if r["N"] == 50 and r["dim"] == 2]
    summary = {
        "targets_met": {f"N={r['N']} dim={r['dim']} seed={r['seed']} {r['sigma']}": ok(r)
                        for r in rows},
        "refresh_n50_cpu_ms_median": float(np.median(refresh)),
        "refresh_target_met": bool(np.median(refresh) < 10.0),
        "cold_n50_cpu_ms_max": float(np.max(cold50)),
        "cold_target_met": bool(np.max(cold50) < 1000.0),
        "load_average_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
        "note": ("N = 200: random cycles of 2N - 3 pairs are never rigid in these draws, so "
                 "the single-cycle ratio has no denominator; the row is judged on rigidity "
                 "and the one-second ratio"),
    }
    return BenchResult(
        name="schedule",
        columns=["N", "dim", "seed", "sigma", "rate_hz", "per_cycle", "every_cycle_rigid",
                 "cycle_vs_random", "random_rigid_frac", "second_vs_rr", "cold_cpu_ms",
                 "refresh_cpu_ms"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
