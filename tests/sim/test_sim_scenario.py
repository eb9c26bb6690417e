"""Scenarios, robots and determinism by seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from covis.errors import InputError, SimulationError
from covis.sim import (
    MavState,
    MavTrajectory,
    SimScenario,
    Ugv,
    concat_samples,
    default_scenario,
    fov_mask,
    hover_samples,
    large_scenario,
    load_scenario,
    mav_sphere,
    scenario_by_name,
    segment_blocked,
    step_yaw,
    takeoff_samples,
)


def _in_fov_of(ugv: Ugv, p_world: np.ndarray, fov_h: float, fov_v: float) -> bool:
    T = ugv.T_world_lidar
    p_s = (p_world - T[:3, 3]) @ T[:3, :3]
    return bool(fov_mask(p_s[None], fov_h, fov_v)[0])


def test_default_scenario_layout() -> None:
    sc = default_scenario(0)
    assert (len(sc.ugvs), len(sc.mavs), len(sc.static_nodes)) == (1, 2, 2)
    ugv = sc.ugvs[0].ugv()
    assert (ugv.x, ugv.y, ugv.yaw_rad, ugv.lidar_height_m) == (0.0, 0.0, 0.0, 0.4)
    world = sc.world()
    assert len(world.boxes) >= 2 and len(world.walls) == 4
    for m in sc.mavs:  # hovering at take-off height, each MAV is in the lidar FoV and in LoS
        p = np.array([m.x, m.y, m.hover_height_m])
        assert _in_fov_of(ugv, p, sc.lidar.fov_h_rad, sc.lidar.fov_v_rad)
        assert not segment_blocked(world, ugv.T_world_lidar[:3, 3][None], p[None])[0]
    # all robots and nodes start in free space inside the room
    pos = np.array(list(sc.initial_positions_xyz().values())) + np.array([0, 0, 0.05])
    assert np.all(world.in_free_space(pos, clearance_m=0.3)) and np.all(world.inside_room(pos))
    # the stack casts a shadow: the ground right behind it is hidden from the lidar
    stack = world.boxes[0]
    behind = np.array([[stack.max_xyz[0] + 0.5, stack.center_xyz[1], 0.0]])
    assert segment_blocked(world, ugv.T_world_lidar[:3, 3][None], behind)[0]
    # a lidar scan actually sees both hovering MAVs
    spheres = [mav_sphere(np.array([m.x, m.y, m.hover_height_m]), m.body_radius_m, m.id)
               for m in sc.mavs]
    res = sc.lidar.scan_full(world, ugv.T_world_lidar, 0.0, None, np.random.default_rng(0), spheres)
    assert set(res.visible_spheres) == {"mav0", "mav1"}
    # The planning claim's layout: every box reaches the lidar height (its shadow reaches the
    # wall), and the shadows lie over far more bearing than the lidar's horizontal FoV.
    assert all(b.max_xyz[2] >= ugv.lidar_height_m for b in world.boxes)
    bearings = np.array([np.arctan2(b.center_xyz[1] - ugv.y, b.center_xyz[0] - ugv.x)
                         for b in world.boxes])
    assert float(np.ptp(bearings)) > 2.0 * sc.lidar.fov_h_rad
    for b in world.boxes:   # the ground just behind each box (away from the UGV) is hidden
        d = b.center_xyz[:2] - np.array([ugv.x, ugv.y])
        far = b.center_xyz[:2] + d / np.linalg.norm(d) * (0.5 * float(np.max(b.max_xyz[:2] - b.min_xyz[:2])) + 0.3)
        assert segment_blocked(world, ugv.T_world_lidar[:3, 3][None],
                               np.array([[far[0], far[1], 0.0]]))[0]


def test_large_scenario_scales() -> None:
    sc = large_scenario(0)
    assert len(sc.ugvs) == 3 and len(sc.mavs) == 12 and len(sc.node_ids) == len(set(sc.node_ids))
    world = sc.world()
    assert len(world.boxes) >= 9
    pos = np.array(list(sc.initial_positions_xyz().values())) + np.array([0, 0, 0.05])
    assert np.all(world.in_free_space(pos, clearance_m=0.3)) and np.all(world.inside_room(pos))
    ugvs = [u.ugv() for u in sc.ugvs]
    for k, m in enumerate(sc.mavs):  # 4 MAVs start in front of each UGV, inside its FoV
        u = ugvs[k // 4]
        p = np.array([m.x, m.y, m.hover_height_m])
        assert _in_fov_of(u, p, sc.lidar.fov_h_rad, sc.lidar.fov_v_rad)


def test_same_seed_same_run_different_seed_different() -> None:
    def run(seed: int) -> list[np.ndarray]:
        sc = default_scenario(seed)
        world = sc.world()
        rng = np.random.default_rng(seed)
        ugv = sc.ugvs[0].ugv()
        cloud = sc.lidar.scan(world, ugv.T_world_lidar, 0.0, 3000, rng)
        track = sc.vio.start(0.0, sc.mavs[0].start_xyz, 0.0, rng)
        vio = track.update(1.0, sc.mavs[0].start_xyz + np.array([1.0, 0, 1.0]), 0.1, rng).position_xyz
        r = sc.uwb.measure(world, sc.initial_positions_xyz(), 0.0, rng)
        ranges = np.array([m.range_m for m in r])
        cam = sc.camera.model_copy(update={"width": 64, "height": 48})
        hover = MavState(0.0, np.array([3.5, 1.2, 1.0]), 0.0, np.zeros(3))
        depth = cam.capture(world, hover.T_world_cam(), rng)
        rf = np.array([sc.rangefinder.measure_many(world, np.array([[3.0, 0, 1.0]] * 50), rng)])
        boxes = np.array([b.min_xyz for b in world.boxes])
        return [cloud, vio, ranges, depth, rf, boxes]

    a, b, c = run(3), run(3), run(4)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    for x, z in zip(a, c, strict=True):
        assert x.shape != z.shape or not np.array_equal(x, z, equal_nan=True)


def test_large_scenario_boxes_follow_the_seed() -> None:
    def mins(seed: int) -> np.ndarray:
        return np.array([b.min_xyz for b in large_scenario(seed).world().boxes])

    np.testing.assert_array_equal(mins(5), mins(5))
    a, b = mins(5), mins(6)
    assert a.shape != b.shape or not np.array_equal(a, b)


def test_world_heights_and_free_space() -> None:
    sc = default_scenario(1)
    world = sc.world()
    stack = world.boxes[1]  # the top box of the stack
    c = stack.center_xyz
    assert world.height_at(c[None, :2])[0] == pytest.approx(stack.max_xyz[2])
    assert world.height_at(np.array([[0.0, 0.0]]))[0] == 0.0
    assert not world.in_free_space(c[None])[0]
    assert world.in_free_space(np.array([[0.0, 0.0, 1.0]]))[0]
    assert not world.inside_room(np.array([[100.0, 0.0, 0.0]]))[0]


def test_mav_trajectory_linear_interpolation_and_hold() -> None:
    samples = np.array([[0.0, 0, 0, 1, 3.0], [2.0, 2, 4, 1, -3.0], [4.0, 2, 4, 3, -3.0]])
    traj = MavTrajectory(samples)
    s = traj.state_at(1.0)
    np.testing.assert_allclose(s.position_xyz, [1, 2, 1])
    np.testing.assert_allclose(s.velocity_xyz, [1, 2, 0])
    # yaw interpolates across +-pi along the short way: 3.0 -> -3.0 passes through pi
    assert abs(abs(s.yaw_rad) - np.pi) < 0.3
    np.testing.assert_allclose(traj.state_at(-1.0).position_xyz, [0, 0, 1])
    np.testing.assert_allclose(traj.state_at(10.0).position_xyz, [2, 4, 3])
    with pytest.raises(SimulationError):
        MavTrajectory(samples[::-1])


def test_takeoff_and_hover_samples() -> None:
    up = takeoff_samples([1.0, 2.0, 0.0], 0.5, 1.2, 10.0, climb_speed_mps=0.4, hover_s=1.0)
    assert up[1, 0] == pytest.approx(10.0 + 1.2 / 0.4)
    plan = concat_samples(up, hover_samples(up[-1, 1:4], 0.5, up[-1, 0], up[-1, 0] + 5.0))
    traj = MavTrajectory(plan)
    assert traj.state_at(11.5).position_xyz[2] == pytest.approx(0.6)
    assert traj.state_at(traj.end_s).position_xyz[2] == pytest.approx(1.2)


def test_ugv_yaw_rate_limit() -> None:
    yaw = 0.0
    for _ in range(10):
        new = step_yaw(yaw, np.pi / 2, 0.1, 0.8)
        assert abs(new - yaw) <= 0.08 + 1e-12
        yaw = new
    assert yaw == pytest.approx(0.8)
    assert step_yaw(3.1, -3.1, 0.2, 0.8) == pytest.approx(-3.1)  # across the wrap, 0.083 rad
    assert step_yaw(3.1, -3.1, 0.1, 0.8) == pytest.approx(3.18 - 2 * np.pi)  # rate-limited
    u = Ugv("u", 0.0, 0.0, 0.0).turned_toward(-1.0, 0.5)
    assert u.yaw_rad == pytest.approx(-0.4)


def test_scenario_yaml_overrides_and_errors(tmp_path: Path) -> None:
    good = tmp_path / "s.yaml"
    good.write_text("base: default\nseed: 2\nuwb: {sigma_m: 0.2}\n")
    sc = load_scenario(good)
    assert sc.uwb.sigma_m == 0.2 and sc.uwb.packet_loss == 0.05 and sc.seed == 2
    assert len(sc.boxes) == len(default_scenario(2).boxes)
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: default\nuwb: {sigma_m: -1}\n")
    with pytest.raises(InputError, match=r"uwb\.sigma_m"):
        load_scenario(bad)
    with pytest.raises(InputError, match="unknown scenario"):
        scenario_by_name("nope")
    with pytest.raises(ValueError, match="duplicate"):
        SimScenario(ugvs=(default_scenario().ugvs[0],) * 2)
