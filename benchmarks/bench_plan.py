"""LoS/FoV-constrained multi-MAV planning (`covis plan`) against the unconstrained baseline.

Protocol: 100 seeded random scenarios (``COVIS_BENCH_QUICK=1``: the first 10), seed s
drawing 1-2 UGVs, 2-4 MAVs, 10-40 neighbourhoods and 2-5 boxes
(``covis.planning.scenario.random_scenario``: neighbourhoods beyond the UGVs and
observable, MAVs starting in LoS inside a UGV's FoV). Both plans come from one
``plan_both`` call (same assignment, same neighbourhoods, same limits) and are checked
sample by sample by ``check_plan`` and ours also by the independent continuous-time
audit (``covis.evaluation.plan_audit.audit_plan``, which includes MAV-MAV separation >= 1 m:
the generator draws MAV starts at least 1.2 m apart). Reported: the share of scenarios in which ours
satisfies every constraint at every sample, the baseline's violation fraction (share
of MAV samples outside the FoV, out of LoS, in a box, or over a dynamic limit), the
makespan ratio ours / baseline and the planning time (both plans together).
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from benchmarks._common import BenchResult
from covis.errors import CovisError
from covis.evaluation.plan_audit import audit_plan
from covis.planning.checker import check_plan
from covis.planning.dmtspn import plan_both
from covis.planning.scenario import random_scenario

N_SCENARIOS = 100
N_QUICK = 10


def _scenario(seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    n_u = int(rng.integers(1, 3))
    n_m = int(rng.integers(max(2, n_u), 5))
    n_r = int(rng.integers(10, 41))
    n_b = int(rng.integers(2, 6))
    return rng, (n_u, n_m, n_r, n_b), random_scenario(rng, n_ugvs=n_u, n_mavs=n_m,
                                                      n_regions=n_r, n_boxes=n_b)


def run() -> BenchResult:
    n = N_QUICK if os.environ.get("COVIS_BENCH_QUICK") else N_SCENARIOS
    rows = []
    failures = []
    for seed in range(n):
        rng, (n_u, n_m, n_r, n_b), sc = _scenario(seed)
        t0 = time.perf_counter()
        row = {"seed": seed, "ugvs": n_u, "mavs": n_m, "regions": n_r, "boxes": n_b}
        try:
            pair = plan_both(sc, rng=rng)
        except CovisError as exc:
            row.update(ours_ok=False, error=str(exc), time_s=time.perf_counter() - t0)
            failures.append(f"seed {seed}: {exc}")
            rows.append(row)
            continue
        elapsed = time.perf_counter() - t0
        ours, base = check_plan(pair.ours, sc), check_plan(pair.baseline, sc)
        audit = audit_plan(pair.ours, sc)
        row.update(
            skipped=len(pair.skipped), ours_ok=ours.ok and audit.ok, audit_problems=list(audit.problems),
            ours_violation=ours.any_violation_fraction,
            base_violation=max(base.fov_violation_fraction, base.los_violation_fraction,
                               base.collision_fraction, base.speed_violation_fraction,
                               base.accel_violation_fraction),
            base_fov_violation=base.fov_violation_fraction,
            ours_makespan_s=pair.ours.makespan_s, base_makespan_s=pair.baseline.makespan_s,
            ratio=pair.ours.makespan_s / pair.baseline.makespan_s,
            ours_max_sep_rad=ours.max_angular_separation_rad,
            base_max_sep_rad=base.max_angular_separation_rad, time_s=elapsed)
        rows.append(row)
    ok = [r for r in rows if r.get("ours_ok")]
    planned = [r for r in rows if "ratio" in r]
    ratios = [r["ratio"] for r in planned]
    times = [r["time_s"] for r in rows]
    summary = {
        "scenarios": n,
        "ours_all_constraints_satisfied": f"{len(ok)}/{n}",
        "ours_satisfaction_rate": len(ok) / n,
        "baseline_violation_fraction_mean": statistics.fmean(r["base_violation"] for r in planned)
        if planned else float("nan"),
        "baseline_fov_violation_fraction_mean": statistics.fmean(
            r["base_fov_violation"] for r in planned) if planned else float("nan"),
        "baseline_scenarios_with_violations": sum(r["base_violation"] > 0 for r in planned),
        "makespan_ratio_mean": statistics.fmean(ratios) if ratios else float("nan"),
        "makespan_ratio_median": statistics.median(ratios) if ratios else float("nan"),
        "makespan_ratio_max": max(ratios) if ratios else float("nan"),
        "planning_time_mean_s": statistics.fmean(times),
        "planning_time_max_s": max(times),
        "failures": failures,
    }
    return BenchResult(
        name="plan",
        columns=["seed", "ugvs", "mavs", "regions", "skipped", "ours_ok", "base_violation",
                 "ours_makespan_s", "base_makespan_s", "ratio", "ours_max_sep_rad",
                 "base_max_sep_rad", "time_s"],
        rows=rows, summary=summary, protocol=__doc__ or "")
