"""Collaborative localization: accuracy on the real TIERS recording, CRLB efficiency on
simulated ranges, and the speed of the warm epoch update and of the orientation search.

Protocol.
1. TIERS UWB case 4 test 1 (``../shared/data``): ``covis localize`` with
   configs/tiers-uwb-case4.yaml (node mapping derived from the data, common range offset
   self-calibrated from the first 5 s of ranges, never from the truth).  Per epoch the
   estimate is rigidly aligned (rotation + translation, mirror allowed before orientation)
   to the OptiTrack positions of the 7 tracked nodes.  The CRLB uses the range sigma
   measured from the realization residuals (DOF-corrected, smoothed over epochs), no truth.
   Targets: per-node RMSE < 0.10 m; RMSE / CRLB < 1.5.  Reported over all epochs and over
   the epochs after the bias calibration (the first 5 s use uncalibrated ranges).
   Antenna lever arm (evaluation only, ``evaluation.lever_arm: fit``): the same error
   against the antenna-frame truth p + R(yaw) l, one body-frame lever arm l for all
   robots fitted jointly with the per-epoch alignments; leave-one-robot-out: l fitted
   without robot k, robot k's RMSE.  Range diagnostic: per-pair median ranges vs mocap
   distances, r = s |(p_a + R_a l) - (p_b + R_b l)| + c, with/without l and s.  The
   headline rows keep the mocap body origin as truth.
2. Monte Carlo: N = 4, 6, 10, 20, 35, 50 nodes uniform in a 20 m square; edges: all pairs
   within the radius that gives every node >= 6 neighbours; only globally rigid and
   infinitesimally rigid draws are kept (5 geometries per N, seed 0).  40 trials of
   Gaussian ranges (sigma 0.1 m) per geometry; single-epoch estimator = MDS + SMACOF start,
   Huber (0.3 m) Levenberg-Marquardt, no prior; error after rigid alignment; bound =
   anchor-free CRLB (trace of pinv(Fisher)), consistent with that alignment.
   Target: sqrt(mean err^2) / sqrt(mean CRLB^2) < 1.1 for every N.
3. Speed (one BLAS thread; wall time medians): warm epoch update = ``realize`` started
   from the previous epoch after the robots moved up to 5 cm and with fresh sigma 0.1 m
   noise, N = 20 fully connected (190 edges) and N = 200 with the 10 nearest neighbours
   (~1300 edges).  Baseline in the same run: a cold ``realize_scipy`` (MDS + SMACOF +
   scipy least_squares TRF, Huber, analytic sparse Jacobian) on the same input; also
   reported: scipy started from the same warm start (``warm_scipy_*`` in the summary).
   Targets: 2 ms and 50 ms.  Peer (interleaved with the warm update, 15-40 rounds, one
   thread): GTSAM, a RangeFactor2 per range with a Huber (huber_m / sigma) robust model,
   priors fixing the same gauge, Levenberg-Marquardt at relative error tolerances 1e-5,
   1e-8 and 1e-10, graph and Values built inside the timed call; each result's max
   distance to the optimum (GTSAM at 1e-14) is reported, and the goal (issue 15) is met
   if covis is faster than the loosest GTSAM tolerance at least as accurate as covis.
   ``COVIS_BENCH_SPEED_ONLY=1`` runs only this part.  Orientation: 100k-point cloud (ground, wall, two 0.15 m MAV
   spheres), coarse-to-fine search vs an exhaustive 1 mrad sweep of both mirrors on the
   uncropped cloud; target 100 ms; peer: the 1 mrad sweep of both mirrors with the same
   crop and score and the search's rule for the flat top of the score (the middle of
   the run of best angles), which gives the same answer to the 1 mrad grid step
   (checked); the sweep that returns the first best angle (up to half the flat top
   away) is an extra row; all interleaved.  ``COVIS_BENCH_ORIENTATION_ONLY=1`` runs only
   the orientation part.  Also reported: one full ``CollaborativeLocalizer.step``
   on the TIERS bag (filter, graph health, CRLB, solve).
4. Scheduled ranging (issue 12; ``benchmarks/_scheduled_localizer.py``): N = 20 robots in
   a 40 m square (the side is the radio range) moving at 0.2 m/s with a heading random
   walk, 10 Hz cycles for 10 s, seed 0; ranges from ``covis.sim.uwb.UwbModel`` on one
   channel (1 ms per exchange, 100 per cycle; sigma 0.1 m, 5 % loss, default outliers)
   for the pairs each scheme requests, fed as epochs to ``CollaborativeLocalizer``
   (default config, ranges only). Schemes: the rigidity-aware schedule
   (``plan_schedule``, planned once a second from the localizer's estimate) and
   round-robin over the estimated in-range pairs, at 370 and 1000 ranges/s; and every
   pair every cycle (190 requests per cycle: the channel loses those beyond its air
   time). Score: per-cycle RMSE after the best rigid alignment to the truth, from 3 s on.
   ``COVIS_BENCH_NO_SCHEDULE=1`` skips this part.
"""

