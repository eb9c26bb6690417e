"""Write every output of a demo run into one folder (each file atomically).

``metrics.json``, ``report.html``, ``merged_cloud.ply``, ``trajectories/<robot>_{est,true}.tum``,
``plan.json`` (``covis.io.plan_json``), ``mission.mcap``, ``config.resolved.yaml``, and from
the run's epoch log (``covis.report.epoch_log``): ``positions.csv`` / ``rigidity.csv`` (the
localizer's output in ``covis localize``'s format) and ``replay.yaml`` (the ``covis
localize`` config of ``mission.mcap``: ``covis localize mission.mcap --config replay.yaml
--out DIR`` reproduces ``positions.csv``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from covis.evaluation.demo import DemoMetrics
from covis.io.atomic import write_atomic
from covis.io.localize_outputs import (
    EpochWriters,
    rigidity_eigenvalue_computed,
    rigidity_eigenvalue_text,
)
from covis.io.mcap_writer import (
    SIM_START_NS,
    DiagnosticStatusRecord,
    McapRunWriter,
    TransformRecord,
    stamp_ns,
)
from covis.io.plan_json import plan_document, write_plan_json
from covis.io.pointcloud import write_ply
from covis.io.tum import write_tum
from covis.localization import LocalizerConfig
from covis.mission import MissionOutput
from covis.report.epoch_log import EpochLog, replay_config, write_sensor_streams
from covis.report.html import render_report
from covis.rotations import yaw_to_wxyz
from covis.sim.mission_driver import SimRun

__all__ = ["OUTPUT_FILES", "plan_json", "write_mcap", "write_outputs", "write_positions"]

OUTPUT_FILES = ("report.html", "metrics.json", "merged_cloud.ply", "plan.json", "mission.mcap",
                "config.resolved.yaml", "positions.csv", "rigidity.csv", "replay.yaml")
HEALTH_TOPIC = "/team/health"   # covis.runtime.topics.HEALTH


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


def plan_json(run: SimRun) -> dict[str, Any] | None:
    """The run's plan in the one plan.json format (``covis.io.plan_json``)."""
    plan = run.result.plan
    if plan is None or run.result.scenario is None:
        return None
    return plan_document(plan.ours, plan.baseline, run.result.scenario,
                         baseline_error=plan.baseline_error, t_start_s=plan.t_start_s,
                         source_index=plan.region_index or None, notes=[str(s) for s in plan.skipped])


_STATE_LEVEL = {"WAIT_CONNECTED": 1, "WAIT_RIGID": 1, "LOCALIZED": 0, "ORIENTED": 0,
                "TRACKING": 0, "DEGRADED": 2}


def _health_statuses(run: SimRun, i: int, out: MissionOutput | None
                     ) -> list[DiagnosticStatusRecord]:
    """The health of epoch ``i`` as the runtime publishes it: one ``covis/team`` status,
    one ``covis/robot/{id}`` status per node (per-node CRLB, pose published or not)."""
    h = run.health[i]
    positions = out.localization.positions_xy if out is not None else {}
    state = str(run.states[i]).upper()
    team = DiagnosticStatusRecord(
        name="covis/team", level=_STATE_LEVEL.get(state, 1), message=state,
        hardware_id="team",
        values={"phase": run.phases[i], "state": state, "n_nodes": h.n_nodes,
                "n_edges": h.n_edges, "connected": h.connected,
                "rigid": h.infinitesimally_rigid,
                "algebraic_connectivity": f"{h.algebraic_connectivity:.6g}",
                "rigidity_eigenvalue": rigidity_eigenvalue_text(h, positions),   # "": none
                "crlb_rmse_m": "" if h.crlb_rmse_m is None else f"{h.crlb_rmse_m:.4g}"})
    statuses = [team]
    if out is None:
        return statuses
    raw = out.localization_raw
    for rid in run.team.nodes:
        has_pose = rid in (out.localization.poses or {})
        static = rid in run.team.static_nodes
        known = rid in raw.positions_xy
        level = 0 if (has_pose or (static and known)) else 1
        crlb = raw.crlb_m.get(rid)
        statuses.append(DiagnosticStatusRecord(
            name=f"covis/robot/{rid}", level=level, hardware_id=rid,
            message="pose" if has_pose else ("position" if known else "no estimate yet"),
            values={"crlb_m": "" if crlb is None else f"{crlb:.4g}",
                    "altitude_source": (str(raw.altitude[rid].source.value)
                                        if rid in raw.altitude else "")}))
    return statuses


