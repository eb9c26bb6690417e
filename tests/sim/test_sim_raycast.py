"""Ray casting and line of sight against closed forms and brute-force marching."""

from __future__ import annotations

import numpy as np
import pytest

from covis.errors import SimulationError
from covis.sim import (
    HIT_BOX,
    HIT_GROUND,
    HIT_NONE,
    HIT_SPHERE,
    Box,
    Sphere,
    World,
    raycast,
    raycast_hits,
    segment_blocked,
)


def _box(lo, hi) -> Box:
    return Box(np.array(lo, dtype=float), np.array(hi, dtype=float))


def _interior_depth(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """max over t in [0, 1] of how deep a + t (b - a) lies inside the box (< 0: outside).

    Independent of the slab test: the depth min_k min(p_k - lo_k, hi_k - p_k) is a concave
    piecewise-linear function of t, so its maximum is at an end or where two of its six
    lines cross; every candidate is evaluated.
    """
    d = b - a
    c = np.concatenate([a - lo, hi - a])          # lines c_m + s_m t
    s = np.concatenate([d, -d])
    ts = [0.0, 1.0]
    for m in range(6):
        for n in range(m + 1, 6):
            if s[m] != s[n]:
                t = (c[n] - c[m]) / (s[m] - s[n])
                if 0.0 <= t <= 1.0:
                    ts.append(t)
    tt = np.array(ts)
    return float(np.max(np.min(c[None, :] + tt[:, None] * s[None, :], axis=1)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_ray_hits_known_box_face_at_known_distance() -> None:
    world = World(boxes=(_box([2, -1, 0], [3, 1, 1]),))
    rng = np.random.default_rng(1)
    origin = np.array([0.0, 0.2, 0.5])
    # points on the front face x = 2: the distance is |p - o| exactly
    face = np.column_stack([np.full(500, 2.0), rng.uniform(-0.99, 0.99, 500),
                            rng.uniform(0.01, 0.99, 500)])
    dirs = _unit(face - origin)
    hits = raycast_hits(world, np.broadcast_to(origin, dirs.shape), dirs, 50.0)
    np.testing.assert_allclose(hits.distance_m, np.linalg.norm(face - origin, axis=1), atol=1e-12)
    assert np.all(hits.kind == HIT_BOX) and np.all(hits.index == 0)
    assert raycast(world, origin[None], np.array([[1.0, 0.0, 0.0]]), 50.0)[0] == pytest.approx(2.0)


def test_ground_plane_at_h_over_sin_angle() -> None:
    world = World(boxes=())
    h = 0.4
    angles = np.deg2rad(np.linspace(1.0, 89.0, 50))
    yaw = np.linspace(-3, 3, 50)
    dirs = np.column_stack([np.cos(angles) * np.cos(yaw), np.cos(angles) * np.sin(yaw), -np.sin(angles)])
    hits = raycast_hits(world, np.broadcast_to([1.0, 2.0, h], dirs.shape), dirs, 100.0)
    np.testing.assert_allclose(hits.distance_m, h / np.sin(angles), rtol=1e-12)
    assert np.all(hits.kind == HIT_GROUND)
    # upward and horizontal rays never reach the ground; far hits are cut by max range
    up = raycast(world, np.array([[0, 0, h], [0, 0, h]]), np.array([[0, 0, 1.0], [1.0, 0, 0]]), 100.0)
    assert np.all(np.isinf(up))
    far = raycast(world, np.array([[0, 0, h]]), _unit(np.array([[1.0, 0, -0.001]])), 100.0)
    assert np.isinf(far[0])  # the ground is 400 m away


def test_ray_from_inside_a_box_hits_at_zero_and_face_start_outward_misses() -> None:
    world = World(boxes=(_box([0, 0, 0], [1, 1, 1]),))
    d = raycast(world, np.array([[0.5, 0.5, 0.5]]), np.array([[1.0, 0, 0]]), 10.0)
    assert d[0] == 0.0
    # starting on the top face: pointing up misses the box, pointing down hits at 0
    o = np.array([[0.5, 0.5, 1.0], [0.5, 0.5, 1.0]])
    hits = raycast_hits(world, o, np.array([[0, 0, 1.0], [0, 0, -1.0]]), 10.0)
    assert hits.kind[0] == HIT_NONE and np.isinf(hits.distance_m[0])
    assert hits.kind[1] == HIT_BOX and hits.distance_m[1] == 0.0


def test_sphere_distance_closed_form_and_nearest_wins() -> None:
    world = World(boxes=(_box([5, -1, 0], [6, 1, 2]),))
    spheres = [Sphere(np.array([3.0, 0.0, 1.0]), 0.25, "a"), Sphere(np.array([8.0, 0, 1.0]), 0.5, "b")]
    o = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    d = np.array([[1.0, 0, 0], _unit(np.array([3.0, 0.5, 0.0]))])
    hits = raycast_hits(world, o, d, 50.0, spheres)
    assert hits.distance_m[0] == pytest.approx(3.0 - 0.25)
    assert hits.kind[0] == HIT_SPHERE and hits.index[0] == 0
    # the second ray misses sphere a: its closest approach is > 0.25 m
    perp = np.linalg.norm(np.cross(d[1], spheres[0].center_xyz - o[1]))
    assert perp > 0.25
    assert hits.kind[1] == HIT_BOX and hits.distance_m[1] == pytest.approx(5.0 / d[1, 0])


def _march_first_hit(world: World, o: np.ndarray, d: np.ndarray, step: float, rmax: float) -> np.ndarray:
    """Independent truth: walk along each ray and report the first sample inside a box."""
    t = np.arange(0.0, rmax, step)
    out = np.full(len(o), np.inf)
    for i in range(len(o)):
        p = o[i] + t[:, None] * d[i]
        inside = p[:, 2] <= world.ground_z
        for b in world.solid_boxes:
            inside |= np.all((p >= b.min_xyz) & (p <= b.max_xyz), axis=1)
        k = np.flatnonzero(inside)
        if len(k):
            out[i] = t[k[0]]
    return out


def test_raycast_matches_brute_force_marching_with_walls() -> None:
    rng = np.random.default_rng(7)
    boxes = tuple(_box(c - s, c + s) for c, s in zip(rng.uniform([2, -4, 0], [8, 4, 0.5], (6, 3)),
                                                      rng.uniform(0.2, 1.0, (6, 3)), strict=True))
    world = World(boxes=boxes, room_half_size_m=(6.0, 5.0), room_center_xy=(4.0, 0.0))
    n = 150
    o = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(0.2, 1.5, n)])
    d = _unit(rng.normal(size=(n, 3)))
    step = 2e-3
    got = raycast(world, o, d, 30.0)
    want = _march_first_hit(world, o, d, step, 30.0)
    assert np.all(np.isfinite(got) == np.isfinite(want))
    fin = np.isfinite(got)
    assert np.all(want[fin] - got[fin] <= step + 1e-9) and np.all(want[fin] >= got[fin] - 1e-9)


def test_segment_blocked_known_segments() -> None:
    world = World(boxes=(_box([-0.5, -5, 0], [0.5, 5, 2]),))
    a = np.array([
        [-3, 0, 1], [-3, 0, 3], [-3, 0, 1], [-3, 0, 2.0], [0, 0, 1], [-3, 6, 1], [-3, 0, 1],
    ], dtype=float)
    b = np.array([
        [3, 0, 1], [3, 0, 3], [-1, 0, 1], [3, 0, 2.0], [3, 0, 1], [3, 6, 1], [-0.5, 0, 1],
    ], dtype=float)
    # through the wall; over it; stops short; grazes the top face; starts inside;
    # passes beside it; ends exactly on its face
    expected = [True, False, False, False, True, False, False]
    assert segment_blocked(world, a, b).tolist() == expected
    # a sphere between the ends blocks; one beside the segment does not
    s = [Sphere(np.array([0.0, 8.0, 1.0]), 0.3)]
    aa, bb = np.array([[-3.0, 8.0, 1.0], [-3.0, 8.0, 1.0]]), np.array([[3.0, 8.0, 1.0], [3.0, 9.0, 1.0]])
    assert segment_blocked(world, aa, bb, s).tolist() == [True, False]


def test_segment_blocked_matches_sampling() -> None:
    rng = np.random.default_rng(3)
    boxes = tuple(_box(c - s, c + s) for c, s in zip(rng.uniform(-4, 4, (8, 3)),
                                                      rng.uniform(0.3, 1.2, (8, 3)), strict=True))
    world = World(boxes=boxes)
    a, b = rng.uniform(-6, 6, (400, 3)), rng.uniform(-6, 6, (400, 3))
    t = np.linspace(0, 1, 4001)
    got = segment_blocked(world, a, b)
    for i in range(len(a)):
        p = a[i] + t[:, None] * (b[i] - a[i])
        inside = np.zeros(len(t), dtype=bool)
        for bx in boxes:
            inside |= np.all((p > bx.min_xyz) & (p < bx.max_xyz), axis=1)
        if inside.any():  # a sampled point strictly inside -> must be blocked
            assert got[i]
        # exact: blocked iff some point of the segment lies strictly inside a box (also the
        # slivers shorter than a sampling step)
        depth = max(_interior_depth(a[i], b[i], bx.min_xyz, bx.max_xyz) for bx in boxes)
        assert abs(depth) > 1e-9   # no grazing case in this draw: the verdict is defined
        assert got[i] == (depth > 0), (i, depth)


def test_interior_depth_closed_forms() -> None:
    lo, hi = np.zeros(3), np.ones(3)
    through = _interior_depth(np.array([-1.0, 0.5, 0.5]), np.array([2.0, 0.5, 0.5]), lo, hi)
    assert through == pytest.approx(0.5)                 # passes the centre: half a side deep
    graze = _interior_depth(np.array([-1.0, 0.5, 1.0]), np.array([2.0, 0.5, 1.0]), lo, hi)
    assert graze == pytest.approx(0.0, abs=1e-12)        # along the top face
    beside = _interior_depth(np.array([-1.0, 3.0, 0.5]), np.array([2.0, 3.0, 0.5]), lo, hi)
    assert beside == pytest.approx(-2.0)                 # 2 m beside the face y = 1


def test_bad_ray_shapes_and_bad_boxes_raise() -> None:
    world = World(boxes=())
    with pytest.raises(SimulationError):
        raycast(world, np.zeros((3, 2)), np.zeros((3, 2)), 1.0)
    with pytest.raises(SimulationError):
        Box(np.array([0.0, 0, 0]), np.array([1.0, -1, 1]))


def test_compiled_kernel_gives_the_numpy_hits_exactly() -> None:
    """Same hits, kinds, indices and distances (bit for bit) as the vectorized slab test,
    on a sensor scan (one origin) and on random rays: inside boxes, below the ground,
    axis-aligned directions, spheres in front of boxes, rays out of range."""
    from covis.sim.raycast import raycast_hits_numpy

    rng = np.random.default_rng(5)
    boxes = tuple(_box(lo, lo + rng.uniform(0.3, 3.0, 3))
                  for lo in rng.uniform([-8, -8, -0.5], [8, 8, 2], (12, 3)))
    world = World(boxes=boxes)
    spheres = [Sphere(c, r, f"s{k}") for k, (c, r) in
               enumerate(zip(rng.uniform([-6, -6, 0], [6, 6, 3], (4, 3)),
                             rng.uniform(0.1, 0.6, 4), strict=True))]
    n = 20_000
    dirs = _unit(rng.normal(size=(n, 3)))
    axis = rng.integers(0, 3, n // 4)
    dirs[: n // 4] = 0.0
    dirs[np.arange(n // 4), axis] = rng.choice([-1.0, 1.0], n // 4)   # exact axis rays
    dirs[n // 4: n // 2, 2] = 0.0                                     # horizontal rays
    dirs = _unit(dirs)
    origins = rng.uniform([-9, -9, -1], [9, 9, 4], (n, 3))
    origins[:500] = boxes[0].min_xyz + 0.5 * (boxes[0].max_xyz - boxes[0].min_xyz)
    cases = [(origins, dirs), (np.broadcast_to(np.array([0.1, -0.2, 0.8]), dirs.shape), dirs)]
    for o, d in cases:
        for sph in ([], spheres):
            for ground in (True, False):
                for max_range in (4.0, 90.0):
                    got = raycast_hits(world, o, d, max_range, sph, include_ground=ground)
                    ref = raycast_hits_numpy(world, o, d, max_range, sph, include_ground=ground)
                    np.testing.assert_array_equal(got.kind, ref.kind)
                    np.testing.assert_array_equal(got.index, ref.index)
                    np.testing.assert_array_equal(got.distance_m, ref.distance_m)
    hits = raycast_hits(world, origins, dirs, 90.0, spheres)
    assert {HIT_NONE, HIT_GROUND, HIT_BOX, HIT_SPHERE} <= set(hits.kind.tolist())
    assert np.all(hits.distance_m[:500] == 0.0)   # buried sensor
