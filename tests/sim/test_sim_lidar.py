"""Livox Horizon model: FoV, range limits, closed-form geometry, pattern coverage."""

from __future__ import annotations

import numpy as np
import pytest

from covis.sim import Box, LivoxHorizon, Sphere, World, fov_mask, pose_matrix

LIDAR = LivoxHorizon()


def _wall_world(x: float) -> World:
    return World(boxes=(Box(np.array([x, -100.0, -1.0]), np.array([x + 1.0, 100.0, 100.0])),))


def test_points_inside_fov_and_range() -> None:
    rng = np.random.default_rng(0)
    world = World(boxes=(Box(np.array([6.0, -2.0, 0.0]), np.array([7.0, 2.0, 1.5])),),
                  room_half_size_m=(20.0, 20.0))
    T = pose_matrix(np.array([0.0, 0.0, 0.4]), 0.3)
    pts = LIDAR.scan(world, T, 0.0, 20000, rng)
    assert len(pts) > 15000
    r = np.linalg.norm(pts, axis=1)
    assert np.all(fov_mask(pts, LIDAR.fov_h_rad + 1e-9, LIDAR.fov_v_rad + 1e-9))
    assert np.all(r <= LIDAR.max_range_m) and np.all(r >= LIDAR.min_range_m - 5 * LIDAR.range_sigma_m)


def test_max_range_drops_far_returns() -> None:
    short = LivoxHorizon(max_range_m=4.0)
    pts = short.scan(_wall_world(5.0), pose_matrix(np.array([0, 0, 50.0]), 0.0), 0.0, 5000,
                     np.random.default_rng(0))
    assert len(pts) == 0


def test_wall_and_ground_closed_form_noise_free() -> None:
    """Sensor at height h facing a wall at x = D: each point is on the wall or the ground."""
    h, D = 0.4, 5.0
    res = LIDAR.scan_full(_wall_world(D), pose_matrix(np.array([0.0, 0.0, h]), 0.0), 0.0, 20000,
                          np.random.default_rng(0), noise=False)
    p = res.points_xyz
    on_wall = np.abs(p[:, 0] - D) < 1e-9
    on_ground = np.abs(p[:, 2] + h) < 1e-9
    assert np.all(on_wall | on_ground) and on_wall.any() and on_ground.any()
    # closed form per beam: the wall is at D / (cos el cos az), the ground at h / sin(-el)
    el = np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))
    az = np.arctan2(p[:, 1], p[:, 0])
    r = np.linalg.norm(p, axis=1)
    r_wall = D / (np.cos(el) * np.cos(az))
    with np.errstate(divide="ignore"):
        r_ground = np.where(el < 0, h / np.sin(-el), np.inf)
    np.testing.assert_allclose(r, np.minimum(r_wall, r_ground), rtol=1e-9)
    assert np.all(on_ground[r_ground < r_wall - 1e-6]) and np.all(on_wall[r_wall < r_ground - 1e-6])


def test_range_noise_std_two_cm() -> None:
    world = _wall_world(10.0)
    T = pose_matrix(np.array([0.0, 0.0, 40.0]), 0.0)  # high up: every beam hits the wall
    rng = np.random.default_rng(5)
    res = LIDAR.scan_full(world, T, 0.0, 40000, rng)
    p = res.points_xyz
    true_r = np.linalg.norm(p, axis=1) * 10.0 / p[:, 0]  # same direction, on the wall
    err = np.linalg.norm(p, axis=1) - true_r
    assert abs(err.mean()) < 0.001
    assert err.std() == pytest.approx(0.02, rel=0.05)


def test_world_frame_transform_puts_ground_points_at_z0() -> None:
    world = World(boxes=())
    T = pose_matrix(np.array([2.0, -1.0, 0.4]), 1.2)
    pts = LIDAR.scan_full(world, T, 3.0, 5000, np.random.default_rng(0), noise=False).points_xyz
    pw = pts @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(pw[:, 2], 0.0, atol=1e-9)
    # ground hits lie in the forward half-plane of the yawed sensor
    fwd = np.array([np.cos(1.2), np.sin(1.2)])
    assert np.all((pw[:, :2] - T[:2, 3]) @ fwd > 0)


def _cells(lidar: LivoxHorizon, t_s: float, n: int, grid: tuple[int, int]) -> set[int]:
    _, d = lidar.beam_directions(t_s, n)
    u = np.arctan2(d[:, 1], d[:, 0]) / (lidar.fov_h_rad / 2)
    v = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])) / (lidar.fov_v_rad / 2)
    i = np.clip(((u + 1) / 2 * grid[0]).astype(int), 0, grid[0] - 1)
    j = np.clip(((v + 1) / 2 * grid[1]).astype(int), 0, grid[1] - 1)
    return set((i * grid[1] + j).tolist())


def _reachable(grid: tuple[int, int]) -> set[int]:
    gi, gj = np.meshgrid((np.arange(grid[0]) + 0.5) / grid[0] * 2 - 1,
                         (np.arange(grid[1]) + 0.5) / grid[1] * 2 - 1, indexing="ij")
    return set(np.flatnonzero((np.hypot(gi, gj) < 0.95).ravel()).tolist())


def test_pattern_non_repetitive_yet_covering() -> None:
    # coarse 1 x 1 deg cells: one sparse frame leaves gaps, a few frames fill the FoV
    coarse = (80, 25)
    reach = _reachable(coarse)
    union: set[int] = set()
    sizes = []
    for k in range(5):
        union |= _cells(LIDAR, 0.1 * k, 2400, coarse)
        sizes.append(len(union & reach) / len(reach))
    assert sizes[0] < 0.85 and sizes[-1] > 0.97
    # fine 0.25 deg cells: every new frame still lands a good share of beams on new cells
    fine = (320, 100)
    union = set()
    for k in range(10):
        cells = _cells(LIDAR, 0.1 * k, 2400, fine)
        new = cells - union
        assert len(new) > 0.3 * len(cells)
        union |= cells
    # the beam directions of two frames are never the same
    _, d0 = LIDAR.beam_directions(0.0, 2400)
    _, d1 = LIDAR.beam_directions(0.1, 2400)
    assert np.max(np.abs(d0 - d1)) > 0.1


def test_beams_span_the_full_fov() -> None:
    _, d = LIDAR.beam_directions(0.0, 24000)
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    el = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    assert np.all(np.abs(az) <= 81.7 / 2 + 1e-9) and np.all(np.abs(el) <= 25.1 / 2 + 1e-9)
    assert az.max() > 40.0 and az.min() < -40.0 and el.max() > 12.0 and el.min() < -12.0


def test_sphere_labels_visible_and_shadowed() -> None:
    box = Box(np.array([4.0, -1.0, 0.0]), np.array([4.5, 1.0, 2.0]))
    world = World(boxes=(box,))
    spheres = [Sphere(np.array([3.0, -2.0, 0.5]), 0.2, "seen"),
               Sphere(np.array([6.0, 0.0, 0.5]), 0.2, "hidden")]
    res = LIDAR.scan_full(world, pose_matrix(np.array([0, 0, 0.4]), 0.0), 0.0, 24000,
                          np.random.default_rng(0), spheres)
    assert res.visible_spheres == ("seen",)
    pts = res.points_xyz[res.sphere_index == 0]
    assert len(pts) >= 3
    d = np.linalg.norm(pts - (spheres[0].center_xyz - [0, 0, 0.4]), axis=1)
    assert np.all(np.abs(d - 0.2) < 0.1)  # on the sphere surface up to range noise
