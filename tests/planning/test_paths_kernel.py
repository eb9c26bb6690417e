"""The compiled loops of ``covis.planning._paths_jit`` against the plain-Python loops
they replaced: the slope-limited pass (additions and comparisons only) bit for bit, the
braking pass to rounding (the compiler may fuse its multiply-add), the altitude table
against its vectorized reference (the same booleans), the tube bounds against the
table and its runs, the turn caps against their vectorized bisection (the same caps)."""

from __future__ import annotations

import math

import numpy as np

from covis.planning._paths_jit import braking_pass, slope_limited
from covis.planning.timing import admissible_speed


def _slope_limited_python(inner_lo: np.ndarray, inner_hi: np.ndarray, z0: float,
                          g: float) -> np.ndarray:
    n = inner_lo.shape[0]
    lo_env, hi_env = inner_lo.copy(), inner_hi.copy()
    for i in range(1, n):
        lo_env[i] = max(lo_env[i], lo_env[i - 1] - g)
        hi_env[i] = min(hi_env[i], hi_env[i - 1] + g)
    for i in range(n - 2, -1, -1):
        lo_env[i] = max(lo_env[i], lo_env[i + 1] - g)
        hi_env[i] = min(hi_env[i], hi_env[i + 1] + g)
    z = np.empty(n)
    z[0] = cur = z0
    for i in range(1, n):
        cur = min(max(cur, lo_env[i], cur - g), hi_env[i], cur + g)
        z[i] = cur
    return z


def _braking_python(s: np.ndarray, caps: np.ndarray, b: float) -> np.ndarray:
    v = caps.copy()
    v[-1] = 0.0
    ds = np.diff(s)
    for i in range(v.shape[0] - 2, -1, -1):
        lim = np.sqrt(v[i + 1] ** 2 + 2.0 * b * ds[i])
        if v[i] > lim:
            v[i] = lim
    return v


def test_slope_limited_equals_the_python_loop() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 400))
        lo = np.cumsum(rng.normal(0.0, 0.05, n)) + 1.0
        hi = lo + rng.uniform(0.0, 0.8, n)
        jump = rng.integers(0, n)
        lo[jump:] += rng.uniform(0.0, 0.5)  # a floor that jumps up
        z0, g = float(rng.uniform(0.5, 1.5)), float(rng.uniform(0.001, 0.1))
        assert np.array_equal(slope_limited(lo, hi, z0, g), _slope_limited_python(lo, hi, z0, g))


def test_braking_pass_equals_the_python_loop_and_the_closed_form() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        n = int(rng.integers(2, 500))
        s = np.r_[0.0, np.cumsum(rng.uniform(0.001, 0.02, n - 1))]
        caps = rng.uniform(0.0, 1.0, n)
        b = float(rng.uniform(0.1, 1.0))
        assert np.allclose(admissible_speed(s, caps, decel_m_s2=b), _braking_python(s, caps, b),
                           rtol=1e-14, atol=1e-15)
    # uncapped: braking to rest at the end of a straight run, sqrt(2 b (L - s))
    s = np.linspace(0.0, 2.0, 201)
    v = np.full(201, 10.0)
    braking_pass(np.diff(s), np.r_[v[:-1], 0.0].copy(), 0.5)
    out = admissible_speed(s, v, decel_m_s2=0.5)
    assert np.allclose(out, np.sqrt(2.0 * 0.5 * (2.0 - s)), atol=1e-12)
    assert math.isclose(float(out[0]), math.sqrt(2.0), rel_tol=1e-12)


def test_altitude_table_kernel_matches_the_vectorized_reference() -> None:
    from covis.planning.visibility import altitude_table, altitude_table_numpy

    rng = np.random.default_rng(7)
    z = np.arange(0.5, 4.0 + 1e-9, 0.05)
    for n_boxes in (0, 1, 6):
        r, a = rng.uniform(2.0, 7.0, n_boxes), rng.uniform(-math.pi, math.pi, n_boxes)
        c = np.column_stack([r * np.cos(a), r * np.sin(a)])  # clear of the lidar
        w = rng.uniform(0.3, 1.5, (n_boxes, 2))
        lo = np.column_stack([c - w / 2, np.zeros(n_boxes)])
        hi = np.column_stack([c + w / 2, rng.uniform(0.3, 2.0, n_boxes)])
        xy = rng.uniform(-9.0, 9.0, (3000, 2))
        xy[:50, 0] = 0.0  # sight lines parallel to an axis (the slabs' zero-direction case)
        xy[50:100, 1] = 0.0
        lidar = np.array([0.0, 0.0, 0.4])
        for fov, los in ((0.19, True), (None, True), (0.19, False)):
            kw = {"half_fov_v_rad": fov, "clearance_m": 0.25, "los_margin_m": 0.1, "los": los}
            fast = altitude_table(lidar, xy, z, lo, hi, **kw)
            ref = altitude_table_numpy(lidar, xy, z, lo, hi, **kw)
            assert np.array_equal(fast, ref)
            if n_boxes:
                assert fast.any() and not fast.all()  # both outcomes occur


