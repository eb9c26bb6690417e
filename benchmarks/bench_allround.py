"""Planning with neighbourhoods all around the team (issue 11) against the unconstrained baseline.

Protocol: 200 seeded scenarios (seed s = 0..199; ``COVIS_BENCH_QUICK=1``: the first 10;
``COVIS_BENCH_ALLROUND_SEEDS=a:b``: seeds a..b-1, or ``=s1,s2,...``: those seeds,
without the timing cases, so that a
long run can be made in parts, e.g. two processes on 0:100 and 100:200 with their own
``COVIS_BENCH_OUT``; ``COVIS_BENCH_ALLROUND_ROWS=FILE`` appends each row to FILE as one
JSON line when its seed is done, so an interrupted part keeps what it finished, and
``python -m benchmarks.bench_allround FILE...`` prints the summary of the rows of
several parts together) of the all-around family
(``covis.planning.families.draw_allround``: 1-2 UGVs 7 m apart, 2-4 MAVs, 12-30
neighbourhoods at any bearing 5-9 m from a UGV, 3 boxes per UGV). Both plans come from
one ``plan_both`` call: ours (LoS/FoV, MAV-MAV separation >= 1 m) and the unconstrained
baseline with its own best assignment (the better of its tracker-based sectors and
sectors over all MAVs regardless of trackers). Ours is then checked by the independent,
continuous-time audit (``covis.evaluation.plan_audit.audit_plan``: triangle-box LoS sweep,
segment-box collision, closed-form MAV-MAV distance, FoV with a Lipschitz bound between
substeps, speed, acceleration, yaw rate, altitude, visits, every region visited or
reported skipped), not the planner's own check. A failure is classified: a scenario the
planner refuses with a reason, or (never expected) a plan the audit rejects.

Reported per (UGVs, MAVs): plans passing the audit, makespan ratio ours / baseline (mean,
median, max), planning CPU time of ours alone is measured separately on the two timing
scenarios (2 UGVs / 4 MAVs / 30 regions and 3 UGVs / 12 MAVs / 40 regions, seed 0), one
core (BLAS threads pinned by ``make bench``).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from collections import defaultdict

import numpy as np

from benchmarks._common import BenchResult
from covis.errors import CovisError
from covis.evaluation.plan_audit import audit_plan
from covis.planning.dmtspn import plan_both, plan_mission
from covis.planning.families import allround_scenario, draw_allround

N_SCENARIOS = 200
N_QUICK = 10


def _seeds() -> list[int]:
    spec = os.environ.get("COVIS_BENCH_ALLROUND_SEEDS")
    if spec and ":" in spec:
        a, b = (int(x) for x in spec.split(":"))
        return list(range(a, b))
    if spec:
        return [int(x) for x in spec.split(",")]
    return list(range(N_QUICK if os.environ.get("COVIS_BENCH_QUICK") else N_SCENARIOS))


def run_one(seed: int) -> dict[str, object]:
    """One scenario: plan both, audit ours; a row of the table."""
    rng = np.random.default_rng(seed)
    (n_u, n_m, n_r), sc = draw_allround(rng)
    row: dict[str, object] = {"seed": seed, "ugvs": n_u, "mavs": n_m, "regions": n_r}
    t0 = time.process_time()
    try:
        pair = plan_both(sc, rng=rng)
    except CovisError as exc:
        row.update(ours_ok=False, outcome="refused", error=str(exc),
                   cpu_s=time.process_time() - t0)
        return row
    cpu = time.process_time() - t0
    audit = audit_plan(pair.ours, sc)
    row.update(
        outcome="ok" if audit.ok else "audit-failed", ours_ok=audit.ok,
        problems="; ".join(audit.problems), skipped=len(pair.skipped),
        skip_reasons="; ".join(sorted({s.reason for s in pair.skipped})),
        ours_makespan_s=pair.ours.makespan_s, base_makespan_s=pair.baseline.makespan_s,
        ratio=pair.ours.makespan_s / pair.baseline.makespan_s,
        min_separation_m=audit.min_separation_m, max_fov_h_excess_rad=audit.max_fov_h_excess_rad,
        max_yaw_rate_rad_s=audit.max_yaw_rate_rad_s, cpu_s=cpu)
    return row


def warm_up() -> None:
    """Load the compiled kernels (numba import, cache load or compilation) outside the
    timed regions: a tiny joint timing, a Dubins length, an altitude table, tube bounds
    and profile, turn caps, visit configurations, a grid detour, a start-delay search, a
    braking pass and small DTSPN tours (open from a start and closed: a fresh checkout
    has no kernel cache, and compiling them inside the timed region cost 4x)."""
    from covis.planning._timing_jit import first_clear_delay
    from covis.planning.dtspn import solve_dtspn
    from covis.planning.dubins import dubins_lengths
    from covis.planning.paths import FreeGrid, Tube, altitude_profile, fixed_order_configs
    from covis.planning.timing import PathProfile, admissible_speed, advance_jointly, turn_caps
    from covis.planning.visibility import altitude_table

    dubins_lengths(np.zeros(3), np.ones(3), 0.5)
    altitude_table(np.array([0.0, 0.0, 0.4]), np.ones((2, 2)), np.linspace(0.5, 4.0, 8),
                   np.zeros((1, 3)) + 3.0, np.zeros((1, 3)) + 3.5, half_fov_v_rad=0.2,
                   clearance_m=0.25, los_margin_m=0.1)
    Tube(np.array([0.0, 0.0, 0.4]), 0.2, np.zeros((1, 3)) + 3.0, np.zeros((1, 3)) + 3.5,
         np.linspace(0.5, 4.0, 8), 0.25, 0.1).bounds(np.ones((2, 2)))
    s = np.linspace(0.0, 1.0, 101)
    turn_caps(np.column_stack([s, s * s, np.ones_like(s)]), s, dt_s=0.05, a_lat_m_s2=0.3,
              v_max_m_s=1.0)
    altitude_profile(s, np.full_like(s, 0.5), np.full_like(s, 1.5), 1.0)
    fixed_order_configs(np.zeros(2), np.array([[1.0, 0.0, 0.3], [2.0, 1.0, 0.3]]))
    first_clear_delay(np.zeros((2, 3)), np.array([0, 2]), np.ones((2, 3)), np.array([0, 2]), 1, 0.5)
    free = np.ones((5, 5), dtype=bool)
    FreeGrid(np.zeros(2), 0.1, free, np.zeros(free.shape)).detour(np.zeros(2), np.full(2, 0.4))
    admissible_speed(s, np.ones_like(s), decel_m_s2=0.2)
    centres = np.array([[5.0, 0.0], [6.0, 2.0], [4.0, 3.0], [7.0, -1.0]])
    for closed in (False, True):
        solve_dtspn(centres, np.full(4, 0.5), 0.5, time_limit_s=0.05, max_rounds=1,
                    rng=np.random.default_rng(0), start=np.array([2.5, 0.0, 0.0]),
                    closed=closed)
    xyz = np.column_stack([2.0 + s, np.zeros_like(s), np.ones_like(s)])
    speed = np.minimum(0.5, np.sqrt(2.0 * 0.2 * (1.0 - s)))
    prof = PathProfile(s, xyz, speed, np.zeros_like(s), np.full_like(s, 0.5), 0.2)
    advance_jointly([prof], dt_s=0.05, accel_m_s2=0.38, window_rad=1.0, max_steps=2000,
                    separation_m=1.0)


def timing_case(n_ugvs: int, n_mavs: int, n_regions: int, seed: int = 0) -> dict[str, object]:
    """CPU and wall time of our plan alone on one scenario of the family (after
    ``warm_up``)."""
    warm_up()
    rng = np.random.default_rng(seed)
    sc = allround_scenario(rng, n_ugvs=n_ugvs, n_mavs=n_mavs, n_regions=n_regions)
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        plan = plan_mission(sc, rng=rng)
        ok, err = audit_plan(plan, sc).ok, ""
    except CovisError as exc:
        ok, err = False, str(exc)
    return {"case": f"{n_ugvs} UGVs / {n_mavs} MAVs / {n_regions} regions",
            "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - w0,
            "ok": ok, "error": err, "target_s": 10.0}


def summarize(rows: list[dict[str, object]]) -> dict[str, object]:
    groups: dict[tuple[int, int], list[dict[str, object]]] = defaultdict(list)
    for r in rows:
        groups[(int(r["ugvs"]), int(r["mavs"]))].append(r)  # type: ignore[call-overload]
    by_group = {}
    for key in sorted(groups):
        g = groups[key]
        ratios = [float(r["ratio"]) for r in g if r.get("ours_ok")]  # type: ignore[arg-type]
        by_group[f"{key[0]} UGV / {key[1]} MAV"] = {
            "scenarios": len(g), "ok": sum(bool(r.get("ours_ok")) for r in g),
            "ratio_mean": statistics.fmean(ratios) if ratios else float("nan"),
            "ratio_median": statistics.median(ratios) if ratios else float("nan"),
            "ratio_max": max(ratios) if ratios else float("nan"),
        }
    ok = [r for r in rows if r.get("ours_ok")]
    ratios = [float(r["ratio"]) for r in ok]  # type: ignore[arg-type]
    return {
        "scenarios": len(rows),
        "ours_audit_ok": f"{len(ok)}/{len(rows)}",
        "ours_audit_ok_rate": len(ok) / max(len(rows), 1),
        "target_ok_rate": 0.99,
        "refused": [f"seed {r['seed']}: {r.get('error')}" for r in rows
                    if r.get("outcome") == "refused"],
        "audit_failed": [f"seed {r['seed']}: {r.get('problems')}" for r in rows
                         if r.get("outcome") == "audit-failed"],
        "ratio_median": statistics.median(ratios) if ratios else float("nan"),
        "ratio_mean": statistics.fmean(ratios) if ratios else float("nan"),
        "ratio_max": max(ratios) if ratios else float("nan"),
        "target_ratio_median": 1.5,
        "by_group": by_group,
        "cpu_s_median": statistics.median(float(r["cpu_s"]) for r in rows) if rows else float("nan"),  # type: ignore[arg-type]
    }


def _run_rows() -> list[dict[str, object]]:
    """The rows of the selected seeds, each appended to ``COVIS_BENCH_ALLROUND_ROWS``
    (one JSON line, flushed) as soon as it is done."""
    rows_file = os.environ.get("COVIS_BENCH_ALLROUND_ROWS")
    rows = []
    for seed in _seeds():
        row = run_one(seed)
        rows.append(row)
        if rows_file:
            with open(rows_file, "a", encoding="utf-8") as fh:
                fh.write(json.dumps(row, default=float) + "\n")
    return rows


def run() -> BenchResult:
    warm_up()
    rows = _run_rows()
    summary = summarize(rows)
    if not os.environ.get("COVIS_BENCH_QUICK") and not os.environ.get("COVIS_BENCH_ALLROUND_SEEDS"):
        summary["timing"] = [timing_case(2, 4, 30), timing_case(3, 12, 40)]
    return BenchResult(
        name="allround",
        columns=["seed", "ugvs", "mavs", "regions", "outcome", "skipped", "ours_makespan_s",
                 "base_makespan_s", "ratio", "min_separation_m", "cpu_s"],
        rows=rows, summary=summary, protocol=__doc__ or "")


def main(paths: list[str]) -> int:
    """Summarize the rows of one or more ``COVIS_BENCH_ALLROUND_ROWS`` files (a seed
    found twice keeps its last row)."""
    by_seed: dict[int, dict[str, object]] = {}
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                if line.strip():
                    row = json.loads(line)
                    by_seed[int(row["seed"])] = row
    rows = [by_seed[s] for s in sorted(by_seed)]
    print(json.dumps({"seeds": [min(by_seed, default=-1), max(by_seed, default=-1)],
                      **summarize(rows)}, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
