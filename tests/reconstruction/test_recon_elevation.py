"""Elevation map of a synthetic box scene against a brute-force per-cell computation."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from covis.errors import ReconstructionError
from covis.reconstruction import elevation_map


def _box_scene(rng: np.random.Generator) -> tuple[np.ndarray, tuple[float, ...]]:
    ground = np.column_stack((rng.uniform(-2.0, 3.0, 20000), rng.uniform(-1.0, 2.0, 20000),
                              rng.normal(0.0, 0.01, 20000)))
    ground = ground[~((ground[:, 0] >= 1.0) & (ground[:, 0] < 2.0)
                      & (ground[:, 1] >= 0.5) & (ground[:, 1] < 1.0))]
    box = rng.uniform([1.0, 0.5, 0.0], [2.0, 1.0, 0.8], size=(3000, 3))
    return np.vstack((ground, box)), (-2.0, -1.0, 3.0, 2.0)


def test_heights_counts_and_occupancy_match_brute_force() -> None:
    rng = np.random.default_rng(3)
    pts, bounds = _box_scene(rng)
    cell = 0.25
    emap = elevation_map(pts, cell_m=cell, bounds_xy=bounds, obstacle_height_m=0.3)
    assert emap.shape == (20, 12)
    per_cell: dict[tuple[int, int], list[float]] = defaultdict(list)
    for x, y, z in pts:
        per_cell[(int(np.floor((x + 2.0) / cell)), int(np.floor((y + 1.0) / cell)))].append(z)
    for ix in range(emap.shape[0]):
        for iy in range(emap.shape[1]):
            zs = per_cell.get((ix, iy), [])
            assert emap.count[ix, iy] == len(zs)
            if zs:
                assert emap.height_m[ix, iy] == pytest.approx(max(zs))
                assert emap.occupied[ix, iy] == (max(zs) > 0.3)
                assert emap.ground_observed[ix, iy] == any(abs(z) <= 0.1 for z in zs)
            else:
                assert np.isnan(emap.height_m[ix, iy])
    # The occupied cells are exactly the box footprint (x in [1, 2), y in [0.5, 1)).
    X, Y = emap.cell_centers()
    footprint = (X > 1.0) & (X < 2.0) & (Y > 0.5) & (Y < 1.0)
    np.testing.assert_array_equal(emap.occupied, footprint)
    assert np.all(emap.height_m[footprint] > 0.7)


def test_points_outside_bounds_are_ignored_and_index_lookup() -> None:
    pts = np.array([[0.05, 0.05, 0.0], [5.0, 5.0, 1.0], [-0.01, 0.5, 0.0], [0.95, 0.95, 2.0]])
    emap = elevation_map(pts, cell_m=0.1, bounds_xy=(0.0, 0.0, 1.0, 1.0))
    assert emap.shape == (10, 10)
    assert emap.count.sum() == 2
    assert emap.occupied[9, 9] and emap.height_m[9, 9] == 2.0
    ix, iy, inside = emap.cell_index(np.array([[0.05, 0.05], [1.5, 0.2]]))
    assert (ix[0], iy[0], inside[0], inside[1]) == (0, 0, True, False)


def test_floating_points_over_seen_ground_are_not_obstacles() -> None:
    rng = np.random.default_rng(9)
    ground = np.column_stack((rng.uniform(0, 2, 8000), rng.uniform(0, 2, 8000), np.zeros(8000)))
    # A hovering MAV: a 0.2 m sphere of points centred 1 m above (0.5, 0.5).
    d = rng.normal(size=(500, 3))
    mav = np.array([0.5, 0.5, 1.0]) + 0.2 * d / np.linalg.norm(d, axis=1, keepdims=True)
    # A box seen only from above (its top at 0.8 m, no ground under it) at x, y in [1.4, 1.8).
    top = np.column_stack((rng.uniform(1.4, 1.8, 800), rng.uniform(1.4, 1.8, 800),
                           np.full(800, 0.8)))
    ground = ground[~((ground[:, 0] >= 1.4) & (ground[:, 0] < 1.8) & (ground[:, 1] >= 1.4)
                      & (ground[:, 1] < 1.8))]
    pts = np.vstack((ground, mav, top))
    emap = elevation_map(pts, cell_m=0.1, bounds_xy=(0, 0, 2, 2))
    X, Y = emap.cell_centers()
    under_mav = np.hypot(X - 0.5, Y - 0.5) < 0.15
    box = (X > 1.4) & (X < 1.8) & (Y > 1.4) & (Y < 1.8)
    assert emap.floating is not None and np.all(emap.floating[under_mav])
    assert not np.any(emap.occupied[under_mav])
    np.testing.assert_array_equal(emap.occupied, box)
    assert np.all(emap.height_m[under_mav] > 1.0)             # the height is still recorded
    strict = elevation_map(pts, cell_m=0.1, bounds_xy=(0, 0, 2, 2), overhang_clearance_m=None)
    assert np.all(strict.occupied[under_mav]) and np.all(strict.occupied[box])


def test_bad_arguments_raise() -> None:
    with pytest.raises(ReconstructionError):
        elevation_map(np.zeros((3, 3)), cell_m=0.0, bounds_xy=(0, 0, 1, 1))
    with pytest.raises(ReconstructionError):
        elevation_map(np.zeros((3, 3)), cell_m=0.1, bounds_xy=(0, 0, -1, 1))
    with pytest.raises(ReconstructionError):
        elevation_map(np.zeros((3, 2)), cell_m=0.1, bounds_xy=(0, 0, 1, 1))