def _random_boxes(rng: np.random.Generator, n_boxes: int) -> tuple[np.ndarray, np.ndarray]:
    r, a = rng.uniform(2.0, 7.0, n_boxes), rng.uniform(-math.pi, math.pi, n_boxes)
    c = np.column_stack([r * np.cos(a), r * np.sin(a)])  # clear of the lidar
    w = rng.uniform(0.3, 1.5, (n_boxes, 2))
    return (np.column_stack([c - w / 2, np.zeros(n_boxes)]),
            np.column_stack([c + w / 2, rng.uniform(0.3, 2.0, n_boxes)]))


def test_tube_bounds_kernel_matches_the_table_and_its_runs() -> None:
    from covis.planning.paths import Tube

    rng = np.random.default_rng(8)
    z = np.arange(0.5, 4.0 + 1e-9, 0.05)
    raised = 0  # points whose lowest admissible altitude is above the grid's floor
    for n_boxes in (0, 1, 6):
        lo, hi = _random_boxes(rng, n_boxes)
        xy = rng.uniform(-9.0, 9.0, (3000, 2))
        xy[:50, 0] = 0.0
        keep = rng.uniform(-6.0, 6.0, (3, 2))
        for lidar, fov, keepout in ((np.array([0.0, 0.0, 0.4]), 0.19, False),
                                    (np.array([0.0, 0.0, 0.4]), None, True),
                                    (None, None, True)):
            tube = Tube(lidar, fov, lo, hi, z, 0.25, 0.1, min_cells=5,
                        keepout_xy=keep if keepout else np.zeros((0, 2)),
                        keepout_r_m=np.full(3, 1.0) if keepout else np.zeros(0))
            fast = tube.bounds(xy)
            ref = tube.bounds_numpy(xy)
            for f, r in zip(fast, ref, strict=True):
                assert np.array_equal(f, r, equal_nan=True)
            if n_boxes:
                nan = np.isnan(fast[0])
                assert nan.any() and not nan.all()  # both outcomes occur
                raised += int(np.sum(fast[0][~nan] > z[0]))
    assert raised > 0


def test_turn_caps_kernel_matches_the_vectorized_reference() -> None:
    from covis.planning.dubins import dubins_path
    from covis.planning.paths import resample_polyline
    from covis.planning.timing import turn_caps, turn_caps_numpy

    rng = np.random.default_rng(9)
    for trial in range(12):
        if trial % 2:  # polylines with kinks (grid detours)
            poly = np.cumsum(rng.uniform(-1.5, 1.5, (int(rng.integers(2, 7)), 2)), axis=0)
            xy = resample_polyline(poly, 0.01)
        else:  # Dubins legs (circular arcs and straights)
            q0, q1 = rng.uniform(-3.0, 3.0, 3), rng.uniform(-3.0, 3.0, 3)
            xy = dubins_path(q0, q1, 0.5).sample(0.01)[:, :2]
        z = 1.0 + 0.3 * np.sin(np.linspace(0.0, rng.uniform(0.0, 6.0), xy.shape[0]))
        xyz = np.column_stack([xy, z])
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))]
        for dt in (0.05, 0.02):
            kw = {"dt_s": dt, "a_lat_m_s2": 0.285, "v_max_m_s": 0.98}
            fast = turn_caps(xyz, s, **kw)
            ref = turn_caps_numpy(xyz, s, **kw)
            assert np.array_equal(fast, ref)
            assert fast.min() < 0.98  # some point is capped
    assert np.array_equal(turn_caps(np.zeros((2, 3)), np.zeros(2), dt_s=0.05, a_lat_m_s2=0.3,
                                    v_max_m_s=0.9), np.full(2, 0.9))


def test_fixed_order_kernel_equals_the_python_loop() -> None:
    from covis.planning.paths import fixed_order_configs, fixed_order_configs_python

    rng = np.random.default_rng(10)
    for trial in range(300):
        n = int(rng.integers(1, 12))
        disks = np.column_stack([rng.uniform(-9.0, 9.0, (n, 2)), rng.uniform(0.1, 0.9, n)])
        if n > 2 and trial % 5 == 0:
            disks[1] = disks[0]  # two disks at one place (a zero-length segment)
        start = rng.uniform(-3.0, 3.0, 2)
        fast = fixed_order_configs(start, disks)
        assert np.array_equal(fast, fixed_order_configs_python(start, disks))
        # every point stays inside its disk, shrunk to 0.9 of its radius
        d = np.hypot(*(fast[:, :2] - disks[:, :2]).T)
        assert np.all(d <= 0.9 * disks[:, 2] + 1e-12)


def test_pull_kernel_equals_the_python_loop() -> None:
    from scipy import ndimage

    from covis.planning.paths import FreeGrid

    rng = np.random.default_rng(11)
    free = ndimage.uniform_filter(rng.uniform(size=(120, 90)), 9) < 0.52  # blobs of obstacles
    grid = FreeGrid(np.array([-3.0, -2.0]), 0.1, free, np.zeros(free.shape))
    fi, fj = np.nonzero(free)
    pulled = 0
    for _ in range(40):
        k = rng.integers(0, fi.size, int(rng.integers(2, 30)))
        pts = grid.centre(fi[k], fj[k]) + rng.uniform(-0.04, 0.04, (k.size, 2))
        fast = grid._pull(pts)
        assert np.array_equal(fast, grid.pull_python(pts))
        pulled += pts.shape[0] - fast.shape[0]
    assert pulled > 0  # some chains were shortened
