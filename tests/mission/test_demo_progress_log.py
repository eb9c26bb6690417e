"""`covis demo`'s progress log and closing summary: every phase transition as the mission
enters it, the summary's runtime is metrics.json's, floats rounded, baselines labelled."""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import pytest

from covis.cli.demo import _PhaseLog, summary_lines
from covis.errors import SimulationError
from covis.evaluation.demo import DemoMetrics
from covis.mission import Mission
from covis.runs.demo import QUICK_DRIVER
from covis.sim.mission_driver import SimSource, mission_config_for, team_for
from covis.sim.scenario import scenario_by_name


def test_every_transition_is_logged_once_as_it_happens() -> None:
    scn = scenario_by_name("default", 0)
    streams = np.random.default_rng(0).spawn(5)
    src = SimSource(scn, team_for(scn), rng_uwb=streams[0], rng_vio=streams[1],
                    rng_rf=streams[2], rng_lidar=streams[3], rng_cam=streams[4],
                    driver=QUICK_DRIVER.model_copy(update={"max_time_s": 0.3}))
    mission = Mission(team_for(scn), config=mission_config_for(scn),
                      rng=np.random.default_rng(1))
    lines: list[str] = []
    handler = _PhaseLog(lines.append)
    log = logging.getLogger("covis.mission.mission")
    level = log.level
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        with pytest.raises(SimulationError):     # 0.3 s: the run ends in localize
            for epoch in src.epochs():
                src.act(mission.step(epoch))
    finally:
        log.removeHandler(handler)
        log.setLevel(level)
    shown = [re.sub(r"^t=[0-9.]+ s: phase ", "", x) for x in lines]
    assert shown == ["wait_connected -> wait_rigid", "wait_rigid -> localize"], lines


def test_the_summary_rounds_labels_and_gives_the_metrics_runtime() -> None:
    values = {"planning": {"baseline_fov_violation_fraction": 0.44912345,
                           "baseline_realized_fov_violation_fraction": 0.3812,
                           "makespan_s": 61.23456, "baseline_makespan_s": 48.98765},
              "runtime_s": 123.456}
    m = DemoMetrics(values=values, mav_error_t_s=np.zeros(0), mav_error_m={})
    lines = summary_lines(m, Path("out/demo"), ["metrics.json", "a.png"])
    assert lines[-2] == ("  baseline FoV violation fraction: plan 0.449, realized 0.381; "
                         "makespan ours 61.2 s / baseline 49.0 s")
    assert lines[-1] == "  runtime 123.5 s; wrote out/demo/ (a.png, metrics.json)"
