"""Lock-step on simulation time: the robot nodes replay the in-process simulator's noise.

Independent truth: ``covis.sim.mission_driver.SimSource`` (the in-process simulator the
demo runs) on the same scenario and seed; the replayed draws must equal its epochs
exactly (same streams, same order), including lidar scans and depth frames."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from covis.mission import SensorRequest
from covis.runtime.convert import range_msg
from covis.runtime.lockstep import ALIVE, SharedSensors, SimState, step_fields, step_msg
from covis.runtime.nodes import team_mission
from covis.runtime.source import EpochAssembler, SourceConfig, TeamLayout
from covis.sim.mission_driver import DriverConfig, SimSource, team_for
from covis.sim.scenario import scenario_by_name


def _states(src: SimSource) -> dict[str, SimState]:
    out = {}
    for rid in src.all_ids:
        if rid in src.robots.static_xyz:
            out[rid] = SimState(np.asarray(src.robots.static_xyz[rid], dtype=float), 0.0)
        else:
            p, yaw = src.robots.pose(rid)
            out[rid] = SimState(np.asarray(p, dtype=float), float(yaw))
    return out


def test_shared_sensors_replay_the_in_process_simulator_exactly() -> None:
    seed = 3
    scn = scenario_by_name("default", seed)
    team = team_for(scn)
    r = np.random.default_rng(seed).spawn(6)
    # small sensors keep the test quick (the replay is exact for any driver settings)
    driver = DriverConfig(lidar_points=1500, depth_width=40, depth_height=24, depth_rate_hz=5.0)
    src = SimSource(scn, team, rng_uwb=r[0], rng_vio=r[1], rng_rf=r[2], rng_lidar=r[3],
                    rng_cam=r[4], driver=driver)
    mission = team_mission(scn, seed)
    # one replica per sensor kind, as the robot processes hold them
    replicas = {k: SharedSensors(scn, driver, seed, {k}) for k in SharedSensors.KINDS}
    request = SensorRequest()
    n_lidar = n_depth = 0
    gen = src.epochs()
    for k in range(12):
        epoch = next(gen)
        t = epoch.t_s
        states = _states(src)
        draws = {kind: rep.draw(t, states, t_ns=epoch.stamp_ns, lidar=request.lidar,
                                depth=request.depth)
                 for kind, rep in replicas.items()}
        loc = epoch.localization
        got = draws["uwb"].ranges
        assert [(m.a, m.b, m.range_m) for m in got] == [(m.a, m.b, m.range_m) for m in loc.ranges]
        assert set(draws["vio"].vio) == set(loc.vio)
        for rid, (p, q) in draws["vio"].vio.items():
            np.testing.assert_array_equal(p, loc.vio[rid].position_xyz)
            np.testing.assert_array_equal(q, loc.vio[rid].orientation_wxyz)
        assert dict(draws["rangefinder"].rangefinder_m) == dict(loc.rangefinder_m)
        assert len(draws["lidar"].lidar_body) == len(loc.lidar)
        for scan in loc.lidar:
            np.testing.assert_array_equal(draws["lidar"].lidar_body[scan.ugv], scan.points_xyz)
            n_lidar += 1
        assert len(draws["depth"].depth_m) == len(epoch.depth)
        for frame in epoch.depth:
            np.testing.assert_array_equal(draws["depth"].depth_m[frame.mav], frame.depth_m)
            n_depth += 1
        out = mission.step(epoch)
        # ask for both heavy sensors from the second epoch on, so both streams are checked
        request = SensorRequest(lidar=k >= 1, depth=k >= 1)
        src.act(replace(out, request=request))
    assert n_lidar >= 10 and n_depth >= 2 * len(scn.mavs)


def test_lockstep_assembler_waits_for_every_marker_then_orders_the_epoch() -> None:
    layout = TeamLayout({"u": "ugv", "a": "anchor", "b": "anchor"})
    asm = EpochAssembler(layout, SourceConfig(stamps="sim", wait_s=0.5, start_wait_s=5.0))
    t0, wall = 0, 1_000_000_000
    # the first epoch waits for everyone
    asm.add("/uwb/tof/n_b/n_u/distance", range_msg("b", "u", 2.0, t0), wall)
    asm.add_marker("b", t0, 1, wall)
    asm.add_marker("a", t0, 1, wall)
    assert asm.ready(wall + 10**9) is None            # "a" announced a range not yet here
    asm.add("/uwb/tof/n_a/n_u/distance", range_msg("a", "u", 1.0, t0), wall)
    assert asm.ready(wall + 10**9) is None            # "u" has not sent its marker
    asm.add_marker("u", t0, 0, wall)
    assert asm.ready(wall + 10**9) == t0
    ep = asm.flush(t0)
    # team order (u, a, b), each pair's ends in that order: (u, a) before (u, b)
    assert [(m.a, m.b, m.range_m) for m in ep.localization.ranges] == [
        ("u", "a", 1.0), ("u", "b", 2.0)]
    assert ep.t_ns == t0 and ep.t_s == 0.0
    # a robot that stops (killed) is waited for once, then not any more
    t1, w1 = 100_000_000, wall + 200_000_000
    asm.add_marker("u", t1, 0, w1)
    asm.add_marker("a", t1, 0, w1)
    assert asm.ready(w1) is None                      # "b" was heard 0.2 s ago: waited for
    assert asm.ready(w1 + 600_000_000) == t1          # ... for wait_s
    asm.flush(t1)
    assert asm.absent == {"b"}
    t2, w2 = 200_000_000, wall + 10**9
    asm.add_marker("u", t2, 0, w2)
    asm.add_marker("a", t2, 0, w2)
    assert asm.ready(w2) == t2                        # "b" silent for > wait_s: not waited
    asm.flush(t2)
    # a busy robot's beacons keep it waited for, however long its step takes
    t3, w3 = 300_000_000, wall + 2 * 10**9
    asm.add_marker("b", t1, ALIVE, w3)
    asm.add_marker("u", t3, 0, w3)
    asm.add_marker("a", t3, 0, w3)
    assert asm.ready(w3 + 300_000_000) is None
    asm.add_marker("b", t1, ALIVE, w3 + 5 * 10**9)
    assert asm.ready(w3 + 5 * 10**9) is None
    asm.add_marker("b", t3, 0, w3 + 5 * 10**9)
    assert asm.ready(w3 + 5 * 10**9) == t3
    asm.flush(t3)
    assert asm.absent == set()


def test_step_marker_round_trip_and_garbage() -> None:
    assert step_fields(step_msg("mav0", 1_500_000_000, 7)) == ("mav0", 1_500_000_000, 7)
    assert step_fields(step_msg("mav0", 0, ALIVE)) == ("mav0", 0, ALIVE)
    assert step_fields(object()) is None


def test_a_robot_that_joined_after_a_tick_is_not_waited_for_at_that_tick() -> None:
    """A team node that joined before a robot: the robot's first marker is for a later
    tick, so the earlier tick (where it has none) completes without it, and the later one
    waits for it as usual."""
    layout = TeamLayout({"u": "ugv", "m": "mav"})
    asm = EpochAssembler(layout, SourceConfig(stamps="sim", wait_s=3.0, start_wait_s=15.0))
    t0, t1, wall = 500_000_000, 600_000_000, 10**9
    asm.add_marker("u", t0, 0, wall)
    assert asm.ready(wall + 10**9) is None            # first epoch: waits for "m"
    asm.add_marker("m", t1, 0, wall + 2 * 10**9)       # "m" (re)started at t1
    asm.add_marker("u", t1, 0, wall + 2 * 10**9)
    assert asm.ready(wall + 2 * 10**9) == t0           # t0: "m" skipped it
    asm.flush(t0)
    assert asm.absent == {"m"}
    assert asm.ready(wall + 2 * 10**9) == t1
    asm.flush(t1)
    assert asm.absent == set()
    # without a later marker the robot is still waited for (nothing changes there)
    t2 = 700_000_000
    asm.add_marker("u", t2, 0, wall + 3 * 10**9)
    assert asm.ready(wall + 3 * 10**9) is None
