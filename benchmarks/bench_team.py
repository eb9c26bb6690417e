"""`covis team up` against the in-process demo: same scenario, same seed, same mission?

Protocol: the default scenario, seed ``SEED``, the demo's quick sensor sizes (6000-beam
scans, 106 x 60 depth at 1 Hz), or with ``COVIS_BENCH_TEAM_SENSORS=full`` a full-size
demo's (the scenario's lidar and camera, depth at 2 Hz: ``covis team up --sensors full``
against ``covis demo`` without ``--quick``).  A: ``covis team up --record`` (one process per robot, the
team node, the simulation clock and the recorder, lock-stepped on ``/clock`` over a
loopback-only DDS network).  B: ``run_mission`` in process with the same configs (what
``covis demo --quick`` runs).  Run one after the other in the same benchmark run.

From the recording (the bus as ``covis record`` wrote it): the phase of every epoch
(``/team/health``), the estimated poses (``/tf``, stamped with the epoch's simulation
time), the simulator's true poses (``/sim/truth/*``, recorded for evaluation only; the
team never reads them) and the MAV plans (``/{mav}/plan``).  Compared with B: the phase
start times, the per-epoch difference of every robot's estimate (target: within 2 cm),
the per-epoch difference of the localization errors (each run's estimate minus its own
truth: the two runs fly paths a few cm apart once their plans differ by the float32 of the
points, so this is the like-for-like localization comparison), the demo's MAV localization
RMSE on both (same definition: 3D MAV positions, epochs from the first estimate of every
MAV on), and the plans (makespan, max distance between the
two plans' MAV positions at the same plan times: same seed, same plan).  The bus carries
float32 ranges, range-finder readings and points (the ROS 2 message layouts), so the two
runs differ by that rounding, nothing else.  The demo's target rows
(``covis.evaluation.demo.compute_metrics``) of both: of B directly, of A from the
recording replayed through the team's mission (``covis team report``'s
``replay_team_recording``; its estimates are checked against the recorded ``/tf``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._common import OUT_DIR, BenchResult, load_avg, machine_info

SEED = 0
SCENARIO = "default"
TIMEOUT_S = 3600.0
SENSORS = os.environ.get("COVIS_BENCH_TEAM_SENSORS", "quick")


def _mav_rmse(est: dict[str, np.ndarray], true: dict[str, np.ndarray], mavs: list[str]) -> float:
    have = np.all([np.all(np.isfinite(est[m]), axis=1) for m in mavs], axis=0)
    e3 = np.stack([np.linalg.norm(est[m][have] - true[m][have], axis=1) for m in mavs])
    return float(np.sqrt(np.mean(e3**2)))


def _target_rows(bus, inproc) -> list[dict]:  # type: ignore[no-untyped-def]
    """The demo's target rows of both runs side by side (metric, target; value and met)."""
    rows_b = {r["metric"]: r for r in inproc.target_rows()}
    out = []
    for r in bus.target_rows():
        b = rows_b.get(r["metric"], {})
        out.append({"metric": r["metric"], "target": r["target"], "bus": r["value"],
                    "bus_met": r["met"], "inproc": b.get("value"), "inproc_met": b.get("met")})
    return out


def run() -> BenchResult:
    from covis.evaluation.demo import compute_metrics
    from covis.mission.planner import DmtspnPlanner
    from covis.runs.team_report import replay_team_recording
    from covis.runtime.nodes import sensor_driver
    from covis.runtime.recording import read_team_recording
    from covis.sim.demo_config import demo_config
    from covis.sim.mission_driver import run_mission
    from covis.sim.scenario import scenario_by_name

    scn = scenario_by_name(SCENARIO, SEED)
    driver = sensor_driver(SENSORS)
    mavs = [m.id for m in scn.mavs]
    load_before = load_avg()
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    mcap = OUT_DIR / "team.mcap"      # kept for a look (and `covis team report`)
    mcap.unlink(missing_ok=True)
    # A: the team over the bus
    with tempfile.TemporaryDirectory(prefix="covis-bench-team-") as tmp:
        log_path = Path(tmp) / "team-up.log"
        t0 = time.perf_counter()
        with open(log_path, "w") as log:   # a file, not a pipe: nobody reads it meanwhile
            proc = subprocess.run(
                [sys.executable, "-c", "from covis.cli import main; main()", "team", "up",
                 "--scenario", SCENARIO, "--seed", str(SEED), "--sensors", SENSORS,
                 "--record", str(mcap)],
                stdout=subprocess.DEVNULL, stderr=log, timeout=TIMEOUT_S, env=dict(os.environ))
        wall_bus = time.perf_counter() - t0
        if proc.returncode != 0 or not mcap.exists():
            raise RuntimeError(f"covis team up failed ({proc.returncode}): "
                               f"{log_path.read_text()[-2000:]}")
    rec = read_team_recording(mcap, mavs)
    # B: in process, as covis demo (--quick unless full sizes)
    cfg = demo_config(scn, seed=SEED, driver=driver)
    planner = DmtspnPlanner(attempts=cfg.planner.attempts, max_drops=cfg.planner.max_drops,
                            options=cfg.planner.options)
    t0 = time.perf_counter()
    sim = run_mission(cfg.scenario, rng=np.random.default_rng(cfg.seed),
                      mission_config=cfg.mission, driver=cfg.driver, planner=planner,
                      localizer_config=cfg.localizer)
    wall_inproc = time.perf_counter() - t0
    # the demo's target rows: B's run, and A's recording replayed through the mission
    t0 = time.perf_counter()
    rep = replay_team_recording(mcap, scn, SEED, driver=driver)
    wall_replay = time.perf_counter() - t0
    targets = _target_rows(compute_metrics(rep.run), compute_metrics(sim))

    # epochs of the in-process run, matched by simulation time
    t_ns = np.round(sim.t_s * 1e9).astype(np.int64)
    robots = [r for r in sim.est_xyz if r in rec.est_xyz]
    bus_est = {r: rec.series(rec.est_xyz, r, t_ns) for r in robots}
    diffs = [np.linalg.norm(bus_est[r] - sim.est_xyz[r], axis=1) for r in robots]
    both = np.concatenate([d[np.isfinite(d)] for d in diffs]) if diffs else np.zeros(0)
    only_one = sum(int(np.sum(np.isfinite(bus_est[r][:, 0]) != np.isfinite(sim.est_xyz[r][:, 0])))
                   for r in robots)
    per_epoch = np.fmax.reduce(np.vstack(diffs), axis=0) if diffs else np.zeros(0)
    true_diff = np.fmax.reduce(np.vstack([
        np.linalg.norm(rec.series(rec.true_xyz, r, t_ns) - sim.true_xyz[r], axis=1)
        for r in robots if r in rec.true_xyz]), axis=0)
    # the localization error of each run against its own truth, compared epoch by epoch:
    # what "localization within 2 cm" means once the two runs fly (slightly) different paths
    err_diff = np.fmax.reduce(np.vstack([
        np.linalg.norm((bus_est[r] - rec.series(rec.true_xyz, r, t_ns))
                       - (sim.est_xyz[r] - sim.true_xyz[r]), axis=1)
        for r in robots if r in rec.true_xyz]), axis=0)
    np.savez(OUT_DIR / "team_epochs.npz", t_s=sim.t_s, est_diff_m=per_epoch,
             true_diff_m=true_diff, err_diff_m=err_diff, phases=np.array(sim.phases))
    over = np.flatnonzero(per_epoch > 0.001)
    bus_true = {m: rec.series(rec.true_xyz, m, t_ns) for m in mavs}
    rmse_bus = _mav_rmse(bus_est, bus_true, mavs)
    rmse_inproc = _mav_rmse(sim.est_xyz, sim.true_xyz, mavs)
    plan = sim.result.plan
    plan_diff = None
    makespan_inproc = None if plan is None else float(plan.ours.makespan_s)
    makespan_bus = None
    if plan is not None and rec.plans:
        worst = 0.0
        spans = []
        for m in mavs:
            rows = rec.plans.get(m)
            if rows is None:
                worst = float("inf")
                continue
            t_rel = rows[:, 0] - rows[0, 0]
            spans.append(float(t_rel[-1]))
            ref = np.array([DmtspnPlanner().mav_state(plan.ours, m, float(t))[:3] for t in t_rel])
            worst = max(worst, float(np.max(np.linalg.norm(rows[:, 1:4] - ref, axis=1))))
        plan_diff = worst
        makespan_bus = max(spans) if spans else None
    starts_bus = rec.phase_starts_s()
    starts_inproc = {k: round(v, 3) for k, v in sim.result.phase_starts_s.items()}
    rows = [
        {"run": "team up (bus)", "epochs": len(rec.phases), "done_at_s": starts_bus.get("done"),
         "fly_at_s": starts_bus.get("fly"), "mav_rmse_m": round(rmse_bus, 4),
         "makespan_s": makespan_bus, "wall_s": round(wall_bus, 1)},
        {"run": "in-process", "epochs": len(sim.t_s), "done_at_s": starts_inproc.get("done"),
         "fly_at_s": starts_inproc.get("fly"), "mav_rmse_m": round(rmse_inproc, 4),
         "makespan_s": makespan_inproc, "wall_s": round(wall_inproc, 1)},
    ]
    summary = {
        "same_phase_starts": starts_bus == {k: v for k, v in starts_inproc.items()
                                            if k in starts_bus},
        "phase_starts_bus": starts_bus, "phase_starts_inproc": starts_inproc,
        "estimate_diff_max_m": float(both.max()) if both.size else None,
        "estimate_diff_p50_m": float(np.median(both)) if both.size else None,
        "estimate_diff_p99_m": float(np.quantile(both, 0.99)) if both.size else None,
        "true_pose_diff_max_m": float(np.nanmax(true_diff)) if true_diff.size else None,
        "localization_error_diff_max_m": (float(np.nanmax(err_diff)) if np.isfinite(err_diff).any()
                                          else None),
        "localization_error_diff_p50_m": (float(np.nanmedian(err_diff))
                                          if np.isfinite(err_diff).any() else None),
        "first_epoch_over_1mm_s": float(sim.t_s[over[0]]) if over.size else None,
        "epochs_over_1mm": int(over.size),
        "epochs_estimated_in_one_run_only": only_one,
        "estimates_within_2cm": bool(both.size and both.max() <= 0.02),
        "localization_errors_within_2cm": bool(np.isfinite(err_diff).any()
                                               and np.nanmax(err_diff) <= 0.02),
        "mav_rmse_diff_m": abs(rmse_bus - rmse_inproc),
        "plan_max_position_diff_m": plan_diff,
        "wall_bus_over_inproc": wall_bus / wall_inproc,
        "sensors": SENSORS,
        "demo_targets": targets,
        "replay_epochs": rep.epochs, "replay_vs_recorded_tf_max_m": rep.max_tf_diff_m,
        "replay_wall_s": wall_replay,
        "load_before": load_before, "load_after": load_avg(), "machine": machine_info(),
    }
    return BenchResult("team", list(rows[0]), rows, summary, protocol=__doc__ or "")
