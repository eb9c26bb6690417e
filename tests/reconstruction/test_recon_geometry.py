"""Geometry: back-projection against a closed-form plane, transforms, voxel downsampling."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from covis.errors import ReconstructionError
from covis.reconstruction import (
    backproject_depth,
    invert_transform,
    make_transform,
    transform_error,
    transform_points,
    voxel_downsample,
)

FX, FY, CX, CY = 400.0, 380.0, 159.5, 119.5


def _plane_depth(n: np.ndarray, d: float, h: int = 240, w: int = 320) -> np.ndarray:
    """Depth image of the plane n.p = d: along pixel ray r, z = d / (n . r)."""
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack(((u - CX) / FX, (v - CY) / FY, np.ones_like(u, dtype=float)), axis=-1)
    return d / (rays @ n)


def test_backprojection_recovers_a_tilted_plane() -> None:
    n = np.array([0.2, -0.3, 1.0])
    n /= np.linalg.norm(n)
    depth = _plane_depth(n, 2.0)
    pts = backproject_depth(depth, FX, FY, CX, CY)
    assert pts.shape == (depth.size, 3)
    np.testing.assert_allclose(pts @ n, 2.0, atol=1e-12)
    # Each point re-projects onto its own pixel (row-major order).
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    np.testing.assert_allclose(FX * pts[:, 0] / pts[:, 2] + CX, u.ravel(), atol=1e-9)
    np.testing.assert_allclose(FY * pts[:, 1] / pts[:, 2] + CY, v.ravel(), atol=1e-9)


def test_backprojection_principal_point_and_invalid_pixels() -> None:
    depth = np.zeros((5, 7))
    depth[2, 3] = 1.5        # principal point pixel (cx=3, cy=2)
    depth[0, 0] = np.nan
    depth[4, 6] = 9.0        # beyond max_depth_m
    depth[1, 1] = 2.0        # x = (1-3)*2/10, y = (1-2)*2/10
    pts = backproject_depth(depth, 10.0, 10.0, 3.0, 2.0, max_depth_m=5.0)
    np.testing.assert_allclose(pts, [[-0.4, -0.2, 2.0], [0.0, 0.0, 1.5]])
    assert backproject_depth(depth, 10.0, 10.0, 3.0, 2.0, stride=2).shape == (1, 3)  # (4, 6)
    with pytest.raises(ReconstructionError):
        backproject_depth(depth, -1.0, 10.0, 3.0, 2.0)
    with pytest.raises(ReconstructionError):
        backproject_depth(np.zeros((2, 2, 2)), 1.0, 1.0, 0.0, 0.0)


def test_transform_roundtrip_and_inverse() -> None:
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(500, 3))
    for _ in range(5):
        T = make_transform(Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3))
        moved = transform_points(T, pts)
        homog = (T @ np.column_stack((pts, np.ones(len(pts)))).T).T[:, :3]
        np.testing.assert_allclose(moved, homog, atol=1e-12)
        np.testing.assert_allclose(transform_points(invert_transform(T), moved), pts, atol=1e-12)
        np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)
        # Distances are preserved by a rigid motion.
        np.testing.assert_allclose(np.linalg.norm(moved[1:] - moved[:-1], axis=1),
                                   np.linalg.norm(pts[1:] - pts[:-1], axis=1), atol=1e-12)


def test_transform_error_closed_form() -> None:
    R = Rotation.from_euler("z", 7.0, degrees=True).as_matrix()
    rot, trans = transform_error(make_transform(R, [0.3, 0.4, 0.0]), np.eye(4))
    assert rot == pytest.approx(np.deg2rad(7.0), abs=1e-12)
    assert trans == pytest.approx(0.5, abs=1e-12)


def test_voxel_downsample_matches_brute_force_centroids() -> None:
    rng = np.random.default_rng(2)
    pts = rng.uniform(-1.0, 1.0, size=(5000, 3))
    voxel = 0.3
    groups: dict[tuple[int, ...], list[np.ndarray]] = defaultdict(list)
    for p in pts:
        groups[tuple(int(k) for k in np.floor(p / voxel))].append(p)
    out = voxel_downsample(pts, voxel)
    assert out.shape == (len(groups), 3)
    # One point per occupied voxel, inside that voxel, equal to the centroid.
    keys = [tuple(int(k) for k in np.floor(q / voxel)) for q in out]
    assert sorted(keys) == sorted(groups)
    for key, q in zip(keys, out, strict=True):
        np.testing.assert_allclose(q, np.mean(groups[key], axis=0), atol=1e-12)


def test_voxel_downsample_negative_coordinates_use_floor() -> None:
    pts = np.array([[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0], [-0.07, 0.01, 0.02]])
    out = voxel_downsample(pts, 0.1)
    np.testing.assert_allclose(out, [[-0.06, 0.005, 0.01], [0.05, 0.0, 0.0]], atol=1e-12)
    assert voxel_downsample(np.zeros((0, 3)), 0.1).shape == (0, 3)
    with pytest.raises(ReconstructionError):
        voxel_downsample(pts, 0.0)


def _voxel_unique_reference(pts: np.ndarray, voxel: float) -> np.ndarray:
    """The sort-based implementation: np.unique rows, sums by bincount, in input order."""
    keys = np.floor(pts / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.column_stack([np.bincount(inverse, weights=pts[:, a]) for a in range(3)])
    return sums / counts[:, None]


@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_voxel_downsample_equals_sort_based_reference_bit_for_bit(layout: str) -> None:
    # dense: the bounding grid is small (table path); sparse: two far clusters (sort path)
    rng = np.random.default_rng(4)
    pts = rng.uniform([-2, -1, 0], [3, 2, 1], size=(60_000, 3))
    if layout == "sparse":
        pts[::2] += np.array([400.0, -250.0, 30.0])
    out = voxel_downsample(pts, 0.05)
    ref = _voxel_unique_reference(pts, 0.05)
    np.testing.assert_array_equal(out, ref)   # same voxels, same order, same sums