def _tf(run: SimRun, out: MissionOutput | None) -> list[TransformRecord]:
    """``common -> {id}/base_link`` for every node with an estimate (the poses the team
    acts on; static nodes at their position), and ``world -> common`` (the simulator's
    world frame, through the origin UGV's true start pose: for viewing the truth beside
    the estimates)."""
    origin = run.team.origin
    p0, yaw0 = run.true_xyz[origin][0], float(run.true_yaw[origin][0])
    tfs = [TransformRecord("world", "common", np.array([p0[0], p0[1], 0.0]),
                           yaw_to_wxyz(yaw0))]
    if out is None:
        return tfs
    poses = out.localization.poses or {}
    for rid in run.team.nodes:
        pose = poses.get(rid)
        if pose is not None:
            tfs.append(TransformRecord("common", f"{rid}/base_link", pose.position_xyz,
                                       pose.orientation_wxyz))
        elif rid in run.team.static_nodes and rid in out.localization_raw.positions_xy:
            xy = out.localization_raw.positions_xy[rid]
            h = out.localization_raw.altitude.get(rid)
            tfs.append(TransformRecord("common", f"{rid}/base_link",
                                       np.array([xy[0], xy[1], 0.0 if h is None else h.height_m]),
                                       np.array([1.0, 0.0, 0.0, 0.0])))
    return tfs


