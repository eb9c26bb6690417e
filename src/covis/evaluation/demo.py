"""Evaluation of a simulated mission against the simulator's ground truth.

The mission never sees the truth; this module is the only place where estimates and
truth meet. Definitions (what each number in ``metrics.json`` means):

- ``localization.rmse_m``: RMSE of the 3D MAV positions in the common frame against the
  truth, over every epoch from the first oriented estimate to the end (no alignment:
  in the simulator the common frame is the world frame). ``rmse_xy_m`` the same in the
  plane, ``rmse_flight_m`` only during the DMTSPN flight.
- ``localization.crlb_rmse_m``: RMS over the same epochs of the localizer's own predicted
  accuracy (health record CRLB from the current geometry).
- ``localization.orientation_error_deg``: angle of the best rotation (2D Kabsch, centroids
  removed, proper rotations only) that maps the estimated positions of all nodes onto the
  true ones, at the first oriented epoch; ``..._max_deg`` over the run.
- ``rigidity.min_eigenvalue``: minimum rigidity eigenvalue from LOCALIZED to the end.
- ``planning.*``: ``check_plan`` on our plan and on the baseline (same scenario).
- ``reconstruction.alignment_rmse_m``: pointwise RMSE of every MAV depth point as placed in
  the merged cloud (estimated camera pose, after the optional refinement) against the same
  point placed with the true pose; ``alignment_rmse_before_refinement_m`` the same with the
  estimated poses alone (equal when refinement is off).
- ``reconstruction.blind_spot_coverage``: fraction of the blind-spot cells with at least
  one MAV depth point, the points placed with the true poses (what was really observed);
  ``blind_spot_coverage_estimated`` with the estimated poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from covis.evaluation.alignment import kabsch_angle_rad
from covis.reconstruction import blind_spot_coverage, transform_points
from covis.rotations import wrap_angle, wxyz_to_yaw
from covis.sim.mission_driver import SimRun

__all__ = ["TARGETS", "DemoMetrics", "compute_metrics"]

# (metric path, comparison, threshold) — the targets for the default noise.
TARGETS: tuple[tuple[str, str, float], ...] = (
    ("localization.rmse_m", "<", 0.15),
    ("localization.orientation_error_deg", "<", 2.0),
    ("planning.fov_violation_fraction", "==", 0.0),
    ("reconstruction.alignment_rmse_m", "<", 0.05),
    ("reconstruction.blind_spot_coverage", ">", 0.80),
)


@dataclass(frozen=True)
class DemoMetrics:
    """Nested metrics (``as_dict()`` is what metrics.json holds) plus per-epoch series."""

    values: dict[str, Any]
    mav_error_t_s: np.ndarray
    mav_error_m: dict[str, np.ndarray]

    def get(self, path: str) -> Any:
        group, key = path.split(".", 1)
        return self.values.get(group, {}).get(key)

    def as_dict(self) -> dict[str, Any]:
        return {k: dict(v) if isinstance(v, dict) else v for k, v in self.values.items()}

    def target_rows(self) -> list[dict[str, Any]]:
        rows = []
        for path, op, thr in TARGETS:
            v = self.get(path)
            ok = None
            if isinstance(v, int | float) and math.isfinite(v):
                ok = {"<": v < thr, ">": v > thr, "==": v == thr}[op]
            rows.append({"metric": path, "value": v, "target": f"{op} {thr:g}", "met": ok})
        return rows


def _f(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _localization(
    run: SimRun,
) -> tuple[dict[str, Any], dict[str, Any], np.ndarray, dict[str, np.ndarray]]:
    mavs = run.team.mav_ids
    nodes = list(run.true_xyz)
    have = np.all([np.all(np.isfinite(run.est_xyz[m]), axis=1) for m in mavs], axis=0)
    idx = np.flatnonzero(have)
    loc: dict[str, Any] = {"epochs": int(idx.size)}
    rig: dict[str, Any] = {}
    err_series: dict[str, np.ndarray] = {}
    if idx.size:
        e3 = np.stack([np.linalg.norm(run.est_xyz[m][idx] - run.true_xyz[m][idx], axis=1)
                       for m in mavs])
        exy = np.stack([np.linalg.norm(run.est_xyz[m][idx, :2] - run.true_xyz[m][idx, :2],
                                       axis=1) for m in mavs])
        ez = np.stack([np.abs(run.est_xyz[m][idx, 2] - run.true_xyz[m][idx, 2]) for m in mavs])
        loc["rmse_m"] = float(np.sqrt(np.mean(e3**2)))
        loc["rmse_xy_m"] = float(np.sqrt(np.mean(exy**2)))
        loc["rmse_z_m"] = float(np.sqrt(np.mean(ez**2)))
        loc["max_error_m"] = float(e3.max())
        fly = np.array([run.phases[i] == "fly" for i in idx])
        loc["rmse_flight_m"] = float(np.sqrt(np.mean(e3[:, fly] ** 2))) if fly.any() else None
        crlb = [run.health[i].crlb_rmse_m for i in idx]
        crlb_v = np.array([c for c in crlb if c is not None and math.isfinite(c)])
        loc["crlb_rmse_m"] = float(np.sqrt(np.mean(crlb_v**2))) if crlb_v.size else None
        loc["rmse_over_crlb_xy"] = (
            loc["rmse_xy_m"] / loc["crlb_rmse_m"] if loc["crlb_rmse_m"] else None
        )
        # Orientation of the realization: best rotation est -> truth over all nodes.
        angles, mirrors = [], []
        for i in idx:
            ok = [n for n in nodes if np.all(np.isfinite(run.est_xyz[n][i]))]
            if len(ok) < 3:
                continue
            a, mir = kabsch_angle_rad(
                np.array([run.est_xyz[n][i, :2] for n in ok]),
                np.array([run.true_xyz[n][i, :2] for n in ok]),
            )
            angles.append(a)
            mirrors.append(mir)
        if angles:
            loc["orientation_error_deg"] = math.degrees(angles[0])
            loc["orientation_error_max_deg"] = math.degrees(max(angles))
            loc["mirror_error"] = bool(mirrors[0])
        yaw_err = []
        for m in mavs:
            q = run.est_wxyz[m][idx]
            yaw_est = np.array([wxyz_to_yaw(qk) for qk in q])
            d = wrap_angle(yaw_est - run.true_yaw[m][idx])
            yaw_err.append(d)
        loc["mav_yaw_rmse_deg"] = math.degrees(float(np.sqrt(np.mean(np.square(yaw_err)))))
        err_series = {m: e3[k] for k, m in enumerate(mavs)}
    loc_started = [i for i, s in enumerate(run.states)
                   if s not in ("WAIT_CONNECTED", "WAIT_RIGID", "wait_connected", "wait_rigid")]
    if loc_started:
        lam = np.array([run.health[i].rigidity_eigenvalue for i in loc_started], dtype=float)
        rig["min_eigenvalue"] = _f(float(np.nanmin(lam)))
        fly_i = [i for i in loc_started if run.phases[i] == "fly"]
        rig["min_eigenvalue_flight"] = (
            _f(float(np.nanmin([run.health[i].rigidity_eigenvalue for i in fly_i])))
            if fly_i else None
        )
        rig["degraded_epochs"] = int(sum(s.upper() == "DEGRADED" for s in run.states))
    t_idx = run.t_s[idx] if idx.size else np.zeros(0)
    return loc, rig, t_idx, err_series


def _planning(run: SimRun) -> dict[str, Any]:
    plan = run.result.plan
    if plan is None:
        return {"planned": False}
    ours, base = plan.ours_report, plan.baseline_report
    out: dict[str, Any] = {
        "planned": True,
        "n_neighborhoods": len(run.result.neighborhoods),
        "skipped": list(plan.skipped),
        "fov_violation_fraction": float(ours.fov_violation_fraction),
        "los_violation_fraction": float(ours.los_violation_fraction),
        "any_violation_fraction": float(ours.any_violation_fraction),
        "max_angular_separation_rad": float(ours.max_angular_separation_rad),
        "fov_h_rad": float(run.team.fov_h_rad),
        "makespan_s": float(plan.ours.makespan_s),
        "baseline_fov_violation_fraction": None,
        "baseline_los_violation_fraction": None,
        "baseline_max_angular_separation_rad": None,
        "baseline_makespan_s": None,
    }
    if base is not None and plan.baseline is not None:
        out.update({
            "baseline_fov_violation_fraction": float(base.fov_violation_fraction),
            "baseline_los_violation_fraction": float(base.los_violation_fraction),
            "baseline_max_angular_separation_rad": float(base.max_angular_separation_rad),
            "baseline_makespan_s": float(plan.baseline.makespan_s),
        })
    else:
        out["baseline_error"] = plan.baseline_error
    return out


def _reconstruction(run: SimRun) -> dict[str, Any]:
    res = run.result
    out: dict[str, Any] = {
        "n_frames": len(res.frames),
        "n_neighborhoods": len(res.neighborhoods),
        "merged_points": int(res.merged_cloud.shape[0]),
        "ugv_points": int(res.ugv_cloud_world.shape[0]),
        "refined_frames": int(res.refined_frames),
    }
    est, true, ref = [], [], []
    for f in res.frames:
        T_true = run.T_world_cam_true.get((f.mav, f.t_s))
        if T_true is None:
            continue
        est.append(transform_points(f.T_world_cam_est, f.points_cam))
        true.append(transform_points(T_true, f.points_cam))
        T_ref = f.T_world_cam_refined if f.T_world_cam_refined is not None else f.T_world_cam_est
        ref.append(transform_points(T_ref, f.points_cam))
    if est:
        P_est, P_true, P_ref = np.concatenate(est), np.concatenate(true), np.concatenate(ref)
        out["alignment_rmse_before_refinement_m"] = float(
            np.sqrt(np.mean(np.sum((P_est - P_true) ** 2, axis=1)))
        )
        out["alignment_rmse_m"] = float(np.sqrt(np.mean(np.sum((P_ref - P_true) ** 2, axis=1))))
        out["mav_points"] = int(P_true.shape[0])
        if res.neighborhoods:
            out["blind_spot_coverage"] = blind_spot_coverage(res.neighborhoods, P_true)
            out["blind_spot_coverage_estimated"] = blind_spot_coverage(res.neighborhoods, P_est)
    return out


def compute_metrics(run: SimRun, *, runtime_s: float | None = None) -> DemoMetrics:
    """All demo metrics of one run (see the module docstring for the definitions)."""
    loc, rig, t_err, err = _localization(run)
    values: dict[str, Any] = {
        "scenario": {"name": run.scenario.name, "seed": int(run.scenario.seed),
                     "ugvs": len(run.team.ugvs), "mavs": len(run.team.mavs),
                     "static_nodes": len(run.team.static_nodes),
                     "simulated_s": float(run.t_s[-1]) if run.t_s.size else 0.0},
        "localization": loc,
        "rigidity": rig,
        "planning": _planning(run),
        "reconstruction": _reconstruction(run),
        "phases": {"start_s": dict(run.result.phase_starts_s),
                   "wall_s": dict(run.phase_wall_s)},
    }
    values["runtime_s"] = float(runtime_s if runtime_s is not None else run.wall_s)
    return DemoMetrics(values=values, mav_error_t_s=t_err, mav_error_m=err)
