"""``covis localize`` as a library call: replay, score against truth, write metrics.json
and the truth trajectories (``trajectories/NODE_true.tum``, evaluation output)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covis.errors import InputError
from covis.evaluation.localize import localize_metrics
from covis.io.atomic import write_atomic
from covis.io.localize_config import LocalizeRunConfig
from covis.io.tum import format_tum
from covis.io.uwb_replay import ReplayRun, TruthSamples, replay_bag

__all__ = ["ReplaySummary", "run_localize", "write_truth_trajectories"]


@dataclass(frozen=True, eq=False)
class ReplaySummary:
    """What a replay produced (the CLI prints it; tests read it)."""

    run: ReplayRun
    metrics: dict[str, Any]

    @property
    def out_dir(self) -> Path:
        return self.run.out_dir

    @property
    def epochs(self) -> int:
        return len(self.run.results)

    @property
    def localized_epochs(self) -> int:
        return int(self.metrics["localized_epochs"])

    @property
    def states(self) -> dict[str, int]:
        return dict(self.run.states)

    @property
    def rejected_ranges(self) -> dict[str, int]:
        return dict(self.metrics["rejected_ranges"])

    @property
    def missing_nodes(self) -> list[str]:
        return list(self.run.missing_nodes)


def write_truth_trajectories(out_dir: Path, truth: TruthSamples) -> None:
    """``trajectories/NODE_true.tum`` beside the estimates (evaluation output, for evo):
    the truth topic's position and yaw (identity orientation when it has none)."""
    for node, samples in truth.items():
        if not samples:
            continue
        t = np.array([s[0] for s in samples], dtype=np.int64) / 1e9
        xyz = np.stack([np.asarray(s[1][:3], dtype=float) for s in samples])
        yaw = np.array([math.atan2(s[1][4], s[1][3]) for s in samples])
        q = np.zeros((len(t), 4))
        ok = np.isfinite(yaw)
        q[:, 0] = np.where(ok, np.cos(0.5 * yaw), 1.0)
        q[:, 3] = np.where(ok, np.sin(0.5 * yaw), 0.0)
        write_atomic(out_dir / "trajectories" / f"{node}_true.tum", format_tum(t, xyz, q))


def run_localize(
    bag: Path, cfg: LocalizeRunConfig, out_dir: Path, *,
    progress: Callable[[float], None] | None = None, max_duration_s: float | None = None,
) -> ReplaySummary:
    """Replay ``bag`` (``covis.io.uwb_replay``), score it (``covis.evaluation.localize``),
    write ``metrics.json`` next to the streamed outputs.

    A message that stopped the replay raises ``InputError`` after metrics.json of the
    epochs so far is written.
    """
    out_dir = Path(out_dir)
    run = replay_bag(bag, cfg, out_dir, progress=progress, max_duration_s=max_duration_s)
    metrics = localize_metrics(run, lever_arm=cfg.evaluation.lever_arm == "fit")
    # a replay cut short says so: its scores cover the epochs before the error only
    metrics = {"complete": run.error is None, "error": run.error, **metrics}
    write_atomic(out_dir / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_truth_trajectories(out_dir, run.truth)
    if run.error is not None:
        t_last = run.results[-1].t_s if run.results else run.t0_s
        raise InputError(f"{run.error} (outputs up to t={t_last:.3f} written to {out_dir})")
    return ReplaySummary(run=run, metrics=metrics)
