"""The end-to-end demo, closed loop and scored on the truth: every target, seeds 0-4.

Protocol: ``covis demo`` as a library call (``run_demo``) on the ``default`` scenario and
the ``large`` scenario, seeds 0-4 (``COVIS_BENCH_DEMO_SEEDS``, comma-separated;
``COVIS_BENCH_DEMO_SCENARIOS`` to pick scenarios). The sensor sizes are the quick ones
(``QUICK_DRIVER``: 6000 lidar points per scan, 106x60 depth images at 1 Hz) unless
``COVIS_BENCH_DEMO_FULL=1``; the mission itself is the full one. No truth enters the
mission: the launch headings are a survey with the scenario's error, every frame offset
is estimated from the calibration manoeuvre, robots move by their dynamics under
controllers on the estimated poses, and the realized constraints are scored on the true
trajectories against the true world (``covis.evaluation.demo``).

Each seed is one row per target (value, target, met); the summary gives, per scenario,
the number of seeds meeting each target and the worst value. Baselines measured in the
same run: the unconstrained DMTSPN baseline (its realized FoV violations replayed with
our flight's deviations, and its makespan), the localizer's own positions against the
VIO-aided ones (RMSE ratio), and the cloud alignment before against after refinement.
The large scenario's alignment target is < 8 cm (issue 10). The reported frame-offset
sigma is checked against the true errors: ``frame_z.<robot>`` per seed (error / sigma at
the end) and, per scenario, the RMS of z and the fraction within 2 sigma.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from benchmarks._common import OUT_DIR, BenchResult
from covis.evaluation.demo import TARGETS, target_met
from covis.runs.demo import QUICK_DRIVER, run_demo

SCENARIOS = ("default", "large")
_LARGE_TARGETS = {"reconstruction.alignment_rmse_m": ("<", 0.08),
                  "planning.baseline_realized_fov_violation_fraction": None}


def _raw_rmse(outcome: Any) -> float | None:
    run = outcome.run
    errs = []
    T_cw = np.linalg.inv(run.T_world_common)
    for m in run.team.mav_ids:
        ok = np.all(np.isfinite(run.est_raw_xyz[m]), axis=1) & np.all(
            np.isfinite(run.est_xyz[m]), axis=1)
        true_c = run.true_xyz[m] @ T_cw[:3, :3].T + T_cw[:3, 3]
        errs.append(np.linalg.norm(run.est_raw_xyz[m][ok] - true_c[ok], axis=1))
    e = np.concatenate(errs) if errs else np.zeros(0)
    return float(np.sqrt(np.mean(e**2))) if e.size else None


def frame_sigma_z(metrics: dict[str, Any]) -> dict[str, float]:
    """Per robot: the frame offset's true error at the end over its reported sigma (the
    calibration of the reported sigma; the origin UGV's sigma is its VIO drift)."""
    frames = (metrics.get("localization") or {}).get("frames") or {}
    return {r: f["error_deg"] / f["sigma_deg"] for r, f in frames.items()
            if f.get("error_deg") is not None and f.get("sigma_deg")}


def _ratio(a: Any, b: Any) -> float | None:
    return float(a) / float(b) if a is not None and b not in (None, 0) else None


def _targets(name: str) -> list[tuple[str, str, float]]:
    out = []
    for path, op, thr in TARGETS:
        if name == "large" and path in _LARGE_TARGETS:
            alt = _LARGE_TARGETS[path]
            if alt is None:
                continue   # the claim's scene is the default one
            op, thr = alt
        out.append((path, op, thr))
    return out