def write_mcap(run: SimRun, path: Path, *, log: EpochLog | None = None,
               start_ns: int = SIM_START_NS) -> dict[str, int]:
    """The run as ROS 2 messages; returns the message count per topic.

    With the epoch ``log``: the raw sensor streams (``covis.report.epoch_log``), the health
    as ``diagnostic_msgs/DiagnosticArray`` on ``/team/health`` with per-robot statuses
    and ``/tf``; always: ``covis_msgs/Health`` on ``/covis/health``, true and estimated
    poses, lidar scans in the common frame, plans and clouds.  Time 0 of the run is
    written at ``start_ns`` (a fixed date, not 1970).
    """
    t = run.t_s
    outs = [item.output for item in log] if log is not None else []
    if log is not None and len(outs) != t.size:
        raise ValueError(f"the epoch log has {len(outs)} epochs, the run {t.size}")
    with McapRunWriter(path, start_ns=start_ns) as w:
        if log is not None:
            write_sensor_streams(w, log, run.team)
        for i, ti in enumerate(t):
            h = run.health[i]
            out = outs[i] if outs else None
            lam = (h.rigidity_eigenvalue if rigidity_eigenvalue_computed(
                h, out.localization.positions_xy if out is not None else {}) else math.nan)
            w.write_health(
                "/covis/health", float(ti), n_nodes=h.n_nodes, n_edges=h.n_edges,
                connected=h.connected, algebraic_connectivity=h.algebraic_connectivity,
                rigidity_eigenvalue=lam,   # NaN: not computed
                infinitesimally_rigid=h.infinitesimally_rigid, state=str(h.state),
                crlb_rmse_m=h.crlb_rmse_m, phase=run.phases[i],
            )
            w.write_diagnostics(HEALTH_TOPIC, float(ti), _health_statuses(run, i, out),
                                frame_id="common")
            w.write_tf(float(ti), _tf(run, out))
            for rid in run.true_xyz:
                if rid in run.team.static_nodes and i > 0:
                    continue
                w.write_pose(f"/{rid}/pose/true", float(ti), run.true_xyz[rid][i],
                             yaw_to_wxyz(float(run.true_yaw[rid][i])), frame_id="world")
                est = run.est_xyz[rid][i]
                if np.all(np.isfinite(est)):
                    w.write_pose(f"/{rid}/pose/estimated", float(ti), est, run.est_wxyz[rid][i],
                                 frame_id="common")
        for ts, ugv, pts in run.lidar_log:
            w.write_pointcloud(f"/{ugv}/lidar/points_common", ts, pts, frame_id="common")
        res = run.result
        t_end = float(t[-1]) if t.size else 0.0
        if res.ugv_cloud_world.shape[0]:
            w.write_pointcloud("/covis/ugv_cloud", float(res.phase_starts_s.get("blind_spots", 0.0)),
                               res.ugv_cloud_world[:: max(1, res.ugv_cloud_world.shape[0] // 200000)],
                               frame_id="common")
        if res.plan is not None:
            t0 = float(res.plan.t_start_s)
            for name, plan in (("plan", res.plan.ours), ("baseline_plan", res.plan.baseline)):
                if plan is None:
                    continue
                for m in plan.mavs:
                    s = np.asarray(m.samples, dtype=float)
                    s = s[:: max(1, len(s) // 2000)]
                    w.write_path(f"/{m.id}/{name}", t0, s[:, 0], s[:, 1:4], s[:, 4],
                                 frame_id="common")
        if res.merged_cloud.shape[0]:
            w.write_pointcloud("/covis/merged_cloud", t_end, res.merged_cloud, frame_id="common")
        return dict(w.counts)


def write_positions(out_dir: Path, log: EpochLog, *, start_ns: int = SIM_START_NS) -> None:
    """``positions.csv`` and ``rigidity.csv`` in ``covis localize``'s format: the localizer's
    own output (before the VIO-aided tracking) of every epoch, on the MCAP's clock."""
    writers = EpochWriters(out_dir)
    try:
        for item in log:
            raw = item.output.localization_raw
            t_ns = start_ns + stamp_ns(raw.t_s)          # the MCAP's stamp of the epoch
            writers.write(replace(raw, t_s=t_ns / 1e9, t_ns=t_ns))
    finally:
        writers.close()


def write_outputs(
    run: SimRun,
    metrics: DemoMetrics,
    out_dir: Path,
    *,
    on_file: Callable[[str], None] | None = None,
    resolved: dict[str, Any] | None = None,
    log: EpochLog | None = None,
    localizer: LocalizerConfig | None = None,
    start_ns: int = SIM_START_NS,
) -> dict[str, Path]:
    """Write all outputs; metrics first (small, the most important), the report last.

    ``resolved`` is the run's whole config (``DemoConfig.resolved()``); without it the
    file holds what the run itself records (scenario, team, mission).  With the epoch
    ``log`` (and the run's ``localizer`` config) also the raw sensor streams in the MCAP,
    ``positions.csv`` / ``rigidity.csv`` and ``replay.yaml``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}

    def done(name: str) -> None:
        written[name] = out_dir / name
        if on_file is not None:
            on_file(name)

    values = metrics.as_dict()
    if log is not None and len(log) == run.t_s.size:
        values = {**values, "localization_vs_crlb": _node_crlb_values(run, log)}
    write_atomic(out_dir / "metrics.json",
                 json.dumps(_clean(values), indent=2, allow_nan=False) + "\n")
    done("metrics.json")
    resolved = resolved or {
        "scenario": run.scenario.model_dump(mode="json", by_alias=True),
        "team": run.team.model_dump(mode="json"),
        "mission": run.mission_config.model_dump(mode="json"),
    }
    write_atomic(out_dir / "config.resolved.yaml", yaml.safe_dump(_clean(resolved), sort_keys=False))
    done("config.resolved.yaml")
    plan = plan_json(run)
    if plan is not None:
        write_plan_json(out_dir / "plan.json", plan)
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
    counts = write_mcap(run, out_dir / "mission.mcap", log=log, start_ns=start_ns)
    done("mission.mcap")
    if log is not None:
        write_positions(out_dir, log, start_ns=start_ns)
        done("positions.csv")
        done("rigidity.csv")
        replay = replay_config(run.team, localizer or LocalizerConfig(), set(counts),
                               antenna_m=_antennas(run))
        write_atomic(out_dir / "replay.yaml", yaml.safe_dump(replay, sort_keys=False))
        done("replay.yaml")
    write_atomic(out_dir / "report.html", render_report(run, metrics, epoch_log=log))
    done("report.html")
    return written


def _antennas(run: SimRun) -> dict[str, tuple[float, float, float]]:
    """Per robot UWB antenna offset (body frame) the operator configured, if the team has any."""
    out: dict[str, tuple[float, float, float]] = {}
    robots: list[Any] = [*run.team.ugvs, *run.team.mavs]
    for robot in robots:
        a = getattr(robot, "antenna_m", None)
        if a is not None and any(float(x) != 0.0 for x in a):
            out[str(robot.id)] = (float(a[0]), float(a[1]), float(a[2]))
    return out


def _node_crlb_values(run: SimRun, log: EpochLog) -> dict[str, Any]:
    """metrics.json ``localization_vs_crlb``: the localizer's horizontal error and its
    per-node CRLB over the same (epoch, node) samples (``covis.evaluation.node_crlb``)."""
    from covis.report.html import node_crlb_of

    cmp = node_crlb_of(run, log)
    return {
        "mav_rmse_xy_m": cmp.mav_rmse_xy_m, "mav_crlb_rms_m": cmp.mav_crlb_rms_m,
        "mav_rmse_over_crlb": cmp.mav_ratio, "mav_samples": cmp.mav_samples,
        "per_node": {n: {"rmse_xy_m": cmp.rmse_xy_m.get(n), "crlb_rms_m": cmp.crlb_rms_m.get(n),
                         "rmse_over_crlb": cmp.ratio(n), "samples": cmp.samples.get(n, 0)}
                     for n in run.team.nodes},
    }