from __future__ import annotations

import os
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from benchmarks._common import (
    ROOT,
    SHARED_DATA,
    BenchResult,
    load_avg,
    paired_ratio,
    time_calls,
    time_interleaved,
)
from covis.evaluation import align_2d, fit_range_model
from covis.graph import crlb_anchor_free, random_disk_framework
from covis.localization import (
    exhaustive_orientation,
    realize,
    realize_scipy,
    search_orientation,
)

SIGMA = 0.1
GTSAM_TOLS = (1e-5, 1e-8, 1e-10)


def _dist(p: np.ndarray, e: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)


def _median_ms(fn: Any, repeats: int) -> float:
    return 1e3 * time_calls(fn, repeats).median_s


def bench_tiers(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    from covis.io.localize_config import load_run_config
    from covis.runs.localize import run_localize

    bag = SHARED_DATA / "tiers-uwb-case4-test1"
    cfg = load_run_config(ROOT / "configs" / "tiers-uwb-case4.yaml")
    out = ROOT / "out" / "bench" / "localization-tiers"
    t = time.perf_counter()
    s = run_localize(bag, cfg, out)
    wall = time.perf_counter() - t
    m = s.metrics
    for node, v in m["per_node_rmse_m"].items():
        rows.append({"task": f"tiers node {node}", "value": v, "unit": "m RMSE",
                     "target": "< 0.10", "pass": v < 0.10})
    cal = m.get("after_bias_calibration") or {}
    for node, v in cal.get("per_node_rmse_m", {}).items():
        rows.append({"task": f"tiers node {node} after calib.", "value": v, "unit": "m RMSE",
                     "target": "< 0.10", "pass": v < 0.10})
    if cal.get("crlb_rmse_m"):
        r_cal = cal["rmse_m"] / cal["crlb_rmse_m"]
        rows.append({"task": "tiers all after calib.", "value": cal["rmse_m"], "unit": "m RMSE",
                     "baseline": cal["crlb_rmse_m"], "ratio": r_cal, "target": "ratio < 1.5",
                     "pass": r_cal < 1.5})
        summary.update(tiers_after_calibration_rmse_m=cal["rmse_m"],
                       tiers_after_calibration_rmse_over_crlb=r_cal)
    ant = m.get("antenna_frame_truth")
    if ant and "rmse_m" in ant:
        rows.append({"task": "tiers antenna frame (l fitted, eval only)", "value": ant["rmse_m"],
                     "unit": "m RMSE", "baseline": ant["crlb_rmse_m"],
                     "ratio": ant["rmse_over_crlb"], "target": "ratio < 1.5",
                     "pass": ant["rmse_over_crlb"] < 1.5})
        ac = ant.get("after_bias_calibration") or {}
        if ac.get("rmse_over_crlb"):
            rows.append({"task": "tiers antenna frame after calib.", "value": ac["rmse_m"],
                         "unit": "m RMSE", "baseline": ac["crlb_rmse_m"],
                         "ratio": ac["rmse_over_crlb"], "target": "ratio < 1.5",
                         "pass": ac["rmse_over_crlb"] < 1.5})
        for node, v in ant["heldout_rmse_m"].items():
            rows.append({"task": f"tiers node {node} antenna frame, l held out", "value": v,
                         "unit": "m RMSE", "target": "< 0.10", "pass": v < 0.10})
        summary.update(tiers_lever_arm_m=ant["lever_arm_m"],
                       tiers_antenna_rmse_m=ant["rmse_m"],
                       tiers_antenna_rmse_over_crlb=ant["rmse_over_crlb"],
                       tiers_antenna_after_calibration_rmse_m=ac.get("rmse_m"),
                       tiers_antenna_heldout_rmse_m=ant["heldout_rmse_m"])
        summary["tiers_range_fits"] = _tiers_range_fits(bag, cfg)
    ratio = m["rmse_m"] / m["crlb_rmse_m"]
    rows.append({"task": "tiers all nodes", "value": m["rmse_m"], "unit": "m RMSE",
                 "baseline": m["crlb_rmse_m"], "ratio": ratio, "target": "ratio < 1.5",
                 "pass": ratio < 1.5})
    summary.update(tiers_rmse_m=m["rmse_m"], tiers_median_m=m["median_m"],
                   tiers_p90_m=m["p90_m"], tiers_crlb_rmse_m=m["crlb_rmse_m"],
                   tiers_rmse_over_crlb=ratio, tiers_sigma_measured_m=m["sigma_measured_m"],
                   tiers_range_bias_m=m["range_bias_common_m"],
                   tiers_rejected=m["rejected_ranges"], tiers_epochs=m["epochs"],
                   tiers_replay_s=wall, tiers_step_ms=1e3 * wall / max(m["epochs"], 1))


def _tiers_range_fits(bag: Path, cfg: Any) -> dict[str, Any]:
    """Raw per-pair median ranges vs the mocap poses: offset, +scale, +lever arm, both."""
    import re

    from covis.io.bag import iter_messages

    node_of = {c.truth: n for n, c in cfg.nodes.items() if c.truth}
    ranges: dict[tuple[str, str], list[float]] = {}
    pose: dict[str, list[list[float]]] = {}
    for msg in iter_messages(bag):
        body: Any = msg.msg
        if (g := re.match(r"/uwb/tof/n_(\w+)/n_(\w+)/distance$", msg.topic)):
            if g[1] in node_of.values() and g[2] in node_of.values():
                ranges.setdefault((min(g[1], g[2]), max(g[1], g[2])), []).append(
                    float(body.range))
        elif msg.topic in node_of:
            ps = body.pose
            q = ps.orientation
            pose.setdefault(node_of[msg.topic], []).append(
                [ps.position.x, ps.position.y,
                 float(np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))])
    names = sorted(pose)
    mean = {n: np.mean(pose[n], axis=0) for n in names}   # parked robots
    pairs = sorted(ranges)
    e = np.array([[names.index(a), names.index(b)] for a, b in pairs])
    r = np.array([np.median(ranges[p]) for p in pairs])
    xy = np.stack([mean[n][:2] for n in names])
    yaw = np.array([mean[n][2] for n in names])
    out: dict[str, Any] = {}
    for label, lever, scale in (("offset", False, False), ("offset+scale", False, True),
                                ("offset+lever", True, False),
                                ("offset+scale+lever", True, True)):
        f = fit_range_model(r, e, xy, yaw, names, lever_arm=lever, scale=scale)
        out[label] = {"lever_arm_m": f.lever_arm_m.tolist(), "scale": f.scale,
                      "offset_m": f.offset_m, "residual_rms_m": f.residual_rms_m,
                      "heldout_residual_rms_m": f.heldout_residual_rms_m}
    return out


