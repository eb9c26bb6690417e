"""Mission helpers: obstacle boxes from an elevation map, camera mount, quaternions."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from covis.mission import CameraMount, obstacles_from_map
from covis.mission.geometry import (
    T_from_pose,
    constrained_translation,
    quat_wxyz_to_R,
    yaw_from_wxyz,
    yaw_to_wxyz,
)
from covis.reconstruction import elevation_map
from covis.sim.camera import T_body_cam


def _box_points(lo: np.ndarray, hi: np.ndarray, step: float = 0.05) -> np.ndarray:
    """A solid box sampled on a grid from the ground to its top."""
    xs = np.arange(lo[0] + step / 2, hi[0], step)
    ys = np.arange(lo[1] + step / 2, hi[1], step)
    zs = np.arange(step / 2, hi[2], step)
    X, Y, Z = np.meshgrid(xs, ys, np.append(zs, hi[2]), indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])


def test_obstacles_cover_exactly_the_occupied_cells() -> None:
    # An L-shaped wall plus a box: the bounding box of the L would swallow the free
    # corner, the rectangle cover must not.
    walls = [
        (np.array([0.0, 0.0, 0.0]), np.array([4.0, 0.2, 2.0])),
        (np.array([0.0, 0.0, 0.0]), np.array([0.2, 3.0, 2.0])),
        (np.array([2.0, 1.5, 0.0]), np.array([2.6, 2.1, 1.1])),
    ]
    pts = np.concatenate([_box_points(lo, hi) for lo, hi in walls])
    ground = np.column_stack([np.random.default_rng(0).uniform(0, 4, (4000, 2)), np.zeros(4000)])
    inside = np.zeros(len(ground), dtype=bool)
    for lo, hi in walls:  # no ground return under a box
        inside |= np.all((ground[:, :2] >= lo[:2]) & (ground[:, :2] <= hi[:2]), axis=1)
    ground = ground[~inside]
    emap = elevation_map(np.concatenate([pts, ground]), cell_m=0.1, bounds_xy=(-0.5, -0.5, 4.5, 3.5))
    boxes = obstacles_from_map(emap, min_cells=1)
    covered = np.zeros(emap.shape, dtype=int)
    for b in boxes:
        i0 = round((b.min_xyz[0] - emap.origin_xy[0]) / emap.cell_m)
        i1 = round((b.max_xyz[0] - emap.origin_xy[0]) / emap.cell_m)
        j0 = round((b.min_xyz[1] - emap.origin_xy[1]) / emap.cell_m)
        j1 = round((b.max_xyz[1] - emap.origin_xy[1]) / emap.cell_m)
        covered[i0:i1, j0:j1] += 1
    assert np.array_equal(covered > 0, emap.occupied)  # no free cell covered, none missed
    assert len(boxes) <= 6
    # The free corner (1, 1) is not inside any box; the small box keeps its height.
    assert not any(b.min_xyz[0] <= 1.0 <= b.max_xyz[0] and b.min_xyz[1] <= 1.0 <= b.max_xyz[1]
                   for b in boxes)
    small = [b for b in boxes if b.min_xyz[0] >= 1.9 and b.max_xyz[0] <= 2.7]
    assert small and all(math.isclose(b.max_xyz[2], 1.1) for b in small)


def test_camera_mount_matches_the_simulated_mount() -> None:
    for pitch in (0.0, math.radians(36.0), math.radians(60.0)):
        np.testing.assert_allclose(CameraMount(pitch_down_rad=pitch).T_body_cam(),
                                   T_body_cam(pitch), atol=1e-12)
    # Pitched down: the optical axis points forward and down.
    z_cam_in_body = CameraMount().T_body_cam()[:3, 2]
    assert z_cam_in_body[0] > 0 and z_cam_in_body[2] < 0
    assert math.isclose(math.atan2(-z_cam_in_body[2], z_cam_in_body[0]), math.radians(36.0))


@settings(max_examples=50, deadline=None)
@given(st.floats(-math.pi + 1e-6, math.pi - 1e-6))
def test_yaw_quaternion_roundtrip(yaw: float) -> None:
    q = yaw_to_wxyz(yaw)
    assert math.isclose(yaw_from_wxyz(q), yaw, abs_tol=1e-9)
    R = quat_wxyz_to_R(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    T = T_from_pose(np.array([1.0, 2.0, 3.0]), q)
    np.testing.assert_allclose(T[:3, :3] @ np.array([1.0, 0, 0]),
                               [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12)


def _ground_and_wall(rng: np.random.Generator) -> np.ndarray:
    ground = np.column_stack([rng.uniform(0, 4, 3000), rng.uniform(-2, 2, 3000), np.zeros(3000)])
    wall = np.column_stack([np.full(1500, 4.0), rng.uniform(-2, 2, 1500), rng.uniform(0, 2, 1500)])
    return np.concatenate([ground, wall])


def test_constrained_translation_drops_the_sliding_direction() -> None:
    rng = np.random.default_rng(4)
    target = _ground_and_wall(rng)
    offset = np.array([0.08, 0.1, -0.05])  # source placed off by this
    source = _ground_and_wall(rng) + offset + rng.normal(0, 0.005, (4500, 3))
    proposal = -offset + np.array([0.0, 0.2, 0.0])  # a registration that also slid along y
    t = constrained_translation(source, target, proposal, max_pair_m=0.3)
    assert t is not None
    # x, z kept; y (a slide) gone (to the precision of the PCA normals of noisy points)
    np.testing.assert_allclose(t, [-0.08, 0.0, 0.05], atol=2e-3)


def test_constrained_translation_rejects_an_insignificant_correction() -> None:
    rng = np.random.default_rng(5)
    target = _ground_and_wall(rng)
    source = _ground_and_wall(rng) + rng.normal(0, 0.005, (4500, 3))  # already aligned
    assert constrained_translation(source, target, np.array([0.0, 0.3, 0.0]), max_pair_m=0.3) is None
    assert constrained_translation(source, target, np.array([0.002, 0.0, 0.0]),
                                   max_pair_m=0.3) is None


def test_blocked_pairs_by_closed_form_geometry() -> None:
    from covis.mission.geometry import ObstacleBox, blocked_pairs

    box = ObstacleBox((2.0, -0.5, 0.0), (3.0, 0.5, 0.6))
    pos = {"g": np.array([0.0, 0.0, 0.0]),        # a ground node
           "low": np.array([5.0, 0.0, 0.7]),      # behind the box, just above its top
           "high": np.array([5.0, 0.0, 3.0]),     # well above it
           "side": np.array([5.0, 2.0, 0.7])}     # beside it
    pairs = [("g", "low"), ("g", "high"), ("g", "side"), ("low", "high"), ("g", "unknown")]
    # g -> low: z = 0.7 x / 5 is 0.28..0.42 over the box's x span, below its 0.6 top.
    # g -> high: z = 3 x / 5 is 1.2 at x = 2, above it. g -> side: y = 0.4 x is
    # 0.8 > 0.5 at x = 2 (the path leaves the box's y span before reaching it).
    assert blocked_pairs(pairs, pos, (box,)).tolist() == [True, False, False, False, False]
    assert not blocked_pairs(pairs, pos, ()).any()