_EXTRA = ("localization.orientation_error_final_deg",
          "localization.orientation_error_fly_rms_deg", "localization.crlb_rmse_m", "localization.time_to_first_pose_s",
          "localization.launch_heading_error_deg", "localization.frame_yaw_error_max_deg",
          "planning.realized_hfov_violation_fraction",
          "planning.realized_vfov_violation_fraction",
          "planning.baseline_realized_los_violation_fraction",
          "planning.fov_violation_fraction", "planning.baseline_fov_violation_fraction",
          "planning.fov_margin_rad", "planning.skipped_regions", "planning.n_neighborhoods",
          "planning.makespan_s", "planning.baseline_makespan_s",
          "reconstruction.alignment_rmse_before_refinement_m")


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}
    wanted = [s for s in os.environ.get("COVIS_BENCH_DEMO_SCENARIOS", ",".join(SCENARIOS))
              .split(",") if s]
    seeds = [int(s) for s in os.environ.get("COVIS_BENCH_DEMO_SEEDS", "0,1,2,3,4").split(",")]
    driver = None if os.environ.get("COVIS_BENCH_DEMO_FULL", "0") == "1" else QUICK_DRIVER
    summary["driver"] = "full" if driver is None else "quick"
    summary["load_before"] = os.getloadavg()[0]
    z_all: dict[str, list[float]] = {}
    for name in wanted:
        met_count: dict[str, int] = {}
        values: dict[str, list[Any]] = {}
        for seed in seeds:
            out = OUT_DIR / f"demo-{name}-{seed}"
            t0 = time.perf_counter()
            try:
                outcome = run_demo(name, seed=seed, out_dir=out, driver=driver)
            except Exception as exc:  # a failed seed is a row, the others still run
                rows.append({"scenario": name, "seed": seed, "item": "FAILED",
                             "value": str(exc)[:200]})
                summary[f"{name}.{seed}.failed"] = str(exc)
                continue
            m = outcome.metrics
            for path, op, thr in _targets(name):
                v = m.get(path)
                met = target_met(op, v, thr)
                rows.append({"scenario": name, "seed": seed, "item": path, "value": v,
                             "target": f"{op} {thr:g}", "met": met})
                met_count[path] = met_count.get(path, 0) + bool(met)
                values.setdefault(path, []).append(v)
            raw = _raw_rmse(outcome)
            extra: dict[str, Any] = {k: m.get(k) for k in _EXTRA}
            extra.update({
                "localization.raw_localizer_rmse_m": raw,
                "ratio.rmse_tracked_over_raw": _ratio(m.get("localization.rmse_m"), raw),
                "ratio.makespan_ours_over_baseline": _ratio(
                    m.get("planning.makespan_s"), m.get("planning.baseline_makespan_s")),
                "ratio.alignment_refined_over_before": _ratio(
                    m.get("reconstruction.alignment_rmse_m"),
                    m.get("reconstruction.alignment_rmse_before_refinement_m")),
                "time.total_s": time.perf_counter() - t0,
                "simulated_s": m.get("scenario.simulated_s"),
            })
            for mav, d in (m.get("reconstruction.alignment_by_mav") or {}).items():
                for k in ("rmse_m", "position_part_m", "rotation_part_m",
                          "camera_position_rmse_m", "yaw_error_mean_deg"):
                    extra[f"alignment.{mav}.{k}"] = d.get(k)
            for r, f in ((m.values.get("localization") or {}).get("frames") or {}).items():
                extra[f"frame_error_deg.{r}"] = f.get("error_deg")
            z = frame_sigma_z(m.values)
            extra.update({f"frame_z.{r}": v for r, v in z.items()})
            z_all.setdefault(name, []).extend(z.values())
            extra["planning.skipped_reasons"] = "; ".join(m.get("planning.skipped") or []) or None
            for k, v in extra.items():
                rows.append({"scenario": name, "seed": seed, "item": k, "value": v})
            summary[f"{name}.{seed}"] = {r["item"]: r["value"] for r in rows
                                         if r.get("scenario") == name and r.get("seed") == seed}
        for path, _, _ in _targets(name):
            vals = [v for v in values.get(path, []) if isinstance(v, int | float)]
            summary[f"{name}.{path}.seeds_met"] = f"{met_count.get(path, 0)}/{len(seeds)}"
            summary[f"{name}.{path}.values"] = vals
        zs = np.array(z_all.get(name, []), dtype=float)
        if zs.size:
            summary[f"{name}.frame_sigma.rms_z"] = float(np.sqrt(np.mean(zs**2)))
            summary[f"{name}.frame_sigma.within_2sigma"] = float(np.mean(np.abs(zs) < 2.0))
    summary["load_after"] = os.getloadavg()[0]
    return BenchResult(
        name="demo",
        columns=["scenario", "seed", "item", "value", "target", "met"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
