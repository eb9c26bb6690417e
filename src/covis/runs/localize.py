"""``covis localize`` as a library call: replay, score against truth, write metrics.json."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covis.errors import InputError
from covis.evaluation.localize import localize_metrics
from covis.io.atomic import write_atomic
from covis.io.localize_config import LocalizeRunConfig
from covis.io.uwb_replay import ReplayRun, replay_bag

__all__ = ["ReplaySummary", "run_localize"]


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
    write_atomic(out_dir / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    if run.error is not None:
        t_last = run.results[-1].t_s if run.results else run.t0_s
        raise InputError(f"{run.error} (outputs up to t={t_last:.3f} written to {out_dir})")
    return ReplaySummary(run=run, metrics=metrics)
