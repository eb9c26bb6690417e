"""Replay a ROS 2 bag of UWB ranges through the collaborative localizer (``covis localize``).

Reads the range, VIO and range-finder topics the config names and feeds them epoch by
epoch to :class:`CollaborativeLocalizer`; streams ``positions.csv`` / ``rigidity.csv``
and writes the TUM trajectories and ``config.resolved.yaml``.  Ground-truth topics are
read and returned beside the estimates (``ReplayRun.truth``) for the evaluation
(``covis.evaluation.localize``), never passed to the estimator.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from covis.errors import CovisError
from covis.graph import RangeMeasurement
from covis.io.atomic import write_atomic
from covis.io.bag import BagReader
from covis.io.localize_config import LocalizeRunConfig, range_survey, vio_yaw_offsets_rad
from covis.io.localize_outputs import EpochWriters, clear_trajectories, write_trajectories
from covis.io.recording import RecordingSource
from covis.localization import CollaborativeLocalizer, LocalizationResult
from covis.localization.range_survey import RangeSurvey
from covis.localization.tracker import TrackerNode
from covis.localization.tracker_localizer import TrackerLocalizer
from covis.localization.types import Localizer
from covis.mission import Mission, TeamMav, TeamSpec, TeamUgv, drive
from covis.stamps import stamp_ns

__all__ = ["ReplayRun", "TruthSamples", "build_localizer", "read_ranges", "replay_bag",
           "team_from_config"]

log = logging.getLogger(__name__)

TruthSamples = Mapping[str, list[tuple[int, np.ndarray]]]   # node -> [(t_ns, sample)]
"""node -> [(t_s, [x, y, z, cos yaw, sin yaw])] in bag-time order (yaw NaN if unknown)."""


def build_localizer(cfg: LocalizeRunConfig, nodes: list[str], team: TeamSpec) -> Localizer:
    """The localizer a config selects: the range tracker when ``localizer.tracker`` is set
    (anchors from ``nodes.<id>.position``, antenna offsets from ``antenna_m``), else the
    collaborative localizer (Algorithm 1), in the config's node order.  Surveyed VIO-frame
    yaws (``nodes.<id>.vio_yaw_offset``) reach either: the tracker's heading source, the
    collaborative localizer's ``vio_yaw_offsets_rad``."""
    yaw_offsets = {n: v for n, v in vio_yaw_offsets_rad(cfg).items() if n in nodes}
    full = range_survey(cfg)   # the declared offsets of the nodes that appear
    survey = RangeSurvey({n: v for n, v in full.node_offsets_m.items() if n in nodes},
                         {p: v for p, v in full.pair_offsets_m.items()
                          if p[0] in nodes and p[1] in nodes},
                         full.node_sigma_m, full.pair_sigma_m)
    yaw_sigmas = {n: s.sigma_rad for n in yaw_offsets
                  if (s := cfg.nodes[n].vio_yaw_offset) is not None}
    if cfg.localizer.tracker is not None:
        tnodes = [TrackerNode(n, cfg.nodes[n].position, cfg.nodes[n].position_sigma_m,
                              cfg.nodes[n].height_m, cfg.nodes[n].antenna_m) for n in nodes]
        return TrackerLocalizer(
            tnodes, cfg.localizer.tracker,
            heading_yaw_offsets_rad=yaw_offsets,
            heading_sigmas_rad=yaw_sigmas,
            range_offset_m=cfg.localizer.range_offset_m + cfg.ranges.offset_m,
            range_scale=cfg.localizer.range_scale * cfg.ranges.scale,
            max_range_m=cfg.ranges.max_range_m, survey=survey)
    bias = cfg.localizer.bias
    per_node = dict(bias.per_node_m)
    for n, v in survey.node_offsets_m.items():
        per_node[n] = per_node.get(n, 0.0) + v
    per_pair = dict(bias.per_pair_m)   # (the biases add up per pair, whatever the key order)
    for (a, b), v in survey.pair_offsets_m.items():
        per_pair[f"{a}-{b}"] = per_pair.get(f"{a}-{b}", 0.0) + v
    loc_cfg = cfg.localizer.model_copy(update={
        "range_offset_m": cfg.localizer.range_offset_m + cfg.ranges.offset_m,
        "range_scale": cfg.localizer.range_scale * cfg.ranges.scale,
        "bias": bias.model_copy(update={"per_node_m": per_node, "per_pair_m": per_pair}),
        "smoothing": cfg.localizer.smoothing.model_copy(
            update={"max_range_m": cfg.ranges.max_range_m}),
        "static_heights_m": {**{n: c.height_m for n, c in cfg.nodes.items()},
                             **cfg.localizer.static_heights_m},
    })
    return CollaborativeLocalizer(nodes, cfg.origin, cfg.axis, config=loc_cfg,
                                  ugvs=team.ugv_ids, mavs=team.mav_ids,
                                  vio_yaw_offsets_rad=yaw_offsets)


def team_from_config(cfg: LocalizeRunConfig, nodes: list[str]) -> TeamSpec:
    """The operator-side team of a localize config: roles ugv, mav, static/anchor."""
    roles = {n: cfg.nodes[n].role for n in nodes}
    return TeamSpec(ugvs=tuple(TeamUgv(id=n) for n in nodes if roles[n] == "ugv"),
                    mavs=tuple(TeamMav(id=n) for n in nodes if roles[n] == "mav"),
                    static_nodes=tuple(n for n in nodes if roles[n] in ("static", "anchor")),
                    origin=cfg.origin, axis=cfg.axis)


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
    source = RecordingSource(reader, cfg, source=str(bag), max_duration_s=max_duration_s,
                             progress=progress)
    nodes = source.nodes
    team = team_from_config(cfg, nodes)
    localizer = build_localizer(cfg, nodes, team)
    # Algorithm 1 only; the generator is the planner's, unused in this mode
    mission = Mission(team, config=cfg.mission, rng=np.random.default_rng(0),
                      localizer=localizer)
    write_atomic(out_dir / "config.resolved.yaml",
                 yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
    clear_trajectories(out_dir)
    writers = EpochWriters(out_dir)
    results: list[LocalizationResult] = []
    states: Counter[str] = Counter()
    error: str | None = None
    try:
        for out in drive(mission, source):
            res = out.localization_raw   # the localizer's own estimates, as before
            writers.write(res)
            states[res.state.value] += 1
            results.append(res)
    except CovisError as exc:
        error = str(exc)
    finally:
        writers.close()
    write_trajectories(out_dir, results)
    return ReplayRun(out_dir=out_dir, results=tuple(results), truth=dict(source.truth),
                     states=dict(states), rejected_ranges=dict(source.rejected),
                     missing_nodes=source.missing_nodes, nodes=nodes, t0_s=source.t0_s,
                     error=error)


def read_ranges(bag: Path, cfg: LocalizeRunConfig, *, max_duration_s: float | None = None
                ) -> tuple[list[tuple[int, str, str, float]], TruthSamples]:
    """Every range the replay would hand the localizer, ``(t_ns, a, b, raw range_m)``, and
    the truth read beside them (no localizer runs): the input of a calibration survey."""
    bag = Path(bag)
    with BagReader(bag) as reader:
        source = RecordingSource(reader, cfg, source=str(bag), max_duration_s=max_duration_s)
        rows = [(stamp_ns(m.t_ns, m.t_s), m.a, m.b, float(m.range_m))
                for ep in source.epochs() for m in ep.localization.ranges
                if isinstance(m, RangeMeasurement)]
        return rows, dict(source.truth)
