"""A simulated run that runs out of time names the phase it is stuck in and what that
phase waits for."""

from __future__ import annotations

import numpy as np
import pytest

from covis.errors import SimulationError
from covis.mission import Mission
from covis.runs.demo import QUICK_DRIVER
from covis.sim.mission_driver import SimSource, mission_config_for, team_for
from covis.sim.scenario import scenario_by_name


def test_out_of_time_names_what_the_phase_waits_for() -> None:
    scn = scenario_by_name("default", 0)
    streams = np.random.default_rng(0).spawn(5)
    src = SimSource(scn, team_for(scn), rng_uwb=streams[0], rng_vio=streams[1],
                    rng_rf=streams[2], rng_lidar=streams[3], rng_cam=streams[4],
                    driver=QUICK_DRIVER.model_copy(update={"max_time_s": 0.3}))
    mission = Mission(team_for(scn), config=mission_config_for(scn),
                      rng=np.random.default_rng(1))
    # 0.3 s is shorter than localize_settle_s: the run ends in localize
    with pytest.raises(SimulationError) as info:
        for epoch in src.epochs():
            src.act(mission.step(epoch))
    assert ("stuck in phase localize: it waits for the realization to hold for localize_settle_s"
            in str(info.value))
