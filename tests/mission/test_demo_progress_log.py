"""`covis demo`'s progress log and closing summary: every phase transition as the mission
enters it, the summary's runtime is metrics.json's, floats rounded, baselines labelled."""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
from _mission_scan import run_out_of_time

from covis.cli.demo import _PhaseLog, summary_lines
from covis.evaluation.demo import DemoMetrics


def test_every_transition_is_logged_once_as_it_happens() -> None:
    lines: list[str] = []
    handler = _PhaseLog(lines.append)
    log = logging.getLogger("covis.mission.mission")
    level = log.level
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        run_out_of_time(0.3)                     # 0.3 s: the run ends in localize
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