def bench_crlb(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    rng = np.random.default_rng(0)
    worst = 0.0
    for n in (4, 6, 10, 20, 35, 50):
        se, sc = [], []
        for _ in range(5):
            p, e = random_disk_framework(rng, n)
            d = _dist(p, e)
            sc.append(float(np.mean(crlb_anchor_free(p, e, np.full(len(e), SIGMA)) ** 2)))
            errs = []
            for _ in range(40):
                est = realize(n, e, d + rng.normal(0, SIGMA, len(e)), SIGMA, 0, 1, huber_m=0.3,
                              max_iterations=100)
                errs.append(float(np.mean(align_2d(est.positions_xy, p).errors_m ** 2)))
            se.append(float(np.mean(errs)))
        rmse, crlb = float(np.sqrt(np.mean(se))), float(np.sqrt(np.mean(sc)))
        worst = max(worst, rmse / crlb)
        rows.append({"task": f"MC N={n}", "value": rmse, "unit": "m RMSE", "baseline": crlb,
                     "ratio": rmse / crlb, "target": "ratio < 1.1", "pass": rmse / crlb < 1.1})
    summary["mc_worst_rmse_over_crlb"] = worst


def _gtsam_realize() -> Any:
    """GTSAM peer: RangeFactor2 + Huber + Levenberg-Marquardt, graph build included.

    Gauge as covis's: a tight prior fixes the origin node, a prior tight in y only fixes
    the axis node's y (its x prior has sigma 1 km, i.e. free). Huber threshold in
    whitened units = huber_m / sigma, as in covis.
    """
    try:
        import gtsam
    except ImportError:
        return None
    from covis.localization.realization import apply_gauge

    def solve(n: int, e: np.ndarray, z: np.ndarray, sigma: float, init_xy: np.ndarray,
              rel_tol: float, huber_m: float = 0.2) -> np.ndarray:
        graph = gtsam.NonlinearFactorGraph()
        rob = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(huber_m / sigma),
            gtsam.noiseModel.Isotropic.Sigma(1, sigma))
        for (i, j), r in zip(e.tolist(), z.tolist(), strict=True):
            graph.add(gtsam.RangeFactor2(i, j, r, rob))
        init = apply_gauge(init_xy, 0, 1)
        graph.add(gtsam.PriorFactorPoint2(0, np.zeros(2),
                                          gtsam.noiseModel.Isotropic.Sigma(2, 1e-6)))
        graph.add(gtsam.PriorFactorPoint2(1, np.array([init[1, 0], 0.0]),
                                          gtsam.noiseModel.Diagonal.Sigmas(np.array([1e3, 1e-6]))))
        values = gtsam.Values()
        for k in range(n):
            values.insert(k, init[k])
        params = gtsam.LevenbergMarquardtParams()
        params.setRelativeErrorTol(rel_tol)
        params.setAbsoluteErrorTol(0.0)
        params.setMaxIterations(100)
        res = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        return np.array([res.atPoint2(k) for k in range(n)])

    return solve


