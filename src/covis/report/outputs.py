"""Write every output of a demo run into one folder (each file atomically).

``metrics.json``, ``report.html``, ``merged_cloud.ply``, ``trajectories/<robot>_{est,true}.tum``,
``plan.json`` (the planning contract), ``mission.mcap`` and ``config.resolved.yaml``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from covis.evaluation.demo import DemoMetrics
from covis.io.atomic import write_atomic
from covis.io.mcap_writer import McapRunWriter
from covis.io.pointcloud import write_ply
from covis.io.tum import write_tum
from covis.report.html import render_report
from covis.rotations import yaw_to_wxyz
from covis.sim.mission_driver import SimRun

__all__ = ["OUTPUT_FILES", "write_mcap", "write_outputs"]

OUTPUT_FILES = ("report.html", "metrics.json", "merged_cloud.ply", "plan.json", "mission.mcap",
                "config.resolved.yaml")


def _clean(obj: Any) -> Any:
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _plan_json(run: SimRun) -> dict[str, Any] | None:
    plan = run.result.plan
    if plan is None:
        return None
    out: dict[str, Any] = {
        "fov_h_rad": float(run.team.fov_h_rad),
        "ours": plan.ours.to_contract(),
        "baseline": None if plan.baseline is None else plan.baseline.to_contract(),
        "skipped": list(plan.skipped),
    }
    if plan.baseline is None:
        out["baseline_error"] = plan.baseline_error
    return out


def write_mcap(run: SimRun, path: Path) -> dict[str, int]:
    """The run as ROS 2 messages; returns the message count per topic."""
    t = run.t_s
    with McapRunWriter(path) as w:
        for i, ti in enumerate(t):
            h = run.health[i]
            w.write_health(
                "/covis/health", float(ti), n_nodes=h.n_nodes, n_edges=h.n_edges,
                connected=h.connected, algebraic_connectivity=h.algebraic_connectivity,
                rigidity_eigenvalue=h.rigidity_eigenvalue,
                infinitesimally_rigid=h.infinitesimally_rigid, state=str(h.state),
                crlb_rmse_m=h.crlb_rmse_m, phase=run.phases[i],
            )
            for rid in run.true_xyz:
                if rid in run.team.static_nodes and i > 0:
                    continue
                w.write_pose(f"/{rid}/pose/true", float(ti), run.true_xyz[rid][i],
                             yaw_to_wxyz(float(run.true_yaw[rid][i])))
                est = run.est_xyz[rid][i]
                if np.all(np.isfinite(est)):
                    w.write_pose(f"/{rid}/pose/estimated", float(ti), est, run.est_wxyz[rid][i])
        for ts, ugv, pts in run.lidar_log:
            w.write_pointcloud(f"/{ugv}/lidar/points", ts, pts)
        res = run.result
        t_end = float(t[-1]) if t.size else 0.0
        if res.ugv_cloud_world.shape[0]:
            w.write_pointcloud("/covis/ugv_cloud", float(res.phase_starts_s.get("blind_spots", 0.0)),
                               res.ugv_cloud_world[:: max(1, res.ugv_cloud_world.shape[0] // 200000)])
        if res.plan is not None:
            t0 = float(res.plan.t_start_s)
            for name, plan in (("plan", res.plan.ours), ("baseline_plan", res.plan.baseline)):
                if plan is None:
                    continue
                for m in plan.mavs:
                    s = np.asarray(m.samples, dtype=float)
                    s = s[:: max(1, len(s) // 2000)]
                    w.write_path(f"/{m.id}/{name}", t0, s[:, 0], s[:, 1:4], s[:, 4])
        if res.merged_cloud.shape[0]:
            w.write_pointcloud("/covis/merged_cloud", t_end, res.merged_cloud)
        return dict(w.counts)


def write_outputs(
    run: SimRun,
    metrics: DemoMetrics,
    out_dir: Path,
    *,
    on_file: Callable[[str], None] | None = None,
    resolved: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Write all outputs; metrics first (small, the most important), the report last.

    ``resolved`` is the run's whole config (``DemoConfig.resolved()``); without it the
    file holds what the run itself records (scenario, team, mission).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}

    def done(name: str) -> None:
        written[name] = out_dir / name
        if on_file is not None:
            on_file(name)

    write_atomic(out_dir / "metrics.json",
                 json.dumps(_clean(metrics.as_dict()), indent=2, allow_nan=False) + "\n")
    done("metrics.json")
    resolved = resolved or {
        "scenario": run.scenario.model_dump(mode="json", by_alias=True),
        "team": run.team.model_dump(mode="json"),
        "mission": run.mission_config.model_dump(mode="json"),
    }
    write_atomic(out_dir / "config.resolved.yaml", yaml.safe_dump(_clean(resolved), sort_keys=False))
    done("config.resolved.yaml")
    plan = _plan_json(run)
    if plan is not None:
        write_atomic(out_dir / "plan.json", json.dumps(_clean(plan), allow_nan=False))
        done("plan.json")
    if run.result.merged_cloud.shape[0]:
        write_ply(out_dir / "merged_cloud.ply", run.result.merged_cloud)
        done("merged_cloud.ply")
    for rid in run.true_xyz:
        if rid in run.team.static_nodes:
            continue
        est = run.est_xyz[rid]
        ok = np.all(np.isfinite(est), axis=1) & np.all(np.isfinite(run.est_wxyz[rid]), axis=1)
        if ok.any():
            write_tum(out_dir / "trajectories" / f"{rid}_est.tum", run.t_s[ok], est[ok],
                      run.est_wxyz[rid][ok])
        q_true = np.array([yaw_to_wxyz(float(y)) for y in run.true_yaw[rid]]).reshape(-1, 4)
        write_tum(out_dir / "trajectories" / f"{rid}_true.tum", run.t_s, run.true_xyz[rid], q_true)
    done("trajectories")
    write_mcap(run, out_dir / "mission.mcap")
    done("mission.mcap")
    write_atomic(out_dir / "report.html", render_report(run, metrics))
    done("report.html")
    return written
