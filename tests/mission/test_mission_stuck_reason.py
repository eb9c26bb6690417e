"""A simulated run that runs out of time names the phase it is stuck in and what that
phase waits for."""

from __future__ import annotations

from _mission_scan import run_out_of_time


def test_out_of_time_names_what_the_phase_waits_for() -> None:
    # 0.3 s is shorter than localize_settle_s: the run ends in localize
    error = run_out_of_time(0.3)
    assert ("stuck in phase localize: it waits for the realization to hold for localize_settle_s"
            in str(error))