def bench_speed(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    rng = np.random.default_rng(1)
    gt = _gtsam_realize()
    for n, target_ms, complete in ((20, 2.0, True), (200, 50.0, False)):
        p = rng.uniform(0, np.sqrt(n) * 3, (n, 2))
        if complete:
            e = np.stack(np.triu_indices(n, 1), 1).astype(np.int64)
        else:
            _, nb = cKDTree(p).query(p, 11)
            pairs = np.stack([np.repeat(np.arange(n), 10), nb[:, 1:].reshape(-1)], 1)
            e = np.unique(np.sort(pairs, axis=1), axis=0).astype(np.int64)
        prev = realize(n, e, _dist(p, e), SIGMA, 0, 1).positions_xy
        moved = p + rng.uniform(-0.05, 0.05, p.shape)
        z = _dist(moved, e) + rng.normal(0, SIGMA, len(e))
        args = (n, e, z, SIGMA, 0, 1)
        fns: dict[str, Any] = {"covis": partial(realize, *args, init_xy=prev)}
        if gt is not None:
            for tol in GTSAM_TOLS:
                fns[f"gtsam {tol:g}"] = partial(gt, n, e, z, SIGMA, prev, tol)
        ser = time_interleaved(fns, 40 if n == 20 else 15)
        warm = 1e3 * ser["covis"].median_s
        cold = _median_ms(partial(realize_scipy, *args), 10 if n == 20 else 2)
        warm_scipy = _median_ms(partial(realize_scipy, *args, init_xy=prev), 20 if n == 20 else 2)
        a = ser["covis"].result.positions_xy
        b = realize_scipy(n, e, z, SIGMA, 0, 1).positions_xy
        agree = float(min(np.abs(a - b).max(), np.abs(a - b * [1, -1]).max()))
        # the optimum: GTSAM run to a relative error change of 1e-14 (independent of covis)
        optimum = gt(n, e, z, SIGMA, prev, 1e-14) if gt is not None else None
        rows.append({"task": f"warm update N={n} E={len(e)}", "value": warm, "unit": "ms",
                     "baseline": cold, "ratio": cold / warm, "target": f"< {target_ms} ms",
                     "pass": warm < target_ms})
        summary[f"warm_N{n}_ms"] = warm
        summary[f"warm_N{n}_spread"] = ser["covis"].spread()
        summary[f"cold_scipy_N{n}_ms"] = cold
        summary[f"warm_scipy_N{n}_ms"] = warm_scipy   # scipy from the same warm start
        summary[f"warm_vs_scipy_N{n}_max_diff_m"] = agree
        if optimum is not None:
            err = float(np.abs(a - optimum).max())
            summary[f"warm_N{n}_max_err_vs_optimum_m"] = err
            equal = None
            for tol in GTSAM_TOLS:
                srs = ser[f"gtsam {tol:g}"]
                g_err = float(np.abs(srs.result - optimum).max())
                ratio = paired_ratio(srs, ser["covis"])
                rows.append({"task": f"  GTSAM LM rel tol {tol:g}, N={n} (peer)",
                             "value": 1e3 * srs.median_s, "unit": "ms",
                             "baseline": g_err, "ratio": ratio,
                             "target": "max err vs optimum (m) | covis speedup",
                             "pass": ""})
                summary[f"gtsam_N{n}_tol{tol:g}_ms"] = 1e3 * srs.median_s
                summary[f"gtsam_N{n}_tol{tol:g}_max_err_vs_optimum_m"] = g_err
                summary[f"speedup_vs_gtsam_N{n}_tol{tol:g}"] = ratio
                if equal is None and g_err <= max(err, 1e-6):
                    equal = (tol, ratio)
            rows.append({"task": f"  covis error vs optimum N={n}", "value": err, "unit": "m",
                         "baseline": "", "ratio": "", "target": "", "pass": ""})
            if n == 200:
                # the loosest GTSAM tolerance that is at least as accurate as covis
                summary["gtsam_equal_accuracy_tol"] = equal[0] if equal else "none tried"
                summary["goal_warm_N200_le_gtsam_met"] = bool(equal is not None
                                                              and equal[1] >= 1.0)
    bench_orientation(rows, summary)


def _sweep_plateau(cloud: np.ndarray, gauge: np.ndarray, z: np.ndarray,
                   resolution_rad: float = 1e-3) -> tuple[float, bool]:
    """The peer of the orientation search, computing the same answer: the same exact
    crop and score (``_Scorer``), every theta on a ``resolution_rad`` grid for both
    mirrors, then the same rule as the search for the flat top of the score (the middle
    of the contiguous run of best-scoring grid angles around the first best one, taken
    around the circle)."""
    from covis.localization.orientation import _Scorer

    scorer = _Scorer(cloud, gauge, z, 0.0, 0.25, crop=True)
    grid = np.arange(0.0, 2 * np.pi, resolution_rad)
    s = {m: scorer(grid, m) for m in (False, True)}
    mirrored = bool(s[True].max() > s[False].max())
    sc = s[mirrored]
    top = sc >= sc.max() - 1e-12
    k = int(np.argmax(sc))
    n = len(grid)
    lo = hi = 0
    while lo > -n and top[(k + lo - 1) % n]:
        lo -= 1
    while hi < n and top[(k + hi + 1) % n]:
        hi += 1
    return float(np.mod(grid[k] + 0.5 * (lo + hi) * resolution_rad, 2 * np.pi)), mirrored


def bench_orientation(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    """Orientation search on 100k points against the 1 mrad sweep with the same crop,
    score and plateau rule (interleaved); ``COVIS_BENCH_ORIENTATION_ONLY=1`` runs only
    this part."""
    rng = np.random.default_rng(2)
    n = 50_000
    mav = np.array([[6.0, 2.0, 1.5], [9.0, -3.0, 2.2]])
    parts = [np.c_[rng.uniform(0, 20, n), rng.uniform(-10, 10, n), rng.normal(0, 0.01, n)],
             np.c_[np.full(n - 300, 14.0), rng.uniform(-10, 10, n - 300),
                   rng.uniform(0, 3, n - 300)]]
    for c in mav:
        v = rng.normal(size=(150, 3))
        parts.append(c + 0.15 * v / np.linalg.norm(v, axis=1)[:, None])
    cloud = np.vstack(parts)
    theta = 2.2
    cth, sth = np.cos(-theta), np.sin(-theta)
    gauge = (mav[:, :2] @ np.array([[cth, -sth], [sth, cth]]).T) * [1, -1]
    ser = time_interleaved(
        {"covis": lambda: search_orientation(cloud, gauge, mav[:, 2]),
         "sweep": lambda: _sweep_plateau(cloud, gauge, mav[:, 2]),
         "cropped": lambda: exhaustive_orientation(cloud, gauge, mav[:, 2], crop=True)}, 11)
    fast = 1e3 * ser["covis"].median_s
    slow = _median_ms(lambda: exhaustive_orientation(cloud, gauge, mav[:, 2]), 2)
    res = ser["covis"].result
    peer_theta, peer_mirrored = ser["sweep"].result
    argmax = ser["cropped"].result

    def gap(a: float, b: float) -> float:
        return abs(float(np.angle(np.exp(1j * (a - b)))))

    diff = gap(res.theta_rad, peer_theta)
    # both sides locate each edge of the flat top on a 1 mrad grid (offset from each
    # other), so their middles agree to the grid step
    agree = peer_mirrored == res.mirrored and diff <= 1e-3 + 1e-9
    summary["orientation_sweep_plateau_ms"] = 1e3 * ser["sweep"].median_s
    summary["orientation_speedup_vs_sweep_plateau"] = paired_ratio(ser["sweep"], ser["covis"])
    summary["orientation_vs_sweep_plateau_theta_diff_rad"] = diff
    summary["orientation_agrees_with_sweep_1mrad"] = bool(agree)
    summary["orientation_sweep_cropped_ms"] = 1e3 * ser["cropped"].median_s
    summary["orientation_speedup_vs_cropped_sweep"] = paired_ratio(ser["cropped"], ser["covis"])
    summary["orientation_vs_cropped_sweep_theta_diff_rad"] = gap(res.theta_rad,
                                                                 argmax.theta_rad)
    err = gap(res.theta_rad, theta)
    rows.append({"task": f"orientation {len(cloud)} pts", "value": fast, "unit": "ms",
                 "baseline": slow, "ratio": slow / fast, "target": "< 100 ms",
                 "pass": fast < 100 and res.mirrored and err < 0.01})
    rows.append({"task": "  1 mrad sweep, same crop, score and plateau rule (peer)",
                 "value": 1e3 * ser["sweep"].median_s, "unit": "ms", "baseline": diff,
                 "ratio": summary["orientation_speedup_vs_sweep_plateau"],
                 "target": "same answer within 1 mrad | covis speedup", "pass": agree})
    rows.append({"task": "  1 mrad sweep, first best angle (extra)",
                 "value": 1e3 * ser["cropped"].median_s, "unit": "ms",
                 "baseline": summary["orientation_vs_cropped_sweep_theta_diff_rad"],
                 "ratio": summary["orientation_speedup_vs_cropped_sweep"],
                 "target": "theta diff (rad) | covis speedup",
                 "pass": argmax.mirrored == res.mirrored})
    summary.update(orientation_ms=fast, orientation_exhaustive_ms=slow,
                   orientation_theta_error_rad=err)


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "(unset)"),
        "load_avg_1min": os.getloadavg()[0],
    }
    if os.environ.get("COVIS_BENCH_ORIENTATION_ONLY"):
        bench_orientation(rows, summary)
        summary["load_avg"] = load_avg()
        return BenchResult(name="localization_orientation",
                           columns=["task", "value", "unit", "baseline", "ratio", "target",
                                    "pass"], rows=rows, summary=summary, protocol=__doc__ or "")
    if os.environ.get("COVIS_BENCH_SPEED_ONLY"):
        bench_speed(rows, summary)
        summary["load_avg"] = load_avg()
        return BenchResult(name="localization_speed",
                           columns=["task", "value", "unit", "baseline", "ratio", "target",
                                    "pass"], rows=rows, summary=summary, protocol=__doc__ or "")
    if (SHARED_DATA / "tiers-uwb-case4-test1").is_dir():
        bench_tiers(rows, summary)
    else:
        summary["tiers"] = f"skipped: no data at {Path(SHARED_DATA)}"
    bench_crlb(rows, summary)
    bench_speed(rows, summary)
    if not os.environ.get("COVIS_BENCH_NO_SCHEDULE"):
        from benchmarks._scheduled_localizer import bench_scheduled

        bench_scheduled(rows, summary)
    summary["load_avg"] = load_avg()
    return BenchResult(
        name="localization",
        columns=["task", "value", "unit", "baseline", "ratio", "target", "pass"],
        rows=rows, summary=summary, protocol=__doc__ or "")
