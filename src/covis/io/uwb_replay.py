"""Replay a ROS 2 bag of UWB ranges through the collaborative localizer (``covis localize``).

Streams: ``positions.csv`` and ``rigidity.csv`` are flushed epoch by epoch, so what was
written stays valid if a later message is bad; ``metrics.json``, the TUM trajectories and
``config.resolved.yaml`` are written atomically.  Ground-truth topics are read only for the
evaluation, never passed to the estimator.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import re
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from covis.errors import CovisError, InputError, LocalizationError
from covis.graph import RangeMeasurement
from covis.io.atomic import write_atomic
from covis.io.bag import BagReader
from covis.io.tum import format_tum
from covis.localization import (
    CollaborativeLocalizer,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerConfig,
    LocalizerState,
    VioSample,
)
from covis.localization.evaluation import align_2d, error_stats, fit_lever_arm_alignment

__all__ = ["LocalizeRunConfig", "ReplaySummary", "load_run_config", "replay_bag"]

log = logging.getLogger(__name__)

RIGIDITY_HEADER = ["t", "n_nodes", "n_edges", "connected", "algebraic_connectivity",
                   "rigidity_eigenvalue", "infinitesimally_rigid", "state"]


class RangesConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="allow")
    topic_pattern: str = "/uwb/tof/n_{a}/n_{b}/distance"
    offset_m: float = 0.0
    scale: float = Field(default=1.0, gt=0)
    stamp: Literal["bag", "header"] = "bag"
    unmatched_topics: Literal["skip", "error"] = "skip"
    max_range_m: float = Field(default=100.0, gt=0)
    duplicate_window_s: float = Field(default=0.005, ge=0)

    @field_validator("topic_pattern")
    @classmethod
    def _has_ab(cls, v: str) -> str:
        if "{a}" not in v or "{b}" not in v:
            raise ValueError("must contain {a} and {b}")
        return v


class NodeConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="allow")
    truth: str | None = None        # evaluation only (PoseStamped / Odometry)
    vio: str | None = None          # the robot's own odometry (PoseStamped / Odometry)
    rangefinder: str | None = None  # downward range finder (sensor_msgs/msg/Range), MAVs
    role: Literal["ugv", "mav", "static"] = "static"
    height_m: float = 0.0


class EvaluationConfig(BaseModel):
    """Evaluation-only options (never change the estimate)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    # "fit": also report accuracy against the antenna-frame truth p + R(yaw) l with one
    # body-frame lever arm l fitted jointly with the alignments (metrics.json
    # ``antenna_frame_truth``); the headline ``rmse_m`` stays the body-origin truth.
    lever_arm: Literal["none", "fit"] = "none"


class LocalizeRunConfig(BaseModel):
    """The YAML of ``covis localize`` (extra fields allowed and kept)."""

    model_config = ConfigDict(frozen=True, extra="allow")
    ranges: RangesConfig = RangesConfig()
    nodes: dict[str, NodeConfig]
    origin: str
    axis: str
    epoch_s: float = Field(default=0.1, gt=0)
    localizer: LocalizerConfig = LocalizerConfig()
    evaluation: EvaluationConfig = EvaluationConfig()

    @field_validator("nodes", mode="before")
    @classmethod
    def _nodes(cls, v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): ({} if x is None else x) for k, x in v.items()}
        return v

    @field_validator("origin", "axis", mode="before")
    @classmethod
    def _str(cls, v: Any) -> Any:
        return str(v) if isinstance(v, int) else v


