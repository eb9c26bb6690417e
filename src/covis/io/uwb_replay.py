"""Replay a ROS 2 bag of UWB ranges through the collaborative localizer (``covis localize``).

Reads the range, VIO and range-finder topics the config names and feeds them epoch by
epoch to :class:`CollaborativeLocalizer`; streams ``positions.csv`` / ``rigidity.csv``
and writes the TUM trajectories and ``config.resolved.yaml``.  Ground-truth topics are
read and returned beside the estimates (``ReplayRun.truth``) for the evaluation
(``covis.evaluation.localize``), never passed to the estimator.
"""

from __future__ import annotations

import logging
import math
import re
from collections import Counter, defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from covis.errors import CovisError, InputError
from covis.graph import RangeMeasurement
from covis.io.atomic import write_atomic
from covis.io.bag import BagReader
from covis.io.localize_config import LocalizeRunConfig
from covis.io.localize_outputs import EpochWriters, write_trajectories
from covis.localization import (
    CollaborativeLocalizer,
    LocalizationEpoch,
    LocalizationResult,
    VioSample,
)

__all__ = ["ReplayRun", "TruthSamples", "replay_bag"]

log = logging.getLogger(__name__)

TruthSamples = Mapping[str, list[tuple[float, np.ndarray]]]
"""node -> [(t_s, [x, y, z, cos yaw, sin yaw])] in bag-time order (yaw NaN if unknown)."""


@dataclass(frozen=True, eq=False)
class ReplayRun:
    """What a replay produced: the estimates, and the truth read beside them.

    ``error`` is set (and ``complete`` False) when a message stopped the replay; the
    results and the streamed files up to that point stay valid.
    """

    out_dir: Path
    results: tuple[LocalizationResult, ...]
    truth: TruthSamples
    states: dict[str, int]
    rejected_ranges: dict[str, int]   # rejected before the localizer (decoding, order, copies)
    missing_nodes: list[str]
    nodes: list[str]
    t0_s: float
    error: str | None = None

    @property
    def complete(self) -> bool:
        return self.error is None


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


def replay_bag(
    bag: Path, cfg: LocalizeRunConfig, out_dir: Path, *,
    progress: Callable[[float], None] | None = None, max_duration_s: float | None = None,
) -> ReplayRun:
    """Run the localizer over a bag, write the estimate outputs, return the run.

    ``progress`` is called with the fraction of the bag's time span processed;
    ``max_duration_s`` replays only the first seconds (a slice).  A bad message ends the
    replay with ``ReplayRun.error`` set (the outputs so far stay valid).
    """
    bag, out_dir = Path(bag), Path(out_dir)
    with BagReader(bag) as reader:
        return _replay(reader, bag, cfg, out_dir, progress, max_duration_s)


def _replay(reader: BagReader, bag: Path, cfg: LocalizeRunConfig, out_dir: Path,
            progress: Callable[[float], None] | None, max_duration_s: float | None
            ) -> ReplayRun:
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
    writers = EpochWriters(out_dir)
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
    write_trajectories(out_dir, results)
    return ReplayRun(out_dir=out_dir, results=tuple(results), truth=dict(truth),
                     states=dict(states), rejected_ranges=dict(rejected), missing_nodes=missing,
                     nodes=nodes, t0_s=t0, error=error)
