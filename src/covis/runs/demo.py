"""The demo as a library call: simulate, run the mission, evaluate, write the outputs."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covis.errors import InputError
from covis.evaluation.demo import DemoMetrics, compute_metrics
from covis.mission import MissionOutput
from covis.mission.planner import DmtspnPlanner
from covis.report.epoch_log import EpochLog
from covis.report.outputs import write_outputs
from covis.sim.demo_config import QUICK_DRIVER, DemoConfig, demo_config
from covis.sim.mission_driver import DriverConfig, SimRun, run_mission
from covis.sim.scenario import SimScenario, scenario_by_name

__all__ = ["QUICK_DRIVER", "DemoOutcome", "check_out_dir", "parse_seed", "run_demo"]



@dataclass(frozen=True, eq=False)
class DemoOutcome:
    run: SimRun
    metrics: DemoMetrics
    files: dict[str, Path]
    timings_s: dict[str, float]


def parse_seed(text: str | int) -> int:
    """A seed is a non-negative integer (numpy's SeedSequence rejects negatives)."""
    try:
        seed = int(str(text).strip(), 10)
    except ValueError:
        raise InputError(f"seed must be a non-negative integer, got {text!r}",
                         field="--seed") from None
    if seed < 0 or seed >= 2**63:
        raise InputError(f"seed must be a non-negative integer below 2^63, got {seed}",
                         field="--seed")
    return seed


def check_out_dir(out_dir: Path) -> Path:
    """Create the output folder and prove it is writable, before any work is done."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", source=str(out_dir))
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".covis-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise InputError(f"cannot write the output folder ({exc.strerror or exc})",
                         source=str(out_dir)) from None
    return out_dir


def run_demo(
    scenario: str | SimScenario,
    *,
    seed: int,
    out_dir: Path,
    driver: DriverConfig | None = None,
    mission_overrides: dict[str, object] | None = None,
    progress: Callable[[MissionOutput], None] | None = None,
    on_file: Callable[[str], None] | None = None,
    config: DemoConfig | None = None,
) -> DemoOutcome:
    """Run the whole mission on a simulated team and write every output into ``out_dir``.

    ``config`` (e.g. a run's ``config.resolved.yaml``) replaces ``scenario``, ``seed``,
    ``driver`` and ``mission_overrides``: every setting comes from it.
    """
    t0 = time.perf_counter()
    out_dir = check_out_dir(out_dir)
    if config is None:
        scn = scenario if isinstance(scenario, SimScenario) else scenario_by_name(scenario, seed)
        config = demo_config(scn, seed=seed, driver=driver, mission_overrides=mission_overrides)
    rng = np.random.default_rng(config.seed)
    planner = DmtspnPlanner(attempts=config.planner.attempts, max_drops=config.planner.max_drops,
                            options=config.planner.options)
    log = EpochLog()   # the sensor messages and outputs, for the MCAP and positions.csv
    run = run_mission(config.scenario, rng=rng, mission_config=config.mission,
                      driver=config.driver, progress=progress, planner=planner,
                      localizer_config=config.localizer, on_epoch=log)
    t_run = time.perf_counter()
    metrics = compute_metrics(run, runtime_s=t_run - t0)
    t_eval = time.perf_counter()
    files = write_outputs(run, metrics, out_dir, on_file=on_file, resolved=config.resolved(),
                          log=log, localizer=config.localizer)
    t_write = time.perf_counter()
    timings = {"mission_s": t_run - t0, "evaluation_s": t_eval - t_run,
               "outputs_s": t_write - t_eval, "total_s": t_write - t0}
    timings.update({f"phase_{k}_s": v for k, v in run.phase_wall_s.items()
                    if math.isfinite(v)})
    return DemoOutcome(run=run, metrics=metrics, files=files, timings_s=timings)