def load_run_config(path: Path) -> LocalizeRunConfig:
    """Read and validate the YAML; InputError naming the file and field on failure."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise InputError("config file not found", source=str(path)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "parse error"
        raise InputError(f"invalid YAML ({where})", source=str(path)) from None
    if not isinstance(raw, dict):
        raise InputError("expected a mapping at the top level", source=str(path))
    try:
        cfg = LocalizeRunConfig.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "(root)"
        raise InputError(f"{err['msg']} (value {err.get('input')!r})", source=str(path),
                         field=loc) from None
    for name in ("origin", "axis"):
        if getattr(cfg, name) not in cfg.nodes:
            raise InputError(f"node {getattr(cfg, name)!r} is not in nodes", source=str(path),
                             field=name)
    if cfg.origin == cfg.axis:
        raise InputError("origin and axis must differ", source=str(path), field="axis")
    return cfg


def _pattern_regex(pattern: str) -> re.Pattern[str]:
    rx = re.escape(pattern).replace(r"\{a\}", "(?P<a>[^/]+)").replace(r"\{b\}", "(?P<b>[^/]+)")
    return re.compile(f"^{rx}$")


def _stamp_ns(msg: object) -> int | None:
    h = getattr(msg, "header", None)
    st = getattr(h, "stamp", None)
    if st is None:
        return None
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _pose(msg: object) -> tuple[np.ndarray, np.ndarray] | None:
    pose = getattr(msg, "pose", None)
    if pose is not None and hasattr(pose, "pose"):
        pose = pose.pose
    pos, q = getattr(pose, "position", None), getattr(pose, "orientation", None)
    if pos is None or q is None:
        return None
    return (np.array([pos.x, pos.y, pos.z], dtype=float),
            np.array([q.w, q.x, q.y, q.z], dtype=float))


def _position(msg: object) -> np.ndarray | None:
    """Truth sample [x, y, z, cos yaw, sin yaw] (yaw NaN when there is no orientation)."""
    pose = getattr(msg, "pose", None)
    if pose is not None and hasattr(pose, "pose"):
        pose = pose.pose
    pos = getattr(pose, "position", None)
    if pos is None:
        return None
    q = getattr(pose, "orientation", None)
    yaw = math.nan
    if q is not None:
        w, x, y, z = (float(getattr(q, k, math.nan)) for k in ("w", "x", "y", "z"))
        if math.isfinite(w + x + y + z) and w * w + x * x + y * y + z * z > 1e-12:
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([pos.x, pos.y, pos.z, math.cos(yaw), math.sin(yaw)], dtype=float)


@dataclass
class ReplaySummary:
    """What a replay produced (the CLI prints it; tests read it)."""

    out_dir: Path
    epochs: int
    localized_epochs: int
    states: dict[str, int]
    rejected_ranges: dict[str, int]
    metrics: dict[str, Any]
    missing_nodes: list[str] = field(default_factory=list)
    complete: bool = True
    error: str | None = None


class _Writers:
    def __init__(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.pos_f = (out / "positions.csv").open("w", newline="")
        self.rig_f = (out / "rigidity.csv").open("w", newline="")
        self.pos = csv.writer(self.pos_f)
        self.rig = csv.writer(self.rig_f)
        self.pos.writerow(["t", "node", "x", "y"])
        self.rig.writerow(RIGIDITY_HEADER)
        self.pos_f.flush()
        self.rig_f.flush()

    def write(self, res: LocalizationResult) -> None:
        h = res.health
        self.rig.writerow([f"{res.t_s:.6f}", h.n_nodes, h.n_edges, int(h.connected),
                           f"{h.algebraic_connectivity:.6g}", f"{h.rigidity_eigenvalue:.6g}",
                           int(h.infinitesimally_rigid), h.state.value])
        for node, p in res.positions_xy.items():
            self.pos.writerow([f"{res.t_s:.6f}", node, f"{p[0]:.6f}", f"{p[1]:.6f}"])
        self.pos_f.flush()
        self.rig_f.flush()

    def close(self) -> None:
        self.pos_f.close()
        self.rig_f.close()


def replay_bag(
    bag: Path, cfg: LocalizeRunConfig, out_dir: Path, *,
    progress: Callable[[float], None] | None = None, max_duration_s: float | None = None,
) -> ReplaySummary:
    """Run the localizer over a bag, write the outputs, return the summary.

    ``progress`` is called with the fraction of the bag's time span processed;
    ``max_duration_s`` replays only the first seconds (a slice).
    """
    bag, out_dir = Path(bag), Path(out_dir)
    with BagReader(bag) as reader:
        return _replay(reader, bag, cfg, out_dir, progress, max_duration_s)


def _replay(reader: BagReader, bag: Path, cfg: LocalizeRunConfig, out_dir: Path,
            progress: Callable[[float], None] | None, max_duration_s: float | None
            ) -> ReplaySummary:
    info = reader.info
    if info.message_count == 0:
        raise InputError("the bag holds no messages", source=str(bag))
    rx = _pattern_regex(cfg.ranges.topic_pattern)
    range_topics: dict[str, tuple[str, str]] = {}
    rejected: Counter[str] = Counter()
    unmatched: list[str] = []
    for topic, typ in info.topics.items():
        m = rx.match(topic)
        if m and typ == "sensor_msgs/msg/Range":
            range_topics[topic] = (m["a"], m["b"])
        elif typ == "sensor_msgs/msg/Range" or m:
            unmatched.append(topic)
    if unmatched and cfg.ranges.unmatched_topics == "error":
        raise InputError(f"range topic {unmatched[0]!r} does not match the pattern "
                         f"{cfg.ranges.topic_pattern!r} (or is not sensor_msgs/msg/Range)",
                         source=str(bag), field="ranges.topic_pattern")
    if not range_topics:
        raise InputError(f"no sensor_msgs/msg/Range topic matches {cfg.ranges.topic_pattern!r}",
                         source=str(bag), field="ranges.topic_pattern")
    seen_nodes = {n for ab in range_topics.values() for n in ab}
    missing = [n for n in cfg.nodes if n not in seen_nodes]
    for name in ("origin", "axis"):
        if getattr(cfg, name) in missing:
            raise InputError(f"node {getattr(cfg, name)!r} never appears in a range topic",
                             source=str(bag), field=name)
    truth_topics = {n: c.truth for n, c in cfg.nodes.items() if c.truth and n not in missing}
    for n, topic in truth_topics.items():
        if topic not in info.topics:
            raise InputError(f"truth topic {topic!r} is not in the bag", source=str(bag),
                             field=f"nodes.{n}.truth")
    sensor_topics: dict[str, tuple[str, str]] = {}   # topic -> (node, "vio" | "rangefinder")
    for n, c in cfg.nodes.items():
        for kind in ("vio", "rangefinder"):
            topic = getattr(c, kind)
            if topic and n not in missing:
                if topic not in info.topics:
                    raise InputError(f"{kind} topic {topic!r} is not in the bag",
                                     source=str(bag), field=f"nodes.{n}.{kind}")
                sensor_topics[topic] = (n, kind)
    for n in missing:
        log.warning("node %s is in the config but never appears in a range topic", n)
    nodes = [n for n in cfg.nodes if n not in missing]
    loc_cfg = cfg.localizer.model_copy(update={
        "range_offset_m": cfg.localizer.range_offset_m + cfg.ranges.offset_m,
        "range_scale": cfg.localizer.range_scale * cfg.ranges.scale,
        "smoothing": cfg.localizer.smoothing.model_copy(
            update={"max_range_m": cfg.ranges.max_range_m}),
        "static_heights_m": {**{n: c.height_m for n, c in cfg.nodes.items()},
                             **cfg.localizer.static_heights_m},
    })
    localizer = CollaborativeLocalizer(
        nodes, cfg.origin, cfg.axis, config=loc_cfg,
        ugvs=[n for n in nodes if cfg.nodes[n].role == "ugv"],
        mavs=[n for n in nodes if cfg.nodes[n].role == "mav"])
    write_atomic(out_dir / "config.resolved.yaml",
                 yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
    writers = _Writers(out_dir)
    truth: dict[str, list[tuple[float, np.ndarray]]] = defaultdict(list)
    truth_by_topic = {topic: n for n, topic in truth_topics.items()}
    results: list[LocalizationResult] = []
    states: Counter[str] = Counter()
    t0 = info.start_ns * 1e-9
    span = max((info.end_ns - info.start_ns) * 1e-9, 1e-9)
    epoch_end = t0 + cfg.epoch_s
    pending: list[RangeMeasurement] = []
    vio_new: dict[str, VioSample] = {}
    rf_new: dict[str, float | None] = {}
    last_pair: dict[tuple[str, str], tuple[int, float, str]] = {}
    last_stamp: dict[str, int] = {}
    error: str | None = None

    mav_ids = [n for n in nodes if cfg.nodes[n].role == "mav" and cfg.nodes[n].rangefinder]

    def flush_epoch(t_epoch: float) -> None:
        rf = {m: rf_new.get(m) for m in mav_ids}     # None: no reading this epoch (dropout)
        res = localizer.step(LocalizationEpoch(t_s=t_epoch, ranges=tuple(pending),
                                               vio=dict(vio_new), rangefinder_m=rf))
        pending.clear()
        vio_new.clear()
        rf_new.clear()
        writers.write(res)
        states[res.state.value] += 1
        results.append(res)

    try:
        for bm in reader.messages(set(range_topics) | set(truth_by_topic) | set(sensor_topics)):
            t_bag = bm.t_ns * 1e-9
            if max_duration_s is not None and t_bag - t0 > max_duration_s:
                break
            while t_bag >= epoch_end:
                flush_epoch(epoch_end)
                epoch_end += cfg.epoch_s
                if progress is not None:
                    progress(min((epoch_end - t0) / span, 1.0))
            if bm.msg is None:
                rejected["undecodable"] += 1
                continue
            if bm.topic in truth_by_topic:
                p = _position(bm.msg)
                if p is not None and np.all(np.isfinite(p[:3])):
                    truth[truth_by_topic[bm.topic]].append((t_bag, p))
                continue
            if bm.topic in sensor_topics:
                node, kind = sensor_topics[bm.topic]
                if kind == "rangefinder":
                    h = float(getattr(bm.msg, "range", math.nan))
                    rf_new[node] = h if math.isfinite(h) and h > 0 else None
                    continue
                pose = _pose(bm.msg)
                if pose is None or not (np.all(np.isfinite(pose[0]))
                                        and np.all(np.isfinite(pose[1]))):
                    rejected["vio_invalid"] += 1
                    continue
                vio_new[node] = VioSample(t_bag, pose[0], pose[1])
                continue
            a, b = range_topics[bm.topic]
            stamp = _stamp_ns(bm.msg)
            r = float(getattr(bm.msg, "range", math.nan))
            t_meas = t_bag if cfg.ranges.stamp == "bag" or stamp is None else stamp * 1e-9
            if stamp is not None:
                if stamp < last_stamp.get(bm.topic, -1):
                    rejected["out_of_order"] += 1
                    continue
                if stamp == last_stamp.get(bm.topic):
                    rejected["duplicate"] += 1
                    continue
                last_stamp[bm.topic] = stamp
                pair = (min(a, b), max(a, b))
                prev = last_pair.get(pair)
                # the same two-way ranging result published on both n_a/n_b and n_b/n_a
                if (prev is not None and prev[2] != bm.topic and prev[1] == r
                        and abs(prev[0] - stamp) <= cfg.ranges.duplicate_window_s * 1e9):
                    rejected["duplicate"] += 1
                    continue
                last_pair[pair] = (stamp, r, bm.topic)
            if cfg.ranges.stamp == "header" and t_meas < epoch_end - cfg.epoch_s:
                rejected["out_of_order"] += 1
                continue
            pending.append(RangeMeasurement(a=a, b=b, range_m=r, t_s=t_meas))
        if pending:
            flush_epoch(epoch_end)
    except CovisError as exc:
        error = str(exc)
    finally:
        writers.close()
    summary = _finish(out_dir, cfg, results, truth, states, rejected, missing, nodes)
    summary.complete = error is None
    summary.error = error
    if error is not None:
        raise InputError(f"{error} (outputs up to t={results[-1].t_s if results else t0:.3f} "
                         f"written to {out_dir})")
    return summary


def _truth_at(samples: list[tuple[float, np.ndarray]], t: float, max_gap_s: float = 0.5
              ) -> np.ndarray | None:
    if not samples:
        return None
    ts = np.array([s[0] for s in samples])
    k = int(np.searchsorted(ts, t))
    if k == 0 or k == len(ts):
        j = 0 if k == 0 else len(ts) - 1
        return samples[j][1] if abs(ts[j] - t) <= max_gap_s else None
    t1, t2 = ts[k - 1], ts[k]
    if t2 - t1 > 2 * max_gap_s:
        return None
    w = (t - t1) / (t2 - t1) if t2 > t1 else 0.0
    return np.asarray((1 - w) * samples[k - 1][1] + w * samples[k][1])


def _finish(out_dir: Path, cfg: LocalizeRunConfig, results: list[LocalizationResult],
            truth: dict[str, list[tuple[float, np.ndarray]]], states: Counter[str],
            rejected: Counter[str], missing: list[str], nodes: list[str]) -> ReplaySummary:
    last = results[-1] if results else None
    rej = Counter(rejected)
    if last is not None:
        rej.update(last.rejected_ranges)
    # trajectories (TUM: x, y, fused height; identity orientation until poses exist)
    traj: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = defaultdict(list)
    for res in results:
        for n, p in res.positions_xy.items():
            pose = res.poses.get(n)
            if pose is not None:
                traj[n].append((res.t_s, pose.position_xyz, pose.orientation_wxyz))
            else:
                h = res.altitude[n].height_m if n in res.altitude else 0.0
                traj[n].append((res.t_s, np.array([p[0], p[1], h]), np.array([1.0, 0, 0, 0])))
    for n, rows in traj.items():
        write_atomic(out_dir / "trajectories" / f"{n}.tum",
                     format_tum(np.array([r[0] for r in rows]), np.stack([r[1] for r in rows]),
                                np.stack([r[2] for r in rows])))
    # evaluation against truth
    errs: list[float] = []
    errs_cal: list[float] = []
    crlb_cal: list[float] = []
    per_node_cal: dict[str, list[float]] = defaultdict(list)
    per_node: dict[str, list[float]] = defaultdict(list)
    crlb_sq: list[float] = []
    eval_epochs = 0
    truth_nodes = [n for n in nodes if n in truth]
    lever_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]] = []
    for res in results:
        if res.state is LocalizerState.WAIT_CONNECTED or res.state is LocalizerState.WAIT_RIGID:
            continue
        names = [n for n in res.positions_xy if n in truth]
        tp = {n: _truth_at(truth[n], res.t_s) for n in names}
        names = [n for n in names if tp[n] is not None]
        if len(names) < 3:
            continue
        est = np.stack([res.positions_xy[n] for n in names])
        tru = np.stack([np.asarray(tp[n])[:2] for n in names])
        al = align_2d(est, tru, allow_reflection=res.orientation_rad is None)
        eval_epochs += 1
        if cfg.evaluation.lever_arm == "fit":
            e_row = np.full((len(truth_nodes), 2), np.nan)
            t_row = np.full((len(truth_nodes), 2), np.nan)
            y_row = np.full(len(truth_nodes), np.nan)
            for n, pe in zip(names, est, strict=True):
                j = truth_nodes.index(n)
                tpn = np.asarray(tp[n])
                e_row[j], t_row[j] = pe, tpn[:2]
                y_row[j] = math.atan2(tpn[4], tpn[3])
            lever_rows.append((e_row, t_row, y_row, res.orientation_rad is None,
                               res.bias_calibrated))
        for n, e in zip(names, al.errors_m, strict=True):
            errs.append(float(e))
            per_node[n].append(float(e))
            if res.bias_calibrated:
                errs_cal.append(float(e))
                per_node_cal[n].append(float(e))
        cr = [res.crlb_m[n] for n in names if n in res.crlb_m]
        if len(cr) == len(names):
            crlb_sq.append(float(np.mean(np.square(cr))))
            if res.bias_calibrated:
                crlb_cal.append(crlb_sq[-1])
    metrics: dict[str, Any] = {
        "epochs": len(results),
        "evaluated_epochs": eval_epochs,
        "localized_epochs": sum(1 for r in results if r.positions_xy),
        "states": dict(states),
        "rejected_ranges": dict(sorted(rej.items())),
        "missing_nodes": missing,
        "nodes": nodes,
    }
    if errs:
        st = error_stats(np.array(errs))
        metrics.update(rmse_m=st.rmse_m, median_m=st.median_m, p90_m=st.p90_m)
        metrics["per_node_rmse_m"] = {n: float(np.sqrt(np.mean(np.square(v))))
                                      for n, v in sorted(per_node.items())}
    if errs_cal:   # the epochs after the range-bias self-calibration
        metrics["after_bias_calibration"] = {
            "epochs": len(crlb_cal) or None,
            "rmse_m": error_stats(np.array(errs_cal)).rmse_m,
            "per_node_rmse_m": {n: float(np.sqrt(np.mean(np.square(v))))
                                for n, v in sorted(per_node_cal.items())},
            "crlb_rmse_m": float(np.sqrt(np.mean(crlb_cal))) if crlb_cal else None,
        }
    if crlb_sq:
        metrics["crlb_rmse_m"] = float(np.sqrt(np.mean(crlb_sq)))
        if errs:
            metrics["rmse_over_crlb"] = metrics["rmse_m"] / metrics["crlb_rmse_m"]
    if lever_rows:
        metrics["antenna_frame_truth"] = _antenna_frame_block(lever_rows, truth_nodes,
                                                              crlb_sq, crlb_cal)
    if last is not None:
        metrics["sigma_measured_m"] = last.sigma_measured_m
        metrics["range_bias_common_m"] = last.range_bias_common_m
        metrics["range_bias_per_node_m"] = dict(last.range_bias_per_node_m)
        metrics["bias_calibrated"] = last.bias_calibrated
    write_atomic(out_dir / "metrics.json", json.dumps(_finite(metrics), indent=2) + "\n")
    return ReplaySummary(out_dir, len(results), metrics["localized_epochs"], dict(states),
                         dict(rej), metrics, missing)


def _antenna_frame_block(rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]],
                         truth_nodes: list[str], crlb_sq: list[float], crlb_cal: list[float]
                         ) -> dict[str, Any]:
    """metrics.json ``antenna_frame_truth``: evaluation against p + R(yaw) l, l fitted.

    Evaluation only (the estimate is not touched); the headline ``rmse_m`` stays the
    body-origin truth.  l is fitted over all evaluated epochs; the after-calibration
    numbers use the same l.
    """
    try:
        ev = fit_lever_arm_alignment(
            np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]),
            np.stack([r[2] for r in rows]), truth_nodes,
            allow_reflection=np.array([r[3] for r in rows]))
    except LocalizationError as exc:   # e.g. all yaws equal: l is not observable
        log.warning("antenna_frame_truth: %s", exc)
        return {"error": str(exc)}
    crlb = float(np.sqrt(np.mean(crlb_sq))) if crlb_sq else None
    block: dict[str, Any] = {
        "note": "evaluation only: truth = mocap origin + R(yaw) lever_arm_m, one body-frame "
                "lever arm fitted jointly with the per-epoch rigid alignments; never fed to "
                "the estimator; the headline rmse_m uses the body-origin truth",
        "lever_arm_m": [float(v) for v in ev.lever_arm_m],
        "rmse_m": ev.rmse_m,
        "per_node_rmse_m": ev.per_node_rmse_m,
        "crlb_rmse_m": crlb,
        "rmse_over_crlb": ev.rmse_m / crlb if crlb else None,
        "heldout_rmse_m": ev.heldout_rmse_m,
        "heldout_lever_arm_m": {n: [float(v) for v in l_m]
                                for n, l_m in ev.heldout_lever_arm_m.items()},
    }
    cal = np.array([r[4] for r in rows])
    if np.any(cal):
        e = ev.errors_m[cal]
        c_cal = float(np.sqrt(np.mean(crlb_cal))) if crlb_cal else None
        r_cal = float(np.sqrt(np.nanmean(e**2)))
        block["after_bias_calibration"] = {
            "rmse_m": r_cal,
            "per_node_rmse_m": {n: float(np.sqrt(np.nanmean(e[:, j] ** 2)))
                                for j, n in enumerate(truth_nodes)
                                if np.any(np.isfinite(e[:, j]))},
            "crlb_rmse_m": c_cal,
            "rmse_over_crlb": r_cal / c_cal if c_cal else None,
        }
    return block


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj
