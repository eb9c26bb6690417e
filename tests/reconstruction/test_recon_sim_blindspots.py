"""Blind spots of a simulated Livox sweep checked against the simulator's own ray casting.

The UGV of the default scenario sweeps its lidar over -90..+90 deg of yaw; the detected
blind cells are compared with the truth: a ground cell is hidden when the segment from
the lidar to the cell centre (a few cm above the ground) crosses a box, or when it lies
outside the swept horizontal FoV.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from covis.reconstruction import (
    SensorView,
    blind_spot_mask,
    elevation_map,
    find_blind_spots,
    merge_clouds,
)
from covis.sim import default_scenario, mav_sphere, pose_matrix, segment_blocked


@pytest.fixture(scope="module")
def sweep():  # type: ignore[no-untyped-def]
    scn = default_scenario(0)
    world = scn.world()
    ugv = scn.ugvs[0].ugv()
    rng = np.random.default_rng(0)
    yaws = np.linspace(-np.pi / 2, np.pi / 2, 9)
    origin = np.array([ugv.x, ugv.y, ugv.lidar_height_m])
    clouds = []
    for k, yaw in enumerate(yaws):
        T = pose_matrix(origin, yaw)
        clouds.append((scn.lidar.scan(world, T, 0.1 * k, 16000, rng), T))
    cloud = merge_clouds(clouds)
    lo = cloud[:, :2].min(axis=0)
    hi = cloud[:, :2].max(axis=0)
    emap = elevation_map(cloud, cell_m=0.1, bounds_xy=(lo[0], lo[1], hi[0], hi[1]))
    view = SensorView(origin_xyz=origin, yaw_min_rad=yaws[0], yaw_max_rad=yaws[-1],
                      fov_h_rad=scn.lidar.fov_h_rad, fov_v_rad=scn.lidar.fov_v_rad,
                      max_range_m=scn.lidar.max_range_m)
    return world, emap, view


def test_blind_cells_are_truly_hidden_and_shadows_are_found(sweep) -> None:  # type: ignore[no-untyped-def]
    world, emap, view = sweep
    mask = blind_spot_mask(emap, [view])
    X, Y = emap.cell_centers()
    centres = np.column_stack((X.ravel(), Y.ravel(), np.full(X.size, 0.05)))
    origin = np.broadcast_to(view.origin_xyz, centres.shape)
    blocked = segment_blocked(world, origin, centres).reshape(emap.shape)
    bearing = np.arctan2(Y - view.origin_xyz[1], X - view.origin_xyz[0])
    half = view.yaw_max_rad + view.fov_h_rad / 2
    outside_sweep = np.abs(bearing) > half
    in_box = np.zeros(emap.shape, dtype=bool)
    for b in world.boxes:
        in_box |= (X >= b.min_xyz[0]) & (X <= b.max_xyz[0]) & (Y >= b.min_xyz[1]) & (
            Y <= b.max_xyz[1])
    assert mask.sum() * emap.cell_m**2 > 10.0
    # Precision: blind cells are hidden from the lidar (or inside a box footprint), up to
    # one cell along the shadow edges (range noise widens the box faces by about a cell;
    # measured: 94% exactly, >99% within one cell).
    hidden = blocked | outside_sweep | in_box
    assert np.mean(hidden[mask]) > 0.9
    assert np.mean(ndimage.binary_dilation(hidden, np.ones((3, 3)))[mask]) > 0.98
    # Recall: shadow cells in the surveyed area, away from the UGV, are found.
    dist = np.hypot(X - view.origin_xyz[0], Y - view.origin_xyz[1])
    near = dist <= view.near_blind_radius_m() + 0.5
    margin = (X > X.min() + 0.5) & (X < X.max() - 0.5) & (Y > Y.min() + 0.5) & (Y < Y.max() - 0.5)
    shadow = blocked & ~outside_sweep & ~in_box & ~near & margin
    assert shadow.sum() > 500
    assert np.mean(mask[shadow]) > 0.9


def test_neighbourhoods_lie_behind_the_boxes_and_away_from_the_ugv(sweep) -> None:  # type: ignore[no-untyped-def]
    world, emap, view = sweep
    nbs = find_blind_spots(emap, [view], min_area_m2=0.25, max_radius_m=1.0)
    assert nbs and all(nb.radius <= 1.0 for nb in nbs)
    ugv_xy = view.origin_xyz[:2]
    assert all(np.hypot(nb.x - ugv_xy[0], nb.y - ugv_xy[1]) > 2.0 for nb in nbs)
    # Every box in front of the UGV has a neighbourhood right behind it (along the ray).
    for b in world.boxes:
        c = (b.min_xyz[:2] + b.max_xyz[:2]) / 2
        u = (c - ugv_xy) / np.linalg.norm(c - ugv_xy)
        behind = c + u * (0.5 * np.linalg.norm(b.max_xyz[:2] - b.min_xyz[:2]) + 1.0)
        assert min(np.hypot(nb.x - behind[0], nb.y - behind[1]) for nb in nbs) < 1.5
    # Same input, same output (no hidden randomness).
    again = find_blind_spots(emap, [view], min_area_m2=0.25, max_radius_m=1.0)
    assert [(n.x, n.y, n.radius) for n in again] == [(n.x, n.y, n.radius) for n in nbs]


def test_hovering_mavs_in_the_scan_are_not_obstacles() -> None:
    scn = default_scenario(0)
    world = scn.world()
    rng = np.random.default_rng(1)
    origin = np.array([0.0, 0.0, 0.4])
    mavs = [np.array([3.5, 1.2, 1.0]), np.array([3.5, -1.2, 1.0])]    # take-off altitude
    spheres = [mav_sphere(p, 0.2, f"mav{i}") for i, p in enumerate(mavs)]
    yaws = np.linspace(-0.6, 0.6, 4)
    cloud = merge_clouds([(scn.lidar.scan(world, pose_matrix(origin, y), 0.1 * k, 16000, rng,
                                          spheres), pose_matrix(origin, y))
                          for k, y in enumerate(yaws)])
    on_mavs = [np.linalg.norm(cloud - p, axis=1) < 0.25 for p in mavs]
    assert all(m.sum() > 20 for m in on_mavs)          # the lidar does see both MAVs
    emap = elevation_map(cloud, cell_m=0.1, bounds_xy=(-1.0, -6.0, 12.5, 6.0))
    X, Y = emap.cell_centers()
    for p in mavs:
        near = np.hypot(X - p[0], Y - p[1]) < 0.3
        assert not np.any(emap.occupied[near])
        assert emap.floating is not None and np.any(emap.floating[near])
