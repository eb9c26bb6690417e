"""`covis team up` against the in-process demo: same scenario, same seed, same mission?

Protocol: the default scenario, seed ``SEED``, the demo's quick sensor sizes (6000-beam
scans, 106 x 60 depth at 1 Hz).  A: ``covis team up --record`` (one process per robot, the
team node, the simulation clock and the recorder, lock-stepped on ``/clock`` over a
loopback-only DDS network).  B: ``run_mission`` in process with the same configs (what
``covis demo --quick`` runs).  Run one after the other in the same benchmark run.

From the recording (the bus as ``covis record`` wrote it): the phase of every epoch
(``/team/health``), the estimated poses (``/tf``, stamped with the epoch's simulation
time), the simulator's true poses (``/sim/truth/*``, recorded for evaluation only; the
team never reads them) and the MAV plans (``/{mav}/plan``).  Compared with B: the phase
start times, the per-epoch difference of every robot's estimate (target: within 2 cm),
the demo's MAV localization RMSE on both (same definition: 3D MAV positions, epochs from
the first estimate of every MAV on), and the plans (makespan, max distance between the
two plans' MAV positions at the same plan times: same seed, same plan).  The bus carries
float32 ranges, range-finder readings and points (the ROS 2 message layouts), so the two
runs differ by that rounding, nothing else.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import BenchResult, load_avg, machine_info

SEED = 0
SCENARIO = "default"
TIMEOUT_S = 3600.0


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _read_recording(path: Path, mavs: list[str]) -> dict[str, Any]:
    from covis.io.bag import iter_messages

    phases: dict[int, str] = {}
    est: dict[str, dict[int, np.ndarray]] = {}
    truth: dict[str, dict[int, np.ndarray]] = {}
    plans: dict[str, np.ndarray] = {}
    for m in iter_messages(path):
        msg: Any = m.msg
        if msg is None:
            continue
        if m.topic == "/team/health":
            team = next((s for s in msg.status if s.name == "covis/team"), None)
            if team is not None:
                kv = {x.key: x.value for x in team.values}
                phases.setdefault(_ns(msg.header.stamp), kv.get("phase", ""))
        elif m.topic == "/tf":
            for tf in msg.transforms:
                rid = tf.child_frame_id.removesuffix("/base_link")
                p = tf.transform.translation
                est.setdefault(rid, {})[_ns(tf.header.stamp)] = np.array([p.x, p.y, p.z])
        elif m.topic.startswith("/sim/truth/"):
            p = msg.pose.position
            truth.setdefault(m.topic.removeprefix("/sim/truth/"), {})[
                _ns(msg.header.stamp)] = np.array([p.x, p.y, p.z])
        elif m.topic.endswith("/plan") and m.topic.strip("/").split("/")[0] in mavs:
            rows = [(_ns(ps.header.stamp) * 1e-9, ps.pose.position.x, ps.pose.position.y,
                     ps.pose.position.z) for ps in msg.poses]
            plans[m.topic.strip("/").split("/")[0]] = np.array(rows)
    return {"phases": phases, "est": est, "truth": truth, "plans": plans}


def _phase_starts(phase_by_t: dict[int, str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for t in sorted(phase_by_t):
        out.setdefault(phase_by_t[t], round(t * 1e-9, 3))
    return out


def _mav_rmse(est: dict[str, np.ndarray], true: dict[str, np.ndarray], mavs: list[str]) -> float:
    have = np.all([np.all(np.isfinite(est[m]), axis=1) for m in mavs], axis=0)
    e3 = np.stack([np.linalg.norm(est[m][have] - true[m][have], axis=1) for m in mavs])
    return float(np.sqrt(np.mean(e3**2)))


def run() -> BenchResult:
    from covis.mission.planner import DmtspnPlanner
    from covis.runs.demo import QUICK_DRIVER
    from covis.sim.demo_config import demo_config
    from covis.sim.mission_driver import run_mission
    from covis.sim.scenario import scenario_by_name

    scn = scenario_by_name(SCENARIO, SEED)
    mavs = [m.id for m in scn.mavs]
    load_before = load_avg()
    # A: the team over the bus
    with tempfile.TemporaryDirectory(prefix="covis-bench-team-") as tmp:
        mcap = Path(tmp) / "team.mcap"
        log_path = Path(tmp) / "team-up.log"
        t0 = time.perf_counter()
        with open(log_path, "w") as log:   # a file, not a pipe: nobody reads it meanwhile
            proc = subprocess.run(
                [sys.executable, "-c", "from covis.cli import main; main()", "team", "up",
                 "--scenario", SCENARIO, "--seed", str(SEED), "--record", str(mcap)],
                stdout=subprocess.DEVNULL, stderr=log, timeout=TIMEOUT_S, env=dict(os.environ))
        wall_bus = time.perf_counter() - t0
        if proc.returncode != 0 or not mcap.exists():
            raise RuntimeError(f"covis team up failed ({proc.returncode}): "
                               f"{log_path.read_text()[-2000:]}")
        rec = _read_recording(mcap, mavs)
    # B: in process, as covis demo --quick
    cfg = demo_config(scn, seed=SEED, driver=QUICK_DRIVER)
    planner = DmtspnPlanner(attempts=cfg.planner.attempts, max_drops=cfg.planner.max_drops,
                            options=cfg.planner.options)
    t0 = time.perf_counter()
    sim = run_mission(cfg.scenario, rng=np.random.default_rng(cfg.seed),
                      mission_config=cfg.mission, driver=cfg.driver, planner=planner,
                      localizer_config=cfg.localizer)
    wall_inproc = time.perf_counter() - t0

    # epochs of the in-process run, matched by simulation time
    t_ns = np.round(sim.t_s * 1e9).astype(np.int64)
    robots = [r for r in sim.est_xyz if r in rec["est"]]
    nan3 = np.full(3, np.nan)
    bus_est = {r: np.array([rec["est"][r].get(int(t), nan3) for t in t_ns]) for r in robots}
    diffs = [np.linalg.norm(bus_est[r] - sim.est_xyz[r], axis=1) for r in robots]
    both = np.concatenate([d[np.isfinite(d)] for d in diffs]) if diffs else np.zeros(0)
    only_one = sum(int(np.sum(np.isfinite(bus_est[r][:, 0]) != np.isfinite(sim.est_xyz[r][:, 0])))
                   for r in robots)
    bus_true = {m: np.array([rec["truth"].get(m, {}).get(int(t), nan3) for t in t_ns])
                for m in mavs}
    rmse_bus = _mav_rmse(bus_est, bus_true, mavs)
    rmse_inproc = _mav_rmse(sim.est_xyz, sim.true_xyz, mavs)
    plan = sim.result.plan
    plan_diff = None
    makespan_inproc = None if plan is None else float(plan.ours.makespan_s)
    makespan_bus = None
    if plan is not None and rec["plans"]:
        worst = 0.0
        spans = []
        for m in mavs:
            rows = rec["plans"].get(m)
            if rows is None:
                worst = float("inf")
                continue
            t_rel = rows[:, 0] - rows[0, 0]
            spans.append(float(t_rel[-1]))
            ref = np.array([DmtspnPlanner().mav_state(plan.ours, m, float(t))[:3] for t in t_rel])
            worst = max(worst, float(np.max(np.linalg.norm(rows[:, 1:4] - ref, axis=1))))
        plan_diff = worst
        makespan_bus = max(spans) if spans else None
    starts_bus = _phase_starts(rec["phases"])
    starts_inproc = {k: round(v, 3) for k, v in sim.result.phase_starts_s.items()}
    rows = [
        {"run": "team up (bus)", "epochs": len(rec["phases"]), "done_at_s": starts_bus.get("done"),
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
        "epochs_estimated_in_one_run_only": only_one,
        "estimates_within_2cm": bool(both.size and both.max() <= 0.02),
        "mav_rmse_diff_m": abs(rmse_bus - rmse_inproc),
        "plan_max_position_diff_m": plan_diff,
        "wall_bus_over_inproc": wall_bus / wall_inproc,
        "load_before": load_before, "load_after": load_avg(), "machine": machine_info(),
    }
    return BenchResult("team", list(rows[0]), rows, summary, protocol=__doc__ or "")
