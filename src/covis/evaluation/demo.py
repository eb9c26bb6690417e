"""Evaluation of a simulated mission against the simulator's ground truth.

The mission never sees the truth; this module is the only place where estimates and
truth meet. The common frame is the origin UGV's odometry frame: the truth is mapped
into it through that UGV's true start pose (``SimRun.T_world_common``), never by an
alignment fitted to the estimates. Definitions (what each number in ``metrics.json``
means):

- ``localization.rmse_m``: RMSE of the 3D MAV positions in the common frame against the
  truth, over every epoch at which the pose of every MAV is published (no pose is
  published before a robot's frame offset is known). ``rmse_xy_m`` the same in the
  plane, ``rmse_flight_m`` only during the DMTSPN flight.
- ``localization.available_fraction``: fraction of the MAV epochs from the start of
  take-off on at which that MAV's pose is published; ``time_to_first_pose_s``: mission
  time at which every MAV has a pose.
- ``localization.launch_heading_error_deg``: the largest absolute error of the surveyed
  launch headings the simulator drew (the team's prior), for the record;
  ``localization.frames``: per robot the estimated odometry-frame yaw offset, its
  reported sigma and its true error at the end (against the effective offset: true yaw
  in the common frame minus the VIO yaw, which includes the VIO's yaw drift).
- ``localization.crlb_rmse_m``: RMS over the same epochs of the localizer's own predicted
  accuracy (health record CRLB from the current geometry).
- ``localization.orientation_error_deg``: angle of the best rotation (2D Kabsch, centroids
  removed, proper rotations only) that maps the realization (the localizer's positions of
  all nodes, common frame) onto the true ones, at the first oriented epoch;
  ``..._max_deg`` over the run, ``..._final_deg`` at the last epoch and
  ``..._fly_rms_deg`` the RMS over the flight's epochs (after the lidar refinement of the
  frame's yaw, :meth:`covis.localization.frames.FrameTracker.refine`).
- ``localization.nlos_weighted_ranges``: ranges the mission gave its NLOS sigma (their
  path between the estimated node positions crossed a mapped obstacle; a mission count,
  not a comparison with the truth).
- ``rigidity.min_eigenvalue``: minimum rigidity eigenvalue from LOCALIZED to the end.
- ``planning.*``: plan level: ``check_plan`` on our plan and on the baseline (same
  scenario, the mission's estimated world). Realized (``planning.realized_*``): the
  true MAV positions at every flight epoch against the true world, seen from the true
  lidar pose (true UGV position and yaw) of each MAV's tracker: horizontal and vertical
  FoV (no tolerance), LoS through the true boxes and walls, collisions (the MAV body
  sphere touching a true box or wall: a count of epochs), ``min_mav_separation_m`` (true
  3D MAV-MAV distance, every epoch). The baseline is not flown: its realized figures
  replay our flight's deviation from our plan (true minus planned position and UGV yaw
  at the same plan time, so the same localization, frame and tracking errors) on the
  baseline plan, then score it the same way.
- ``reconstruction.alignment_rmse_m``: pointwise RMSE of every MAV depth point as placed in
  the merged cloud (estimated camera pose, after the optional refinement) against the same
  point placed with the true pose; ``alignment_rmse_before_refinement_m`` the same with the
  estimated poses alone (equal when refinement is off). ``alignment_by_mav`` splits it per
  MAV: ``position_part_m`` places the points with the refined camera position and the
  true rotation, ``rotation_part_m`` with the true position and the refined rotation,
  beside the camera's position RMSE and its yaw error (mean and RMS over the frames), so
  a heading error and a position error at capture time can be told apart.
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
from covis.planning.results import MissionPlan, mav_state_at, ugv_yaw_at
from covis.planning.visibility import segments_blocked
from covis.reconstruction import blind_spot_coverage, transform_points
from covis.rotations import wrap_angle, wxyz_to_yaw
from covis.sim.mission_driver import SimRun

__all__ = ["TARGETS", "DemoMetrics", "TruthInCommon", "compute_metrics", "target_met",
           "truth_in_common"]

# (metric path, comparison, threshold) — the targets for the default noise.
TARGETS: tuple[tuple[str, str, float], ...] = (
    ("localization.rmse_m", "<", 0.15),
    ("localization.available_fraction", ">=", 0.90),
    ("localization.orientation_error_deg", "<", 1.0),
    ("planning.realized_fov_violation_fraction", "==", 0.0),
    ("planning.realized_los_violation_fraction", "==", 0.0),
    ("planning.baseline_realized_fov_violation_fraction", ">", 0.10),
    ("planning.min_mav_separation_m", ">=", 1.0),
    ("planning.realized_collisions", "==", 0),
    ("reconstruction.alignment_rmse_m", "<", 0.05),
    ("reconstruction.blind_spot_coverage", ">", 0.80),
)

_OPS = {"<": lambda v, t: v < t, ">": lambda v, t: v > t, "==": lambda v, t: v == t,
        ">=": lambda v, t: v >= t}


def target_met(op: str, value: Any, threshold: float) -> bool | None:
    """Whether ``value op threshold`` holds (None when there is no finite value)."""
    if isinstance(value, int | float) and math.isfinite(value):
        return bool(_OPS[op](value, threshold))
    return None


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
            ok = target_met(op, v, thr)
            rows.append({"metric": path, "value": v, "target": f"{op} {thr:g}", "met": ok})
        return rows


def _f(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


@dataclass(frozen=True, eq=False)
class TruthInCommon:
    """The run's truth in the common frame (the origin UGV's true start pose as origin)."""

    xyz: dict[str, np.ndarray]
    yaw: dict[str, np.ndarray]
    T_common_world: np.ndarray


def truth_in_common(run: SimRun) -> TruthInCommon:
    """Map every true position and yaw into the common frame through ``T_world_common``."""
    T_cw = np.linalg.inv(run.T_world_common)
    yaw0 = math.atan2(run.T_world_common[1, 0], run.T_world_common[0, 0])
    xyz = {r: transform_points(T_cw, v) if len(v) else v for r, v in run.true_xyz.items()}
    yaw = {r: np.asarray(wrap_angle(v - yaw0)) for r, v in run.true_yaw.items()}
    return TruthInCommon(xyz, yaw, T_cw)


def _first_index(run: SimRun, phase: str) -> int | None:
    return next((i for i, p in enumerate(run.phases) if p == phase), None)


def _localization(
    run: SimRun, truth: TruthInCommon,
) -> tuple[dict[str, Any], dict[str, Any], np.ndarray, dict[str, np.ndarray]]:
    mavs = run.team.mav_ids
    nodes = list(run.true_xyz)
    true_xyz, true_yaw = truth.xyz, truth.yaw
    have = np.all([np.all(np.isfinite(run.est_xyz[m]), axis=1) for m in mavs], axis=0)
    idx = np.flatnonzero(have)
    loc: dict[str, Any] = {"epochs": int(idx.size),
                           "nlos_weighted_ranges": int(run.result.nlos_weighted_ranges)}
    rig: dict[str, Any] = {}
    err_series: dict[str, np.ndarray] = {}
    if idx.size:
        e3 = np.stack([np.linalg.norm(run.est_xyz[m][idx] - true_xyz[m][idx], axis=1)
                       for m in mavs])
        exy = np.stack([np.linalg.norm(run.est_xyz[m][idx, :2] - true_xyz[m][idx, :2],
                                       axis=1) for m in mavs])
        ez = np.stack([np.abs(run.est_xyz[m][idx, 2] - true_xyz[m][idx, 2]) for m in mavs])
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
        yaw_err = []
        for m in mavs:
            q = run.est_wxyz[m][idx]
            yaw_est = np.array([wxyz_to_yaw(qk) for qk in q])
            d = wrap_angle(yaw_est - true_yaw[m][idx])
            yaw_err.append(d)
        loc["mav_yaw_rmse_deg"] = math.degrees(float(np.sqrt(np.mean(np.square(yaw_err)))))
        err_series = {m: e3[k] for k, m in enumerate(mavs)}
    # Orientation of the realization: best rotation est -> truth over all nodes.
    angles, mirrors, fly_angles = [], [], []
    for i in range(len(run.t_s)):
        ok = [n for n in nodes if np.all(np.isfinite(run.est_positions_xy[n][i]))]
        if len(ok) < 3:
            continue
        a, mir = kabsch_angle_rad(np.array([run.est_positions_xy[n][i] for n in ok]),
                                  np.array([true_xyz[n][i, :2] for n in ok]))
        angles.append(a)
        mirrors.append(mir)
        if run.phases[i] == "fly":
            fly_angles.append(a)
    if angles:
        loc["orientation_error_deg"] = math.degrees(angles[0])
        loc["orientation_error_max_deg"] = math.degrees(max(angles))
        loc["orientation_error_final_deg"] = math.degrees(angles[-1])
        loc["orientation_error_fly_rms_deg"] = (
            math.degrees(float(np.sqrt(np.mean(np.square(fly_angles))))) if fly_angles else None)
        loc["mirror_error"] = bool(mirrors[0])
    loc.update(_availability(run))
    loc.update(_frames(run, truth))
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


def _availability(run: SimRun) -> dict[str, Any]:
    """Pose availability of the MAVs from take-off on, and the time to the first pose."""
    out: dict[str, Any] = {"available_fraction": None, "time_to_first_pose_s": None}
    k0 = _first_index(run, "take_off")
    mavs = run.team.mav_ids
    if k0 is None or not mavs:
        return out
    have = np.array([np.all(np.isfinite(run.est_xyz[m][k0:]), axis=1) for m in mavs])
    out["available_fraction"] = float(have.mean()) if have.size else None
    every = np.all(np.array([np.all(np.isfinite(run.est_xyz[m]), axis=1) for m in mavs]), axis=0)
    first = np.flatnonzero(every)
    out["time_to_first_pose_s"] = float(run.t_s[first[0]]) if first.size else None
    return out


def _frames(run: SimRun, truth: TruthInCommon) -> dict[str, Any]:
    """Survey errors (the prior the team got) and the estimated frame offsets."""
    yaw0 = run.scenario.ugvs[0].yaw_rad
    true_launch = {u.id: u.yaw_rad - yaw0 for u in run.scenario.ugvs}
    true_launch.update({m.id: m.yaw_rad - yaw0 for m in run.scenario.mavs})
    survey = [abs(float(wrap_angle(v - true_launch[r])))
              for r, v in run.team.launch_heading_prior_rad.items()]
    frames: dict[str, Any] = {}
    for r, fo in run.frames.items():
        row: dict[str, Any] = {"yaw_deg": None if fo.yaw_rad is None else math.degrees(fo.yaw_rad),
                               "sigma_deg": _f(math.degrees(fo.sigma_rad)), "known": fo.known,
                               "source": fo.source, "t_known_s": fo.t_known_s, "error_deg": None}
        if fo.yaw_rad is not None and len(run.vio_yaw.get(r, ())):
            effective = float(wrap_angle(truth.yaw[r][-1] - run.vio_yaw[r][-1]))
            row["error_deg"] = math.degrees(float(wrap_angle(fo.yaw_rad - effective)))
        frames[r] = row
    errs = [abs(v["error_deg"]) for r, v in frames.items()
            if v["error_deg"] is not None and r != run.team.origin]
    return {"launch_heading_error_deg": math.degrees(max(survey)) if survey else None,
            "frame_yaw_error_max_deg": max(errs) if errs else None,
            "frames": frames}


def _fov_los(run: SimRun, ugv_xy_yaw: dict[str, np.ndarray], mav_xyz: dict[str, np.ndarray],
             tracker: dict[str, str]) -> dict[str, float]:
    """Fractions of MAV samples outside the true FoV (h, v, either) and without LoS, all
    in the world frame; ``ugv_xy_yaw[u]`` (T, 3) and ``mav_xyz[m]`` (T, 3)."""
    scn, world = run.scenario, run.world
    lo, hi = world.box_bounds
    hs = {u.id: u.lidar_height_m for u in scn.ugvs}
    n = h = v = either = blocked = 0
    for m, p in mav_xyz.items():
        u = tracker[m]
        us = ugv_xy_yaw[u]
        lidar = np.column_stack([us[:, 0], us[:, 1], np.full(len(us), hs[u])])
        rel = p - lidar
        az = np.abs(wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - us[:, 2]))
        el = np.abs(np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1])))
        bad_h, bad_v = az > run.team.fov_h_rad / 2, el > run.team.fov_v_rad / 2
        n += len(p)
        h += int(bad_h.sum())
        v += int(bad_v.sum())
        either += int((bad_h | bad_v).sum())
        blocked += int(segments_blocked(lidar, p, lo, hi).sum()) if len(lo) else 0
    d = max(n, 1)
    return {"hfov": h / d, "vfov": v / d, "fov": either / d, "los": blocked / d, "n": n}


def _to_world(run: SimRun, xyz_common: np.ndarray) -> np.ndarray:
    return transform_points(run.T_world_common, xyz_common)


def _realized(run: SimRun, truth: TruthInCommon) -> dict[str, Any]:
    """Realized constraints of our flight and of the baseline replayed (module docstring)."""
    plan = run.result.plan
    fly = np.array([p == "fly" for p in run.phases])
    out: dict[str, Any] = {}
    mavs = run.team.mav_ids
    if len(mavs) >= 2 and len(run.t_s):
        P = np.stack([run.true_xyz[m] for m in mavs])
        d = np.linalg.norm(P[:, None] - P[None, :], axis=3)
        d[np.arange(len(mavs)), np.arange(len(mavs))] = np.inf
        out["min_mav_separation_m"] = float(d.min())
    if plan is None or not fly.any():
        return out
    ours = plan.ours
    tracker = {m.id: m.tracker for m in ours.mavs}
    yaw0 = math.atan2(run.T_world_common[1, 0], run.T_world_common[0, 0])
    idx = np.flatnonzero(fly)
    ugv = {u: np.column_stack([run.true_xyz[u][idx, :2], run.true_yaw[u][idx]])
           for u in run.team.ugv_ids}
    mav = {m: run.true_xyz[m][idx] for m in tracker}
    r = _fov_los(run, ugv, mav, tracker)
    world = run.world
    radius = {m.id: m.body_radius_m for m in run.scenario.mavs}
    collisions = sum(int(np.sum(~world.in_free_space(run.true_xyz[m][idx], radius[m])))
                     for m in tracker)
    out.update({"realized_fov_violation_fraction": r["fov"],
                "realized_hfov_violation_fraction": r["hfov"],
                "realized_vfov_violation_fraction": r["vfov"],
                "realized_los_violation_fraction": r["los"],
                "realized_collisions": collisions,
                "realized_samples": r["n"]})
    # Our deviation from our plan at each flight epoch (plan clock: time since FLY began).
    tau = (run.t_ns[idx] - run.t_ns[idx[0]]) / 1e9   # integer-ns differences
    dev = {m: truth.xyz[m][idx] - np.array([mav_state_at(ours, m, t)[:3] for t in tau])
           for m in tracker}
    dyaw = {u: np.asarray(wrap_angle(truth.yaw[u][idx] - np.array([ugv_yaw_at(ours, u, t)
                                                                 for t in tau])))
            for u in run.team.ugv_ids}
    if plan.baseline is not None:
        out.update(_baseline_replayed(run, plan.baseline, tau, dev, dyaw, yaw0))
    return out


def _baseline_replayed(run: SimRun, base: MissionPlan, tau: np.ndarray,
                       dev: dict[str, np.ndarray], dyaw: dict[str, np.ndarray],
                       yaw0: float) -> dict[str, Any]:
    dt = float(np.median(np.diff(tau))) if len(tau) > 1 else 0.1
    tb = np.arange(0.0, base.makespan_s + 1e-9, dt)
    tracker = {m.id: m.tracker for m in base.mavs}

    def at(series: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, tau, series[:, k]) for k in range(series.shape[1])],
                        axis=1)

    mav = {}
    for m in tracker:
        planned = np.array([mav_state_at(base, m, t)[:3] for t in tb])
        mav[m] = _to_world(run, planned + at(dev[m], tb))
    ugv = {}
    for u in run.team.ugv_ids:
        yaw_c = np.array([ugv_yaw_at(base, u, t) for t in tb]) + np.interp(tb, tau, dyaw[u])
        us = next(x for x in base.ugvs if x.id == u).samples
        xy_c = np.column_stack([np.interp(tb, us[:, 0], us[:, 1]),
                                np.interp(tb, us[:, 0], us[:, 2])])
        xy_w = _to_world(run, np.column_stack([xy_c, np.zeros(len(tb))]))[:, :2]
        ugv[u] = np.column_stack([xy_w, np.asarray(wrap_angle(yaw_c + yaw0))])
    r = _fov_los(run, ugv, mav, tracker)
    return {"baseline_realized_fov_violation_fraction": r["fov"],
            "baseline_realized_hfov_violation_fraction": r["hfov"],
            "baseline_realized_vfov_violation_fraction": r["vfov"],
            "baseline_realized_los_violation_fraction": r["los"]}


def _planning(run: SimRun, truth: TruthInCommon) -> dict[str, Any]:
    plan = run.result.plan
    if plan is None:
        return {"planned": False, **_realized(run, truth)}
    ours, base = plan.ours_report, plan.baseline_report
    out: dict[str, Any] = {
        "planned": True,
        "n_neighborhoods": len(run.result.neighborhoods),
        "skipped": [str(s) for s in plan.skipped],
        "skipped_regions": len(plan.skipped),
        "fov_margin_rad": (run.result.scenario_dict or {}).get("planner", {}).get(
            "fov_margin_rad"),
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
    out.update({"realized_fov_violation_fraction": None,
                "baseline_realized_fov_violation_fraction": None})
    out.update(_realized(run, truth))
    return out


def _reconstruction(run: SimRun, truth: TruthInCommon) -> dict[str, Any]:
    res = run.result
    out: dict[str, Any] = {
        "n_frames": len(res.frames),
        "n_neighborhoods": len(res.neighborhoods),
        "merged_points": int(res.merged_cloud.shape[0]),
        "ugv_points": int(res.ugv_cloud_world.shape[0]),
        "refined_frames": int(res.refined_frames),
    }
    est, true, ref = [], [], []
    parts: dict[str, dict[str, list[np.ndarray]]] = {}
    for f in res.frames:
        T_world_cam = run.T_world_cam_true.get((f.mav, f.t_s))
        if T_world_cam is None:
            continue
        T_true = truth.T_common_world @ T_world_cam
        est.append(transform_points(f.T_world_cam_est, f.points_cam))
        true.append(transform_points(T_true, f.points_cam))
        T_ref = f.T_world_cam_refined if f.T_world_cam_refined is not None else f.T_world_cam_est
        ref.append(transform_points(T_ref, f.points_cam))
        # the error split: the refined position with the true rotation, and vice versa
        T_pos, T_rot = T_true.copy(), T_true.copy()
        T_pos[:3, 3], T_rot[:3, :3] = T_ref[:3, 3], T_ref[:3, :3]
        d = parts.setdefault(f.mav, {"all": [], "pos": [], "rot": [], "yaw": [], "dp": []})
        d["all"].append(np.sum((ref[-1] - true[-1]) ** 2, axis=1))
        d["pos"].append(np.sum((transform_points(T_pos, f.points_cam) - true[-1]) ** 2, axis=1))
        d["rot"].append(np.sum((transform_points(T_rot, f.points_cam) - true[-1]) ** 2, axis=1))
        dR = T_ref[:3, :3] @ T_true[:3, :3].T
        d["yaw"].append(np.array([math.atan2(dR[1, 0], dR[0, 0])]))
        d["dp"].append(np.array([float(np.sum((T_ref[:3, 3] - T_true[:3, 3]) ** 2))]))
    if parts:
        def rms(x: list[np.ndarray]) -> float:
            return float(np.sqrt(np.mean(np.concatenate(x))))
        out["alignment_by_mav"] = {m: {
            "rmse_m": rms(d["all"]), "position_part_m": rms(d["pos"]),
            "rotation_part_m": rms(d["rot"]), "camera_position_rmse_m": rms(d["dp"]),
            "yaw_error_mean_deg": math.degrees(float(np.mean(np.concatenate(d["yaw"])))),
            "yaw_error_rms_deg": math.degrees(float(np.sqrt(np.mean(np.concatenate(
                d["yaw"]) ** 2)))), "frames": len(d["yaw"])} for m, d in sorted(parts.items())}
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
    truth = truth_in_common(run)
    loc, rig, t_err, err = _localization(run, truth)
    values: dict[str, Any] = {
        "scenario": {"name": run.scenario.name, "seed": int(run.scenario.seed),
                     "ugvs": len(run.team.ugvs), "mavs": len(run.team.mavs),
                     "static_nodes": len(run.team.static_nodes),
                     "simulated_s": float(run.t_s[-1]) if run.t_s.size else 0.0},
        "localization": loc,
        "rigidity": rig,
        "planning": _planning(run, truth),
        "reconstruction": _reconstruction(run, truth),
        "phases": {"start_s": dict(run.result.phase_starts_s),
                   "wall_s": dict(run.phase_wall_s)},
    }
    values["runtime_s"] = float(runtime_s if runtime_s is not None else run.wall_s)
    return DemoMetrics(values=values, mav_error_t_s=t_err, mav_error_m=err)
