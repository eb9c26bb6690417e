"""Reconstruction: voxel downsampling, elevation map + blind spots, registration, Redwood.

Protocol (one process, wall-clock ``time.perf_counter``, best of 3 runs for the fast
vectorized calls, one run for the slow baselines; all seeds fixed):

1. ``voxel_downsample`` of 1,000,000 uniform points in a 10 x 10 x 2 m box at 10 cm
   (200k voxels, about 5 points each), one kernel thread, timed interleaved (9 rounds,
   median, min-max, paired ratio) against the peer, small_gicp's ``voxelgrid_sampling``
   (one thread; its voxels come in hash order and are sorted by voxel index to compare,
   1e-6 m), and ``np.unique(axis=0)`` on the integer keys (must be identical); extra row:
   a pure-Python dict of per-voxel sums on a 100,000-point subset, extrapolated to 1M.
2. Elevation map (10 cm cells) + blind spots on a simulated Livox Horizon sweep of the
   default scenario (9 yaw steps from -90 to +90 deg, about 100k points). Baseline for
   the shadow test: a per-cell Python loop marching the same ray samples, on 500 cells,
   extrapolated to all cells tested. Quality: precision / recall of the blind cells
   against the simulator's ray casting (segment_blocked), as in the tests, and the blind
   cells inside the true boxes with and without closing small obstacles to their
   bounding boxes (``fill_obstacles``).
3. Registration of a structured room-corner cloud (30k points each, independent
   samples, 3 mm noise) under known perturbations (3 deg about a random axis,
   10-20 cm translation; 5 seeds): small_gicp GICP against the scipy point-to-plane ICP
   fallback, both from the identity with 5 cm voxels and a 0.5 m gate; rotation /
   translation errors before and after.
   Then the mission's case: 45 simulated D435 frames (random MAV poses 2-2.5 m up in the
   default scenario) placed with a pose error of 0.5 deg / 5 cm, 1 deg / 10 cm or
   2 deg / 15 cm, refined with ``refine_alignment`` (default 0.2 m gate) against the UGV
   sweep cloud prepared once (``RegistrationTarget``), source downsampled at 5 or 10 cm;
   pointwise error against the true pose before and after; plus the per-call cost when
   the target array is passed (and so re-prepared) every time.
4. Redwood (shared data, 5 PrimeSense frames, stride 2, depth <= 4 m): median
   nearest-neighbour distance between consecutive frames in the world with the given
   poses, without poses (camera frame), and with one pose perturbed by 10 deg / 20 cm.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

from benchmarks._common import (
    SHARED_DATA,
    BenchResult,
    load_avg,
    paired_ratio,
    time_calls,
    time_interleaved,
)
from covis.io.redwood import read_redwood
from covis.reconstruction import (
    RegistrationTarget,
    SensorView,
    alignment_error,
    backproject_depth,
    blind_spot_mask,
    elevation_map,
    find_blind_spots,
    invert_transform,
    make_transform,
    merge_clouds,
    nearest_neighbor_distances,
    refine_alignment,
    register,
    shadow_mask,
    transform_error,
    transform_points,
    voxel_downsample,
)
from covis.reconstruction.geometry import voxel_keys

VOXEL_ROUNDS = 9


def _best(fn: Callable[[], Any], repeat: int = 3) -> tuple[float, Any]:
    t = time_calls(fn, repeat)
    return t.best_s, t.result


def _voxel_naive(points: np.ndarray, voxel_m: float) -> np.ndarray:
    sums: dict[tuple[int, int, int], list[float]] = {}
    for x, y, z in points.tolist():
        key = (int(np.floor(x / voxel_m)), int(np.floor(y / voxel_m)), int(np.floor(z / voxel_m)))
        acc = sums.get(key)
        if acc is None:
            sums[key] = [x, y, z, 1.0]
        else:
            acc[0] += x
            acc[1] += y
            acc[2] += z
            acc[3] += 1.0
    return np.array([[a[0] / a[3], a[1] / a[3], a[2] / a[3]] for a in sums.values()])


def _voxel_unique_axis0(points: np.ndarray, voxel_m: float) -> np.ndarray:
    keys = voxel_keys(points, voxel_m)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    out = np.column_stack([np.bincount(inv, weights=points[:, a]) for a in range(3)])
    return out / counts[:, None]


def _small_gicp_voxels(points: np.ndarray, voxel_m: float) -> np.ndarray | None:
    try:
        from small_gicp import voxelgrid_sampling
    except ImportError:
        return None
    cloud = voxelgrid_sampling(points, voxel_m, num_threads=1)
    return np.asarray(cloud.points())[:, :3]


def _bench_voxel(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0, 0], [10, 10, 2], size=(1_000_000, 3))
    voxel = 0.1
    fns: dict[str, Callable[[], Any]] = {"covis": lambda: voxel_downsample(pts, voxel),
                                         "unique": lambda: _voxel_unique_axis0(pts, voxel)}
    if _small_gicp_voxels(pts[:10], voxel) is not None:
        fns["small_gicp"] = lambda: _small_gicp_voxels(pts, voxel)
    ser = time_interleaved(fns, VOXEL_ROUNDS)
    ours = ser["covis"].result
    uniq = ser["unique"].result
    sub = pts[:100_000]
    t0 = time.perf_counter()
    naive_sub = _voxel_naive(sub, voxel)
    t_naive = (time.perf_counter() - t0) * len(pts) / len(sub)
    if not np.array_equal(uniq, ours) or len(naive_sub) != len(voxel_downsample(sub, voxel)):
        raise AssertionError("voxel baselines disagree with voxel_downsample")
    notes = {"covis": f"{len(ours)} voxels", "unique": "identical output"}
    if "small_gicp" in ser:
        sg = ser["small_gicp"].result
        # small_gicp returns its voxels in hash order: sort them by voxel index
        order = np.lexsort(np.floor(sg / voxel).T[::-1])
        same = len(sg) == len(ours) and float(np.max(np.abs(sg[order] - ours))) < 1e-6
        notes["small_gicp"] = (f"same voxels, max diff {np.max(np.abs(sg[order] - ours)):.1e} m"
                               if same else f"DIFFERENT: {len(sg)} voxels")
        summary["voxel_small_gicp_agrees_1e-6"] = same
        summary["voxel_speedup_vs_small_gicp"] = paired_ratio(ser["small_gicp"], ser["covis"])
        summary["goal_voxel_le_small_gicp_met"] = bool(summary["voxel_speedup_vs_small_gicp"] >= 1)
    label = {"covis": "voxel_downsample (dense table)", "unique": "np.unique(axis=0) + bincount",
             "small_gicp": "small_gicp voxelgrid_sampling, 1 thread (peer)"}
    for k, srs in ser.items():
        rows.append({"case": "voxel 1M pts @10cm", "method": label[k], "n": len(pts),
                     "time_s": srs.median_s, "ratio_vs_ours": paired_ratio(srs, ser["covis"]),
                     "error": "", "note": f"{notes[k]}; {srs.spread()}"})
    rows.append({"case": "voxel 1M pts @10cm", "method": "Python dict loop (100k, x10)",
                 "n": len(pts), "time_s": t_naive, "ratio_vs_ours": t_naive / ser["covis"].median_s,
                 "error": "", "note": "extrapolated"})
    summary["voxel_ms"] = 1e3 * ser["covis"].median_s
    summary["voxel_speedup_vs_unique_axis0"] = paired_ratio(ser["unique"], ser["covis"])
    summary["voxel_speedup_vs_python_loop"] = t_naive / ser["covis"].median_s


def _shadow_naive(emap: Any, origin: np.ndarray, cells: np.ndarray, step_cells: float = 0.5
                  ) -> np.ndarray:
    """Per-cell Python loop with the same ray samples as ``shadow_mask``."""
    X, Y = emap.cell_centers()
    out = np.zeros(len(cells), dtype=bool)
    step = step_cells * emap.cell_m
    for k, (ix, iy) in enumerate(cells):
        tx, ty = X[ix, iy], Y[ix, iy]
        D = float(np.hypot(tx - origin[0], ty - origin[1]))
        d = 0.5 * step
        while d < D - 0.5 * emap.cell_m:
            f = d / D
            jx = int(np.floor((origin[0] + f * (tx - origin[0]) - emap.origin_xy[0]) / emap.cell_m))
            jy = int(np.floor((origin[1] + f * (ty - origin[1]) - emap.origin_xy[1]) / emap.cell_m))
            if 0 <= jx < emap.shape[0] and 0 <= jy < emap.shape[1] and emap.occupied[jx, jy]:
                if emap.height_m[jx, jy] >= origin[2] + f * (emap.ground_z - origin[2]):
                    out[k] = True
                    break
            d += step
    return out


def _bench_blind_spots(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    from covis.sim import default_scenario, pose_matrix, segment_blocked

    scn = default_scenario(0)
    world = scn.world()
    ugv = scn.ugvs[0].ugv()
    rng = np.random.default_rng(0)
    yaws = np.linspace(-np.pi / 2, np.pi / 2, 9)
    origin = np.array([ugv.x, ugv.y, ugv.lidar_height_m])
    clouds = [(scn.lidar.scan(world, pose_matrix(origin, y), 0.1 * k, 11_200, rng),
               pose_matrix(origin, y)) for k, y in enumerate(yaws)]
    cloud = merge_clouds(clouds)
    lo, hi = cloud[:, :2].min(axis=0), cloud[:, :2].max(axis=0)
    bounds = (lo[0], lo[1], hi[0], hi[1])
    view = SensorView(origin_xyz=origin, yaw_min_rad=yaws[0], yaw_max_rad=yaws[-1],
                      fov_h_rad=scn.lidar.fov_h_rad, fov_v_rad=scn.lidar.fov_v_rad,
                      max_range_m=scn.lidar.max_range_m)
    t_map, emap = _best(lambda: elevation_map(cloud, cell_m=0.1, bounds_xy=bounds))
    t_shadow, shadow = _best(lambda: shadow_mask(emap, origin))
    t_nb, nbs = _best(lambda: find_blind_spots(emap, [view], min_area_m2=0.25, max_radius_m=1.0))
    cand = np.argwhere(~emap.occupied)
    pick = cand[np.random.default_rng(1).choice(len(cand), 500, replace=False)]
    t0 = time.perf_counter()
    naive = _shadow_naive(emap, origin, pick)
    t_naive = (time.perf_counter() - t0) * len(cand) / len(pick)
    if not np.array_equal(naive, shadow[pick[:, 0], pick[:, 1]]):
        raise AssertionError("naive shadow loop disagrees with shadow_mask")
    # Quality against the simulator's ray casting.
    mask = blind_spot_mask(emap, [view])
    X, Y = emap.cell_centers()
    centres = np.column_stack((X.ravel(), Y.ravel(), np.full(X.size, 0.05)))
    blocked = segment_blocked(world, np.broadcast_to(origin, centres.shape), centres
                              ).reshape(emap.shape)
    outside = np.abs(np.arctan2(Y - origin[1], X - origin[0])) > yaws[-1] + view.fov_h_rad / 2
    in_box = np.zeros(emap.shape, dtype=bool)
    for b in world.boxes:
        in_box |= ((X >= b.min_xyz[0]) & (X <= b.max_xyz[0]) & (Y >= b.min_xyz[1])
                   & (Y <= b.max_xyz[1]))
    hidden = blocked | outside | in_box
    near = np.hypot(X - origin[0], Y - origin[1]) <= view.near_blind_radius_m() + 0.5
    margin = (X > X.min() + 0.5) & (X < X.max() - 0.5) & (Y > Y.min() + 0.5) & (Y < Y.max() - 0.5)
    truth = blocked & ~outside & ~in_box & ~near & margin
    precision = float(np.mean(hidden[mask]))
    precision_1cell = float(np.mean(ndimage.binary_dilation(hidden, np.ones((3, 3)))[mask]))
    recall = float(np.mean(mask[truth]))
    # blind cells inside the true boxes (a box's unseen back and inside are no blind spot;
    # without closing the boxes to their footprints: the baseline of the same map)
    in_box_blind = int(np.sum(mask & in_box))
    in_box_blind_unfilled = int(np.sum(blind_spot_mask(emap, [view], fill_obstacles=False)
                                       & in_box))
    n = len(cloud)
    rows.append({"case": f"elevation map {emap.shape[0]}x{emap.shape[1]} @10cm", "method":
                 "elevation_map", "n": n, "time_s": t_map, "ratio_vs_ours": 1.0, "error": "",
                 "note": ""})
    rows.append({"case": "shadow mask (1 sensor)", "method": "shadow_mask (vectorized)", "n": n,
                 "time_s": t_shadow, "ratio_vs_ours": 1.0, "error": "", "note": ""})
    rows.append({"case": "shadow mask (1 sensor)", "method": "per-cell Python loop (500, extrap.)",
                 "n": n, "time_s": t_naive, "ratio_vs_ours": t_naive / t_shadow, "error": "",
                 "note": "identical cells"})
    rows.append({"case": "blind spots -> neighbourhoods", "method": "find_blind_spots", "n": n,
                 "time_s": t_nb, "ratio_vs_ours": 1.0,
                 "error": f"precision {precision:.3f} ({precision_1cell:.3f} +-1 cell), "
                          f"recall {recall:.3f}",
                 "note": f"{len(nbs)} neighbourhoods, {mask.sum() * 0.01:.1f} m2, "
                         f"{in_box_blind} blind cells inside true boxes "
                         f"({in_box_blind_unfilled} without obstacle filling)"})
    summary.update({"blind_points": n, "blind_spot_precision": precision,
                    "blind_spot_precision_within_1_cell": precision_1cell,
                    "blind_spot_recall": recall, "n_neighbourhoods": len(nbs),
                    "blind_cells_inside_true_boxes": in_box_blind,
                    "blind_cells_inside_true_boxes_without_filling": in_box_blind_unfilled,
                    "shadow_speedup_vs_python_loop": t_naive / t_shadow,
                    "elevation_plus_blind_spots_s": t_map + t_nb})


def _room_corner(rng: np.random.Generator, n: int) -> np.ndarray:
    k = n // 5
    parts = [
        np.column_stack((rng.uniform(0, 4, k), rng.uniform(0, 4, k), np.zeros(k))),
        np.column_stack((np.zeros(k), rng.uniform(0, 4, k), rng.uniform(0, 2, k))),
        np.column_stack((rng.uniform(0, 4, k), np.zeros(k), rng.uniform(0, 2, k))),
        np.column_stack((rng.uniform(1, 2, k), rng.uniform(1.5, 2.5, k), np.full(k, 0.8))),
        np.column_stack((np.full(k, 2.0), rng.uniform(1.5, 2.5, k), rng.uniform(0, 0.8, k))),
    ]
    pts = np.vstack(parts)
    return pts + rng.normal(0.0, 0.003, pts.shape)


def _bench_registration(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    results: dict[str, list[tuple[float, float, float]]] = {"small_gicp": [], "icp": []}
    before = []
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        target = _room_corner(rng, 30_000)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        t = rng.normal(size=3)
        t *= rng.uniform(0.10, 0.20) / np.linalg.norm(t)
        T_true = make_transform(Rotation.from_rotvec(np.deg2rad(3.0) * axis).as_matrix(), t)
        source = transform_points(invert_transform(T_true), _room_corner(rng, 30_000))
        before.append(transform_error(np.eye(4), T_true))
        for method in results:
            dt, res = _best(lambda m=method, s=source, g=target: register(
                s, g, method=m, voxel_m=0.05, max_correspondence_m=0.5))
            rot, trans = transform_error(res.T_target_source, T_true)
            results[method].append((dt, rot, trans))
    b = np.array(before)
    t_gicp = float(np.median([r[0] for r in results["small_gicp"]]))
    for method, rs in results.items():
        a = np.array(rs)
        rows.append({"case": "registration 30k+30k pts, 3 deg / 10-20 cm", "method": method,
                     "n": 60_000, "time_s": float(np.median(a[:, 0])),
                     "ratio_vs_ours": float(np.median(a[:, 0])) / t_gicp,
                     "error": f"max {np.rad2deg(a[:, 1].max()):.4f} deg, "
                              f"{1000 * a[:, 2].max():.2f} mm",
                     "note": f"before: {np.rad2deg(b[:, 0].max()):.1f} deg, "
                             f"{100 * b[:, 1].max():.1f} cm (5 seeds)"})
        summary[f"{method}_max_rot_err_deg"] = float(np.rad2deg(a[:, 1].max()))
        summary[f"{method}_max_trans_err_m"] = float(a[:, 2].max())
        summary[f"{method}_median_time_s"] = float(np.median(a[:, 0]))
    summary["before_max_trans_m"] = float(b[:, 1].max())


def _bench_mav_frames(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    from covis.sim import MavState, default_scenario, pose_matrix

    scn = default_scenario(0)
    world = scn.world()
    rng = np.random.default_rng(0)
    origin = np.array([0.0, 0.0, 0.4])
    yaws = np.linspace(-np.pi / 2, np.pi / 2, 9)
    ugv = merge_clouds([(scn.lidar.scan(world, pose_matrix(origin, y), 0.1 * k, 24_000, rng),
                         pose_matrix(origin, y)) for k, y in enumerate(yaws)])
    t0 = time.perf_counter()
    target = RegistrationTarget(ugv, voxel_m=0.05)
    target.gicp()
    t_prepare = time.perf_counter() - t0
    cam = scn.camera
    variants = {"source 5 cm": 0.05, "source 10 cm": 0.10}
    before: list[float] = []
    after: dict[str, list[float]] = {k: [] for k in variants}
    times: dict[str, list[float]] = {k: [] for k in variants}
    t_unprepared: list[float] = []
    for trial in range(45):
        pos = np.array([rng.uniform(2, 11), rng.uniform(-5, 5), rng.uniform(2, 2.5)])
        T_true = MavState(0.0, pos, rng.uniform(-np.pi, np.pi), np.zeros(3)).T_world_cam()
        depth = cam.capture(world, T_true, rng)
        pts = voxel_downsample(backproject_depth(depth, cam.fx, cam.fy, cam.cx, cam.cy,
                                                 max_depth_m=8.0), 0.05)
        if len(pts) < 100:
            continue
        ang, tr = [(0.5, 0.05), (1.0, 0.10), (2.0, 0.15)][trial % 3]
        axis = rng.normal(size=3)
        t = rng.normal(size=3)
        dT = make_transform(Rotation.from_rotvec(np.deg2rad(ang) * axis / np.linalg.norm(axis)
                                                 ).as_matrix(), t * tr / np.linalg.norm(t))
        T_est = dT @ T_true
        src = transform_points(T_est, pts)
        before.append(alignment_error(pts, T_est, T_true))
        for name, sv in variants.items():
            t0 = time.perf_counter()
            corr = refine_alignment(src, target, source_voxel_m=sv)
            times[name].append(time.perf_counter() - t0)
            after[name].append(alignment_error(pts, corr @ T_est, T_true))
        if trial < 5:       # the cost of re-preparing the target on every call
            t0 = time.perf_counter()
            refine_alignment(src, target.points)
            t_unprepared.append(time.perf_counter() - t0)
    b = np.array(before)
    t_ref = float(np.median(times["source 5 cm"]))
    for name in variants:
        a = np.array(after[name])
        worse = int(np.sum(a > b + 0.005))
        rows.append({"case": f"D435 frame vs UGV cloud ({len(b)} frames)",
                     "method": f"refine_alignment, prepared target, {name}",
                     "n": len(target.points), "time_s": float(np.median(times[name])),
                     "ratio_vs_ours": float(np.median(times[name])) / t_ref,
                     "error": f"mean {100 * b.mean():.1f} -> {100 * a.mean():.1f} cm, median "
                              f"{100 * np.median(b):.1f} -> {100 * np.median(a):.1f} cm",
                     "note": f"{worse} frames worse by > 5 mm"})
        key = name.replace(" ", "_")
        summary[f"mav_frames_{key}_rmse_after_mean_m"] = float(a.mean())
        summary[f"mav_frames_{key}_rmse_after_median_m"] = float(np.median(a))
        summary[f"mav_frames_{key}_worse"] = worse
        summary[f"mav_frames_{key}_median_time_s"] = float(np.median(times[name]))
    t_unp = float(np.median(t_unprepared))
    rows.append({"case": f"D435 frame vs UGV cloud ({len(b)} frames)",
                 "method": "refine_alignment, target array (re-prepared each call)",
                 "n": len(target.points), "time_s": t_unp, "ratio_vs_ours": t_unp / t_ref,
                 "error": "same as source 5 cm", "note": f"preparing once: {t_prepare:.2f} s"})
    summary.update({"mav_frames": len(b), "mav_frames_rmse_before_mean_m": float(b.mean()),
                    "mav_frames_rmse_before_median_m": float(np.median(b))})


def _bench_redwood(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    seq = read_redwood(SHARED_DATA / "rgbd-redwood")
    K = seq.intrinsics
    t_bp, cams = _best(lambda: [backproject_depth(d, K.fx, K.fy, K.cx, K.cy, max_depth_m=4.0,
                                                  stride=2) for d in seq.depth_m])
    world = [transform_points(T, c) for T, c in zip(seq.T_world_cam, cams, strict=True)]
    good = [float(np.median(nearest_neighbor_distances(b, a)))
            for a, b in itertools.pairwise(world)]
    raw = [float(np.median(nearest_neighbor_distances(b, a))) for a, b in itertools.pairwise(cams)]
    bad = []
    for axis in np.eye(3):
        dT = make_transform(Rotation.from_rotvec(np.deg2rad(10.0) * axis).as_matrix(), 0.2 * axis)
        wrong = transform_points(seq.T_world_cam[1] @ dT, cams[1])
        bad.append(float(np.median(nearest_neighbor_distances(wrong, world[0]))))
    first_last = float(np.median(nearest_neighbor_distances(world[4], world[0])))
    first_last_raw = float(np.median(nearest_neighbor_distances(cams[4], cams[0])))
    n = sum(len(c) for c in cams)
    rows.append({"case": "Redwood consecutive frames", "method": "given poses", "n": n,
                 "time_s": t_bp, "ratio_vs_ours": 1.0,
                 "error": f"median NN {1000 * min(good):.1f}-{1000 * max(good):.1f} mm",
                 "note": f"frames 0-4: {1000 * first_last:.1f} mm; time = back-projection"})
    rows.append({"case": "Redwood consecutive frames", "method": "no poses (camera frame)",
                 "n": n, "time_s": "", "ratio_vs_ours": "",
                 "error": f"median NN {1000 * min(raw):.1f}-{1000 * max(raw):.1f} mm",
                 "note": f"frames 0-4: {1000 * first_last_raw:.1f} mm"})
    rows.append({"case": "Redwood consecutive frames", "method": "pose 1 off by 10 deg / 20 cm",
                 "n": n, "time_s": "", "ratio_vs_ours": "",
                 "error": f"median NN {1000 * min(bad):.0f}-{1000 * max(bad):.0f} mm",
                 "note": "x, y, z axes"})
    summary.update({"redwood_good_median_nn_m": good, "redwood_raw_median_nn_m": raw,
                    "redwood_bad_pose_median_nn_m": bad, "redwood_0_4_median_nn_m": first_last})


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}
    _bench_voxel(rows, summary)
    _bench_blind_spots(rows, summary)
    _bench_registration(rows, summary)
    _bench_mav_frames(rows, summary)
    _bench_redwood(rows, summary)
    summary["load_avg"] = load_avg()
    return BenchResult(
        name="reconstruction",
        columns=["case", "method", "n", "time_s", "ratio_vs_ours", "error", "note"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
