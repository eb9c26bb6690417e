"""Obstacle filling, the one FoV test and gated refinement against closed-form truth."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from covis.errors import ReconstructionError
from covis.reconstruction import (
    SensorView,
    elevation_map,
    fill_small_obstacles,
    fov_mask,
    points_in_fov,
    refine,
)

CELL = 0.1


def _ground(bounds: tuple[float, float, float, float],
            keep: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    xs = np.arange(bounds[0] + 0.025, bounds[2], 0.05)
    ys = np.arange(bounds[1] + 0.025, bounds[3], 0.05)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    g = np.column_stack((X.ravel(), Y.ravel(), np.zeros(X.size)))
    return np.asarray(g[keep(g)])


def test_open_box_outline_is_closed_to_its_footprint() -> None:
    # A 1 x 1 m box at x in [2, 3], y in [-0.5, 0.5], seen from the -x side: its front
    # face and the two side faces are occupied, its back and inside never seen (and
    # the ground behind it neither, up to x = 4).
    bounds = (-1.0, -2.0, 5.0, 2.0)
    hidden = lambda g: ~((g[:, 0] > 2.0) & (g[:, 0] < 4.0) & (np.abs(g[:, 1]) < 0.5))  # noqa: E731
    ground = _ground(bounds, hidden)
    h = np.linspace(0.05, 0.8, 10)
    t = np.arange(2.0, 3.0, 0.02)
    faces = np.vstack([np.column_stack((np.full(h.size, 2.01), np.full(h.size, y), h))
                       for y in np.arange(-0.49, 0.5, 0.02)]
                      + [np.column_stack((np.full(h.size, x), np.full(h.size, s * 0.49), h))
                         for x in t for s in (-1, 1)])
    emap = elevation_map(np.vstack((ground, faces)), cell_m=CELL, bounds_xy=bounds)
    foot, height = fill_small_obstacles(emap, max_extent_m=1.5)
    X, Y = emap.cell_centers()
    box = (X > 2.0) & (X < 3.0) & (np.abs(Y) < 0.5)
    assert not np.all(emap.occupied[box])         # the outline alone is open
    assert np.all(foot[box])                       # closed to the true footprint
    assert np.all(height[box] == pytest.approx(0.8))
    assert not np.any(foot & ~box & ~emap.occupied)   # nothing beyond the box
    # too small a limit: the box is not closed
    small, _ = fill_small_obstacles(emap, max_extent_m=0.5)
    assert np.array_equal(small, emap.occupied)
    with pytest.raises(ReconstructionError):
        fill_small_obstacles(emap, max_extent_m=0.0)


def test_observed_ground_inside_an_l_shaped_obstacle_stays_free() -> None:
    # An L-shaped wall (two 1.5 m legs) with the ground inside the L observed.
    bounds = (-1.0, -1.0, 3.0, 3.0)
    ground = _ground(bounds, lambda g: np.ones(len(g), dtype=bool))
    h = np.linspace(0.05, 1.0, 10)
    leg = np.arange(0.0, 1.5, 0.02)
    wall = np.vstack([np.column_stack((leg, np.full(leg.size, 0.01), np.full(leg.size, z)))
                      for z in h] + [np.column_stack((np.full(leg.size, 0.01), leg,
                                                      np.full(leg.size, z))) for z in h])
    emap = elevation_map(np.vstack((ground, wall)), cell_m=CELL, bounds_xy=bounds)
    foot, _ = fill_small_obstacles(emap, max_extent_m=2.0)
    X, Y = emap.cell_centers()
    inner = (X > 0.3) & (X < 1.4) & (Y > 0.3) & (Y < 1.4)     # observed ground, no wall
    assert np.all(emap.ground_observed[inner])
    assert not np.any(foot[inner])
    assert np.array_equal(foot, emap.occupied)


def test_points_in_fov_closed_form() -> None:
    fov_h, fov_v = math.radians(80.0), math.radians(25.0)
    az = np.radians([0.0, 39.9, 40.1, -39.9, 0.0, 0.0, 179.0])
    el = np.radians([0.0, 0.0, 0.0, 12.4, 12.6, -12.4, 0.0])
    p = np.column_stack((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el))) * 3.0
    assert points_in_fov(p, fov_h, fov_v).tolist() == [True, True, False, True, False, True,
                                                        False]
    assert not points_in_fov(np.zeros(3), fov_h, fov_v)[0]
    assert points_in_fov(np.array([-1.0, 0.0, 0.0]), 2 * math.pi, fov_v)[0]


def test_swept_fov_mask_is_the_union_of_the_sweep() -> None:
    # The swept mask equals the union of the FoV masks of densely sampled headings
    # (up to cells within one sampling step of the sector edge).
    emap = elevation_map(np.zeros((1, 3)), cell_m=CELL, bounds_xy=(-6.0, -6.0, 6.0, 6.0))
    origin = np.array([0.3, -0.2, 0.6])
    view = SensorView(origin_xyz=origin, yaw_min_rad=-0.4, yaw_max_rad=1.1,
                      fov_h_rad=math.radians(81.7), fov_v_rad=math.radians(25.1),
                      max_range_m=5.0)
    X, Y = emap.cell_centers()
    union = np.zeros(emap.shape, dtype=bool)
    for yaw in np.linspace(-0.4, 1.1, 3001):
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = X - origin[0], Y - origin[1]
        p = np.column_stack(((c * dx + s * dy).ravel(), (c * dy - s * dx).ravel(),
                             np.full(dx.size, -origin[2])))
        union |= points_in_fov(p, view.fov_h_rad, view.fov_v_rad).reshape(emap.shape)
    union &= np.hypot(np.hypot(X - origin[0], Y - origin[1]), origin[2]) <= 5.0
    got = fov_mask(emap, view)
    assert np.sum(got != union) <= 2
    assert np.all(union <= got)


def _plane_pair(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A room corner (floor, two walls, a box) as target; a shifted copy as source."""
    k = 3000
    parts = [np.column_stack((rng.uniform(0, 4, k), rng.uniform(0, 4, k), np.zeros(k))),
             np.column_stack((np.zeros(k), rng.uniform(0, 4, k), rng.uniform(0, 2, k))),
             np.column_stack((rng.uniform(0, 4, k), np.zeros(k), rng.uniform(0, 2, k)))]
    target = np.vstack(parts)
    source = np.vstack([p + rng.normal(0, 0.002, p.shape) for p in parts])
    return target, source


def test_refine_gates_and_translation_only() -> None:
    rng = np.random.default_rng(4)
    target, source = _plane_pair(rng)
    shift = np.array([0.06, -0.04, 0.03])
    moved = source + shift
    full = refine(moved, target, method="icp", max_correspondence_m=0.3)
    assert full.accepted
    np.testing.assert_allclose(full.T_target_source[:3, 3], -shift, atol=0.01)
    only_t = refine(moved, target, method="icp", max_correspondence_m=0.3,
                    translation_only=True, max_correction_m=0.2, max_correction_rad=0.05)
    assert only_t.accepted
    assert np.array_equal(only_t.T_target_source[:3, :3], np.eye(3))
    np.testing.assert_allclose(only_t.T_target_source[:3, 3], -shift, atol=0.01)
    # a correction beyond the bound is refused: the initial transform is kept
    capped = refine(moved, target, method="icp", max_correspondence_m=0.3, max_correction_m=0.05)
    assert not capped.accepted and "max_correction_m" in capped.reason
    assert np.array_equal(capped.T_target_source, np.eye(4))
    # no correction needed: the constrained translation is not significant
    still = refine(source, target, method="icp", max_correspondence_m=0.3, translation_only=True)
    assert not still.accepted
