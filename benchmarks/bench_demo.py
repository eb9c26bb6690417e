"""The end-to-end demo: per-phase wall time and every target metric, default and large.

Protocol: ``covis demo`` as a library call (``run_demo``) at full size on the default
scenario (seed 0) and, with ``COVIS_BENCH_DEMO_LARGE=1``, on the large scenario
(seed 0; about ten minutes on a loaded 2-core machine). Baselines measured in the same run: the unconstrained DMTSPN baseline
(makespan ratio ours / baseline), the localizer's own poses against the VIO-aided ones
(RMSE ratio), and the cloud alignment before against after refinement.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from benchmarks._common import OUT_DIR, BenchResult
from covis.evaluation.demo import TARGETS
from covis.runs.demo import run_demo

SCENARIOS = ("default", "large")


def _raw_rmse(outcome: Any) -> float | None:
    run = outcome.run
    errs = []
    for m in run.team.mav_ids:
        ok = np.all(np.isfinite(run.est_raw_xyz[m]), axis=1) & np.all(
            np.isfinite(run.est_xyz[m]), axis=1)
        errs.append(np.linalg.norm(run.est_raw_xyz[m][ok] - run.true_xyz[m][ok], axis=1))
    e = np.concatenate(errs) if errs else np.zeros(0)
    return float(np.sqrt(np.mean(e**2))) if e.size else None


def _ratio(a: Any, b: Any) -> float | None:
    return float(a) / float(b) if a is not None and b not in (None, 0) else None


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}
    wanted = list(SCENARIOS)
    if os.environ.get("COVIS_BENCH_DEMO_LARGE", "0") != "1":
        wanted.remove("large")
    for name in wanted:
        out = OUT_DIR / f"demo-{name}"
        try:
            outcome = run_demo(name, seed=0, out_dir=out)
        except Exception as exc:  # report the failure as a row, keep the other scenario
            rows.append({"scenario": name, "item": "FAILED", "value": str(exc)})
            summary[f"{name}.failed"] = str(exc)
            continue
        m = outcome.metrics
        for path, op, thr in TARGETS:
            v = m.get(path)
            met = None
            if isinstance(v, float | int):
                met = {"<": v < thr, ">": v > thr, "==": v == thr}[op]
            rows.append({"scenario": name, "item": path, "value": v, "target": f"{op} {thr:g}",
                         "met": met})
            summary[f"{name}.{path}"] = v
        for k, v in sorted(outcome.timings_s.items()):
            rows.append({"scenario": name, "item": f"time.{k}", "value": v})
        raw = _raw_rmse(outcome)
        extra = {
            "localization.crlb_rmse_m": m.get("localization.crlb_rmse_m"),
            "rigidity.min_eigenvalue": m.get("rigidity.min_eigenvalue"),
            "planning.baseline_fov_violation_fraction":
                m.get("planning.baseline_fov_violation_fraction"),
            "planning.baseline_los_violation_fraction":
                m.get("planning.baseline_los_violation_fraction"),
            "planning.makespan_s": m.get("planning.makespan_s"),
            "ratio.makespan_ours_over_baseline":
                _ratio(m.get("planning.makespan_s"), m.get("planning.baseline_makespan_s")),
            "localization.raw_localizer_rmse_m": raw,
            "ratio.rmse_tracked_over_raw": _ratio(m.get("localization.rmse_m"), raw),
            "ratio.alignment_refined_over_before": _ratio(
                m.get("reconstruction.alignment_rmse_m"),
                m.get("reconstruction.alignment_rmse_before_refinement_m")),
            "runtime_total_s": outcome.timings_s["total_s"],
            "simulated_s": m.get("scenario.simulated_s"),
        }
        for k, v in extra.items():
            rows.append({"scenario": name, "item": k, "value": v})
            summary[f"{name}.{k}"] = v
        summary[f"{name}.under_2_min"] = outcome.timings_s["total_s"] < 120.0
        summary[f"{name}.out_dir"] = str(out)
    return BenchResult(
        name="demo",
        columns=["scenario", "item", "value", "target", "met"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
