"""Merging, registration refinement (small_gicp and the ICP fallback), metrics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from covis.errors import ReconstructionError
from covis.reconstruction import (
    Neighborhood,
    RegistrationTarget,
    alignment_error,
    alignment_rmse,
    blind_spot_coverage,
    chain_translations,
    invert_transform,
    make_transform,
    merge_clouds,
    refine_alignment,
    register,
    transform_error,
    transform_points,
    voxel_downsample,
)


def _room_corner(rng: np.random.Generator, n: int) -> np.ndarray:
    """Floor, two walls and a box: a structured scene that fixes all six DoF."""
    k = n // 5
    floor = np.column_stack((rng.uniform(0, 4, k), rng.uniform(0, 4, k), np.zeros(k)))
    wall_x = np.column_stack((np.zeros(k), rng.uniform(0, 4, k), rng.uniform(0, 2, k)))
    wall_y = np.column_stack((rng.uniform(0, 4, k), np.zeros(k), rng.uniform(0, 2, k)))
    top = np.column_stack((rng.uniform(1, 2, k), rng.uniform(1.5, 2.5, k), np.full(k, 0.8)))
    side = np.column_stack((np.full(k, 2.0), rng.uniform(1.5, 2.5, k), rng.uniform(0, 0.8, k)))
    pts = np.vstack((floor, wall_x, wall_y, top, side))
    return pts + rng.normal(0.0, 0.003, pts.shape)


def test_merge_clouds_recovers_the_world_cloud() -> None:
    rng = np.random.default_rng(4)
    world = rng.uniform(-2, 2, size=(2000, 3))
    T1 = make_transform(Rotation.from_euler("z", 30, degrees=True).as_matrix(), [1.0, 2.0, 0.5])
    T2 = make_transform(Rotation.from_euler("xyz", [5, -10, 80], degrees=True).as_matrix(),
                        [-1.0, 0.0, 2.0])
    clouds = [(transform_points(invert_transform(T1), world[:1200]), T1),
              (transform_points(invert_transform(T2), world[1200:]), T2)]
    np.testing.assert_allclose(merge_clouds(clouds), world, atol=1e-12)
    np.testing.assert_allclose(merge_clouds(clouds, voxel_m=0.5), voxel_downsample(world, 0.5),
                               atol=1e-12)
    assert merge_clouds([]).shape == (0, 3)


@pytest.mark.parametrize("method", ["small_gicp", "icp"])
def test_registration_recovers_a_known_perturbation(method: str) -> None:
    rng = np.random.default_rng(5)
    target = _room_corner(rng, 30000)
    # Independent samples of the same scene, seen from a perturbed pose.
    T_true = make_transform(Rotation.from_rotvec(np.deg2rad(3.0) * np.array([0.3, -0.5, 0.8])
                                                 / np.linalg.norm([0.3, -0.5, 0.8])).as_matrix(),
                            [0.12, -0.08, 0.10])
    source = transform_points(invert_transform(T_true), _room_corner(rng, 30000))
    rot0, trans0 = transform_error(np.eye(4), T_true)
    res = register(source, target, method=method, voxel_m=0.05, max_correspondence_m=0.5)
    rot, trans = transform_error(res.T_target_source, T_true)
    assert res.method == method
    assert (rot0, trans0) == (pytest.approx(np.deg2rad(3.0)), pytest.approx(np.linalg.norm(
        [0.12, -0.08, 0.10])))
    assert trans < 0.01, f"{method}: {trans0:.3f} m -> {trans:.4f} m"
    assert np.rad2deg(rot) < 0.2, f"{method}: {np.rad2deg(rot0):.2f} deg -> {np.rad2deg(rot):.3f}"
    # A target prepared once gives the same result and can be reused for other frames.
    prepared = RegistrationTarget(target, voxel_m=0.05)
    for _ in range(2):
        again = register(source, prepared, method=method, max_correspondence_m=0.5)
        np.testing.assert_allclose(again.T_target_source, res.T_target_source, atol=1e-9)
    # A coarser source (10 cm) still recovers the pose.
    coarse = register(source, prepared, method=method, max_correspondence_m=0.5,
                      source_voxel_m=0.1)
    rot_c, trans_c = transform_error(coarse.T_target_source, T_true)
    assert trans_c < 0.01 and np.rad2deg(rot_c) < 0.2
    # The inlier residual drops against the unrefined pose (same metric, same clouds).
    before = register(source, target, method=method, voxel_m=0.05, max_iterations=0)
    assert res.inlier_rmse_m < 0.8 * before.inlier_rmse_m


@pytest.mark.parametrize("method", ["small_gicp", "icp"])
def test_degenerate_plane_is_flagged_and_unconverged_refinement_is_refused(method: str) -> None:
    rng = np.random.default_rng(8)

    def plane() -> np.ndarray:
        return np.column_stack((rng.uniform(0, 4, 20000), rng.uniform(0, 4, 20000),
                                rng.normal(0.0, 0.002, 20000)))

    # A plane fixes z, roll and pitch only: the in-plane translations are unconstrained.
    flat = register(plane() + np.array([0.05, 0.03, 0.02]), plane(), method=method, max_iterations=15)
    room = register(_room_corner(rng, 20000), _room_corner(rng, 20000), method=method)
    assert flat.translation_condition < 0.01 < 0.1 < room.translation_condition
    assert abs(flat.T_target_source[2, 3] + 0.02) < 0.005        # the normal offset is found
    # One iteration from 20 cm away does not converge: the initial pose is kept.
    target = _room_corner(rng, 20000)
    source = _room_corner(rng, 20000) + np.array([0.2, 0.0, 0.0])
    kept = refine_alignment(source, target, method=method, max_iterations=1,
                            max_correspondence_m=0.5)
    np.testing.assert_array_equal(kept, np.eye(4))
    moved = refine_alignment(source, target, method=method, max_iterations=1,
                             max_correspondence_m=0.5, accept_unconverged=True)
    assert not np.allclose(moved, np.eye(4))


def test_registration_input_checks() -> None:
    with pytest.raises(ReconstructionError):
        register(np.zeros((3, 3)), np.zeros((10, 3)))
    with pytest.raises(ReconstructionError):
        register(np.zeros((10, 3)), np.zeros((10, 3)), method="bogus")  # type: ignore[arg-type]


def test_alignment_rmse_closed_forms() -> None:
    rng = np.random.default_rng(6)
    pts = rng.normal(size=(300, 3))
    t = np.array([0.03, -0.04, 0.0])
    assert alignment_rmse(pts + t, pts) == pytest.approx(0.05)
    # Symmetric nearest-neighbour RMSE of a grid against the same grid shifted by a small
    # offset (smaller than half the spacing) is the offset's length.
    g = np.arange(10.0)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    assert alignment_rmse(grid + np.array([0.1, 0.2, 0.0]), grid[::-1], paired=False) == pytest.approx(
        np.hypot(0.1, 0.2))
    with pytest.raises(ReconstructionError):
        alignment_rmse(pts[:10], pts)
    # alignment_error: a pose off by a pure translation moves every point by it.
    T = make_transform(Rotation.from_euler("z", 40, degrees=True).as_matrix(), [1, 2, 3])
    T_off = T.copy()
    T_off[:3, 3] += t
    assert alignment_error(pts, T_off, T) == pytest.approx(0.05)


def test_blind_spot_coverage_counts_cells() -> None:
    cells = np.array([[0.05, 0.05], [0.15, 0.05], [0.25, 0.05], [0.35, 0.05]])
    nb = Neighborhood(x=0.2, y=0.05, radius=0.25, area_m2=0.04, n_cells=4, cells_xy=cells,
                      cell_m=0.1)
    # Points in the first two cells only (plus one far away, one on top of cell 3 at 2 m).
    pts = np.array([[0.01, 0.02, 0.0], [0.12, 0.08, 0.0], [0.11, 0.01, 0.0], [5.0, 5.0, 0.0]])
    assert blind_spot_coverage([nb], pts) == pytest.approx(0.5)
    assert blind_spot_coverage([nb], np.vstack((pts, [[0.26, 0.04, 2.0]]))) == pytest.approx(0.75)
    assert blind_spot_coverage([nb], pts, min_points=2) == pytest.approx(0.25)
    assert blind_spot_coverage([], pts) == 1.0
    assert blind_spot_coverage([nb], np.zeros((0, 3))) == 0.0


def test_refine_inlier_fraction_counts_the_registered_source_points() -> None:
    """With a source registered at twice the target voxel, the inlier gate compares the
    inliers with the source points the registration used (a quarter as many), so a
    correct registration (known perturbation recovered) is not refused as overlap-poor."""
    from covis.reconstruction import refine

    rng = np.random.default_rng(6)
    target = RegistrationTarget(_room_corner(rng, 30000), voxel_m=0.05)
    T_true = make_transform(Rotation.from_euler("z", 1.0, degrees=True).as_matrix(),
                            [0.06, -0.04, 0.02])
    source = voxel_downsample(
        transform_points(invert_transform(T_true), _room_corner(rng, 30000)), 0.05)
    out = refine(source, target, source_voxel_m=0.1, max_correspondence_m=0.3,
                 min_inlier_fraction=0.6)
    n_used = out.registration.n_source_points
    assert 0 < n_used < 0.6 * source.shape[0]      # fewer than the gate on the full source
    assert out.accepted, out.reason
    rot, trans = transform_error(out.T_target_source, T_true)
    assert trans < 0.01 and np.rad2deg(rot) < 0.2


def _corner_windows(rng: np.random.Generator, shifts: np.ndarray, slide_only: int | None
                    ) -> list[np.ndarray]:
    """Independent samples of the room corner, each displaced by minus its shift (the
    correction that places it back is the shift); window ``slide_only`` sees only the
    floor and the x wall away from the y wall (free to slide along y)."""
    out = []
    for i, s in enumerate(shifts):
        pts = _room_corner(rng, 5000)
        if i == slide_only:
            pts = pts[((pts[:, 2] < 0.01) | (pts[:, 0] < 0.01)) & (pts[:, 1] > 0.4)]
        out.append(pts - s)
    return out


def test_chain_translations_recovers_known_shifts() -> None:
    """Every window constrained in 3D: each recovers its own (smoothly varying) shift."""
    rng = np.random.default_rng(11)
    target = RegistrationTarget(_room_corner(rng, 40000), 0.05)
    t_s = np.arange(6) * 4.0
    shifts = np.column_stack((0.08 - 0.01 * np.arange(6), np.full(6, -0.06),
                              0.03 + 0.005 * np.arange(6)))
    fit = chain_translations(_corner_windows(rng, shifts, None), t_s, target,
                             prior_sigma_m=0.2, drift_sigma_m=0.05)
    np.testing.assert_allclose(fit.shifts, shifts, atol=0.006)
    assert fit.yaw_rad == 0.0


def test_chain_translations_holds_a_sliding_window_by_its_neighbours() -> None:
    """The middle window sees a floor and one wall: along the wall (y) it has no data,
    so its y correction is the closed form of the prior and the two random-walk links to
    its neighbours (which see the corner and find the shift): c = s w / (1/p^2 + w),
    w = 2 / (d^2 dt).  Along x and z it finds the shift itself.  A ``None`` window (no
    points) gets the same closed form in all three directions."""
    rng = np.random.default_rng(12)
    target = RegistrationTarget(_room_corner(rng, 40000), 0.05)
    t_s = np.arange(5) * 4.0
    shift = np.array([0.05, -0.07, 0.03])
    shifts = np.tile(shift, (5, 1))
    prior, drift = 0.05, 0.03
    w = 2.0 / (drift**2 * 4.0)
    held = shift * w / (1.0 / prior**2 + w)
    c = chain_translations(_corner_windows(rng, shifts, 2), t_s, target,
                           prior_sigma_m=prior, drift_sigma_m=drift).shifts
    np.testing.assert_allclose(c[[0, 1, 3, 4]], shifts[[0, 1, 3, 4]], atol=0.006)
    np.testing.assert_allclose(c[2, [0, 2]], shift[[0, 2]], atol=0.006)
    assert abs(c[2, 1] - held[1]) < 0.006
    assert abs(held[1] - shift[1]) > 0.025       # the prior visibly pulls it towards 0
    holed: list[np.ndarray | None] = list(_corner_windows(rng, shifts, None))
    holed[2] = None
    c = chain_translations(holed, t_s, target, prior_sigma_m=prior, drift_sigma_m=drift).shifts
    np.testing.assert_allclose(c[2], held, atol=0.006)


def test_chain_translations_common_offset_reaches_the_sliding_windows() -> None:
    """Windows 1-3 see a floor and one wall (no y data), windows 0 and 4 the corner; the
    random walk is made negligible.  Without a common offset the sliding windows' y stays
    at the prior's 0; with one (``bias_sigma_m``) they take the offset b the corner
    windows fix, the closed form b = s (2/p^2) / (2/p^2 + 1/B^2)."""
    rng = np.random.default_rng(14)
    target = RegistrationTarget(_room_corner(rng, 40000), 0.05)
    t_s = np.arange(5) * 4.0
    shift = np.array([0.04, -0.08, 0.02])
    shifts = np.tile(shift, (5, 1))
    sources = [_corner_windows(rng, shifts[i : i + 1], 0 if 1 <= i <= 3 else None)[0]
               for i in range(5)]
    prior, bias = 0.03, 0.2
    b = shift[1] * (2 / prior**2) / (2 / prior**2 + 1 / bias**2)
    plain = chain_translations(sources, t_s, target, prior_sigma_m=prior,
                               drift_sigma_m=10.0).shifts
    offset = chain_translations(sources, t_s, target, prior_sigma_m=prior, drift_sigma_m=10.0,
                                bias_sigma_m=bias).shifts
    for c in (plain, offset):
        np.testing.assert_allclose(c[[0, 4]], shifts[[0, 4]], atol=0.006)
        np.testing.assert_allclose(c[1:4][:, [0, 2]], shifts[1:4][:, [0, 2]], atol=0.006)
    np.testing.assert_allclose(plain[1:4, 1], 0.0, atol=0.01)
    np.testing.assert_allclose(offset[1:4, 1], b, atol=0.01)
    assert abs(b - shift[1]) < 0.005


def test_chain_translations_input_checks() -> None:
    rng = np.random.default_rng(13)
    target = RegistrationTarget(_room_corner(rng, 5000), 0.05)
    src = [_room_corner(rng, 1000)] * 2
    with pytest.raises(ReconstructionError, match="times"):
        chain_translations(src, np.zeros(3), target, prior_sigma_m=0.1, drift_sigma_m=0.1)
    with pytest.raises(ReconstructionError, match="time order"):
        chain_translations(src, np.array([1.0, 0.0]), target, prior_sigma_m=0.1,
                           drift_sigma_m=0.1)
    with pytest.raises(ReconstructionError, match="group labels"):
        chain_translations(src, np.zeros(2), target, prior_sigma_m=0.1, drift_sigma_m=0.1,
                           groups=[0])
    with pytest.raises(ReconstructionError, match="centre"):
        chain_translations(src, np.zeros(2), target, prior_sigma_m=0.1, drift_sigma_m=0.1,
                           yaw_sigma_rad=0.01)
    # time order is per group: two groups may interleave
    chain_translations(src, np.array([1.0, 0.0]), target, prior_sigma_m=0.1,
                       drift_sigma_m=0.1, groups=[0, 1])
    assert chain_translations([], np.zeros(0), target, prior_sigma_m=0.1,
                              drift_sigma_m=0.1).shifts.shape == (0, 3)



def test_chain_translations_common_yaw_reaches_a_sliding_window() -> None:
    """Four room corners 6 m from the origin at bearings 0, 90, 180 and 270 degrees, each
    window displaced by the translation a yaw psi of its frame about the origin gives
    at its centre (psi e_z x centre, small angle), in three groups (sensors). The
    windows at 90-270 degrees see their whole corner; the one at 0 degrees (its own
    group) sees only the floor and the wall facing +x, so the yaw's shift there (along
    y) is not in its own data. With the common yaw the corners fix psi and the sliding
    window gets its 6 cm along y; without, its y stays at the prior's 0."""
    rng = np.random.default_rng(15)
    psi, R = 0.01, 6.0
    bearings = np.radians([90.0, 180.0, 270.0, 0.0])
    centres = np.column_stack((R * np.cos(bearings), R * np.sin(bearings), np.zeros(4)))
    place = centres - np.array([2.0, 2.0, 0.0])       # the corner sample's centre at (2, 2)
    target = RegistrationTarget(np.vstack([_room_corner(rng, 40000) + o for o in place]), 0.05)
    J = np.column_stack((-centres[:, 1], centres[:, 0], np.zeros(4)))
    sources = []
    for k, o in enumerate(place):
        pts = _room_corner(rng, 5000)
        if k == 3:
            pts = pts[((pts[:, 2] < 0.01) | (pts[:, 0] < 0.01)) & (pts[:, 1] > 0.4)]
        sources.append(pts + o - psi * J[k])
    t_s, groups = np.array([0.0, 4.0, 0.0, 0.0]), [0, 0, 1, 2]
    kw = dict(prior_sigma_m=0.03, drift_sigma_m=0.01, bias_sigma_m=0.1, groups=groups)
    fit = chain_translations(sources, t_s, target, yaw_sigma_rad=0.02, centres_xyz=centres,
                             **kw)  # type: ignore[arg-type]
    assert abs(fit.yaw_rad - psi) < 0.001
    np.testing.assert_allclose(fit.shifts, psi * J, atol=0.006)
    plain = chain_translations(sources, t_s, target, **kw)  # type: ignore[arg-type]
    np.testing.assert_allclose(plain.shifts[:3], psi * J[:3], atol=0.006)
    assert abs(plain.shifts[3, 1]) < 0.01 and abs(psi * J[3, 1] - plain.shifts[3, 1]) > 0.05
    assert plain.yaw_rad == 0.0
