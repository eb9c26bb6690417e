"""The default scene's mission run through its UGV scan on the simulator, with every epoch
the source yielded kept (shared by the record/replay and the stamps-origin tests)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from covis.mission import Mission, MissionEpoch, MissionOutput, MissionPhase, TeamSpec
from covis.sim.mission_driver import SimSource


class Recorded:
    """Wraps a source and keeps every epoch it yields."""

    def __init__(self, inner: SimSource) -> None:
        self.inner = inner
        self.epochs_seen: list[MissionEpoch] = []

    def epochs(self) -> Iterator[MissionEpoch]:
        for e in self.inner.epochs():
            self.epochs_seen.append(e)
            yield e

    def act(self, output: MissionOutput) -> None:
        self.inner.act(output)


def default_scan_run(seed: int = 0) -> tuple[TeamSpec, Callable[[], Mission], Recorded]:
    """The team, a factory of fresh missions (same seed each time) and the recorded
    simulator source of the default scene, quick sensors, stopping at UGV_SCAN."""
    from covis.runs.demo import QUICK_DRIVER
    from covis.sim.mission_driver import mission_config_for, team_for
    from covis.sim.scenario import scenario_by_name

    scn = scenario_by_name("default", seed)
    team, mcfg = team_for(scn), mission_config_for(scn)
    driver = QUICK_DRIVER.model_copy(update={"stop_at_phase": MissionPhase.UGV_SCAN})

    def fresh_mission() -> Mission:
        *_, rng = np.random.default_rng(seed).spawn(6)
        return Mission(team, config=mcfg, rng=rng)

    streams = np.random.default_rng(seed).spawn(6)[:5]
    live = Recorded(SimSource(scn, team, rng_uwb=streams[0], rng_vio=streams[1],
                              rng_rf=streams[2], rng_lidar=streams[3], rng_cam=streams[4],
                              driver=driver))
    return team, fresh_mission, live


def run_out_of_time(max_time_s: float) -> BaseException:
    """Runs the default scene (seed 0, quick sensors) with a simulated-time limit shorter
    than its mission needs and returns the error the simulator raises at the limit."""
    from covis.errors import SimulationError
    from covis.runs.demo import QUICK_DRIVER
    from covis.sim.mission_driver import mission_config_for, team_for
    from covis.sim.scenario import scenario_by_name

    scn = scenario_by_name("default", 0)
    streams = np.random.default_rng(0).spawn(5)
    src = SimSource(scn, team_for(scn), rng_uwb=streams[0], rng_vio=streams[1],
                    rng_rf=streams[2], rng_lidar=streams[3], rng_cam=streams[4],
                    driver=QUICK_DRIVER.model_copy(update={"max_time_s": max_time_s}))
    mission = Mission(team_for(scn), config=mission_config_for(scn),
                      rng=np.random.default_rng(1))
    try:
        for epoch in src.epochs():
            src.act(mission.step(epoch))
    except SimulationError as exc:
        return exc
    raise AssertionError(f"the mission finished within {max_time_s} s of simulated time")
