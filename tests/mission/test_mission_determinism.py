"""Same seed, same mission: the simulator and the whole pipeline take explicit generators.

The run stops when the MAVs start flying the plan (once at ``stop_at_phase`` PLAN, once at
FLY: the same epoch), so it covers localization,
orientation, the UGV sweep, blind spots and the planner's input.
"""

from __future__ import annotations

import numpy as np

from covis.mission import MissionPhase
from covis.mission.planner import DmtspnPlanner
from covis.planning.scenario import PlannerOptions
from covis.runs.demo import QUICK_DRIVER
from covis.sim.mission_driver import SimRun, run_mission
from covis.sim.scenario import default_scenario

DRIVER = QUICK_DRIVER.model_copy(update={"stop_at_phase": MissionPhase.FLY})


def _run(seed: int, stop: MissionPhase = MissionPhase.FLY) -> SimRun:
    driver = DRIVER.model_copy(update={"stop_at_phase": stop})
    # A DTSPN time limit far above its round budget: on a loaded machine the default 5 s
    # can bind first, and the tour then depends on the load (PlannerOptions docs).
    planner = DmtspnPlanner(options=PlannerOptions(dtspn_time_limit_s=300.0))
    return run_mission(default_scenario(seed), rng=np.random.default_rng(seed), driver=driver,
                       planner=planner)


def _same(a: SimRun, b: SimRun) -> None:
    assert a.phases == b.phases
    for r in a.est_xyz:
        np.testing.assert_array_equal(a.est_xyz[r], b.est_xyz[r])
    np.testing.assert_array_equal(a.result.ugv_cloud_world, b.result.ugv_cloud_world)
    assert [(n.x, n.y, n.radius) for n in a.result.neighborhoods] == [
        (n.x, n.y, n.radius) for n in b.result.neighborhoods]
    # The planner gets exactly the same scenario (UGV/MAV starts, obstacles, regions)
    # and, its DTSPN solves ending on a round budget, returns the same plan.
    assert a.result.scenario_dict == b.result.scenario_dict
    assert a.result.plan is not None and b.result.plan is not None
    for pa, pb in ((a.result.plan.ours, b.result.plan.ours),
                   (a.result.plan.baseline, b.result.plan.baseline)):
        if pa is None or pb is None:
            assert pa is None and pb is None
            continue
        assert pa.makespan_s == pb.makespan_s
        for ma, mb in zip(pa.mavs, pb.mavs, strict=True):
            assert ma.visits == mb.visits
            np.testing.assert_allclose(ma.samples, mb.samples, rtol=0, atol=1e-9)


def test_same_seed_same_mission_other_seed_differs() -> None:
    # PLAN begins and ends within the epoch that enters FLY: stopping at it ends the run
    # at that same epoch (it is not skipped because the epoch's last phase is FLY)
    a, b = _run(5, MissionPhase.PLAN), _run(5)
    assert a.phases[-1] == MissionPhase.FLY.value
    _same(a, b)
    c = _run(6, MissionPhase.UGV_SCAN)  # another seed: other noise from the first epoch
    mav = a.team.mav_ids[0]
    n = min(len(a.t_s), len(c.t_s))
    assert not np.allclose(a.est_xyz[mav][:n], c.est_xyz[mav][:n], equal_nan=True)
