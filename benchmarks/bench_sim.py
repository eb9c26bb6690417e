"""Simulator throughput: Livox ray casting and scans, D435 depth images and UWB epochs.

Protocol: the default scenario (seed 0: 4 obstacle boxes + 4 walls + ground, 2 MAV
spheres), one kernel thread (``pin_threads``). Ray casting of the UGV lidar's 10k and
100k beams (directions of one scan, one origin), timed interleaved over ``ROUNDS``
rounds after a warm-up call (median, min-max, paired ratio):

- covis ``raycast_hits`` (compiled per-ray kernel, boxes + ground + spheres);
- the peer: the textbook per-ray slab loop (divisions, every box, ground, spheres)
  compiled with ``numba.njit``;
- Open3D's ``RaycastingScene`` (Embree; boxes and spheres as triangle meshes, ground as
  a large quad; one thread), if ``open3d`` is installed; its hits are triangle hits, so
  agreement is checked on the hit/miss pattern and, for box and ground hits, on the
  distance to 1e-4 m (float32 rays; sphere facets differ from spheres);
- covis ``raycast_hits_numpy`` (the vectorized slab test; extra row);
- a per-ray pure-Python loop on the first 2,000 beams, scaled per ray (extra row).

Answers are checked: same hit kind / index and distances equal to 1e-6 m (numba peer,
numpy) or bit-identical (numpy). Then the whole scan (beam pattern + casting + noise)
at 10k and 100k beams. Depth capture at the D435's 424x240 and 848x480 modes from a
hovering MAV; one all-pairs UWB epoch for the default and large scenarios.
Goal (issue 15): ray casting <= the numba loop's time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks._common import (
    BenchResult,
    load_avg,
    paired_ratio,
    time_calls,
    time_interleaved,
)
from covis.sim import (
    MavState,
    World,
    default_scenario,
    large_scenario,
    mav_sphere,
)
from covis.sim.raycast import HIT_SPHERE, raycast_hits, raycast_hits_numpy

REPEATS = 3
ROUNDS = 15
BASELINE_RAYS = 2000


def _best(fn: Callable[[], object], repeats: int = REPEATS) -> float:
    return time_calls(fn, repeats).best_s


def _python_raycast(world: World, o: np.ndarray, d: np.ndarray, max_range_m: float) -> np.ndarray:
    """Baseline: the same slab test, one ray and one box at a time in pure Python."""
    boxes = [(b.min_xyz.tolist(), b.max_xyz.tolist()) for b in world.solid_boxes]
    out = []
    for oi, di in zip(o.tolist(), d.tolist(), strict=True):
        best = math.inf
        for lo, hi in boxes:
            t_near, t_far = -math.inf, math.inf
            for k in range(3):
                dk = di[k] if abs(di[k]) >= 1e-12 else math.copysign(1e-12, di[k] or 1.0)
                t1, t2 = (lo[k] - oi[k]) / dk, (hi[k] - oi[k]) / dk
                t_near = max(t_near, min(t1, t2))
                t_far = min(t_far, max(t1, t2))
            if t_near <= t_far and t_far > 0:
                best = min(best, max(t_near, 0.0))
        if di[2] < 0 and oi[2] >= world.ground_z:
            best = min(best, (world.ground_z - oi[2]) / di[2])
        out.append(best if best <= max_range_m else math.inf)
    return np.array(out)


def _numba_peer() -> Callable[..., np.ndarray]:
    """The textbook per-ray slab loop (what a user writes), compiled with numba."""
    import numba

    @numba.njit(cache=False)
    def cast(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray, ground_z: float,
             centers: np.ndarray, radii: np.ndarray, max_range: float) -> np.ndarray:
        n = d.shape[0]
        out = np.empty(n)
        for r in range(n):
            best = np.inf
            for j in range(lo.shape[0]):
                t_near = -np.inf
                t_far = np.inf
                for k in range(3):
                    dk = d[r, k]
                    if abs(dk) < 1e-12:
                        dk = -1e-12 if dk < 0 else 1e-12
                    t1 = (lo[j, k] - o[r, k]) / dk
                    t2 = (hi[j, k] - o[r, k]) / dk
                    t_near = max(t_near, min(t1, t2))
                    t_far = min(t_far, max(t1, t2))
                if t_near <= t_far and t_far > 0:
                    best = min(best, max(t_near, 0.0))
            if o[r, 2] < ground_z:
                best = 0.0
            elif d[r, 2] < 0:
                best = min(best, (ground_z - o[r, 2]) / d[r, 2])
            for k in range(centers.shape[0]):
                oc0 = o[r, 0] - centers[k, 0]
                oc1 = o[r, 1] - centers[k, 1]
                oc2 = o[r, 2] - centers[k, 2]
                b = oc0 * d[r, 0] + oc1 * d[r, 1] + oc2 * d[r, 2]
                c = oc0 * oc0 + oc1 * oc1 + oc2 * oc2 - radii[k] ** 2
                disc = b * b - c
                if disc >= 0:
                    t = 0.0 if c < 0 else -b - np.sqrt(disc)
                    if t >= 0:
                        best = min(best, t)
            out[r] = best if best <= max_range else np.inf
        return out

    return cast


def _open3d_peer(world: World, spheres: list[Any]) -> Callable[..., np.ndarray] | str:
    """Open3D's Embree ray casting on meshes of the same world (one thread), or why not."""
    try:
        import open3d as o3d
    except ImportError as exc:   # not installed, or a system library missing (libGL, libusb)
        return f"row skipped: open3d not importable ({exc}); pip install '.[bench]'"
    scene = o3d.t.geometry.RaycastingScene(nthreads=1)
    for b in world.solid_boxes:
        ext = b.max_xyz - b.min_xyz
        mesh = o3d.geometry.TriangleMesh.create_box(*ext).translate(b.min_xyz)
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    for s in spheres:
        mesh = o3d.geometry.TriangleMesh.create_sphere(s.radius_m, resolution=40)
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh.translate(s.center_xyz)))
    g = world.ground_z
    quad = o3d.geometry.TriangleMesh()
    quad.vertices = o3d.utility.Vector3dVector(
        np.array([[-1e3, -1e3, g], [1e3, -1e3, g], [1e3, 1e3, g], [-1e3, 1e3, g]]))
    quad.triangles = o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3]]))
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(quad))

    def cast(o: np.ndarray, d: np.ndarray, max_range: float) -> np.ndarray:
        # Embree takes float32 rays (origin, direction): fill one buffer, hand it over
        # without a copy (Tensor.from_numpy), keep only the hit distance
        rays = np.empty((d.shape[0], 6), np.float32)
        rays[:, :3] = o
        rays[:, 3:] = d
        t = scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=1)["t_hit"].numpy()
        return np.where(t <= max_range, t.astype(np.float64), np.inf)

    return cast


def run() -> BenchResult:
    sc = default_scenario(0)
    world = sc.world()
    ugv = sc.ugvs[0].ugv()
    T = ugv.T_world_lidar
    spheres = [mav_sphere(np.array([m.x, m.y, m.hover_height_m]), m.body_radius_m, m.id)
               for m in sc.mavs]
    rows: list[dict[str, object]] = []
    summary: dict[str, object] = {}
    peer = _numba_peer()
    o3d_peer = _open3d_peer(world, spheres)
    o3d_cast = None if isinstance(o3d_peer, str) else o3d_peer
    lo, hi = (np.ascontiguousarray(a) for a in world.box_bounds)
    centers = np.array([s.center_xyz for s in spheres])
    radii = np.array([s.radius_m for s in spheres])

    for n in (10_000, 100_000):
        _, d_s = sc.lidar.beam_directions(0.0, n)
        d_w = np.ascontiguousarray(d_s @ T[:3, :3].T)
        o = np.broadcast_to(T[:3, 3], d_w.shape)
        o_full = np.ascontiguousarray(o)
        fns: dict[str, Callable[[], Any]] = {
            "covis": lambda o=o, d_w=d_w: raycast_hits(world, o, d_w, 90.0, spheres),
            "numba": lambda o_full=o_full, d_w=d_w: peer(o_full, d_w, lo, hi, world.ground_z,
                                                         centers, radii, 90.0),
            "numpy": lambda o=o, d_w=d_w: raycast_hits_numpy(world, o, d_w, 90.0, spheres),
        }
        if o3d_cast is not None:
            fns["open3d"] = lambda o_full=o_full, d_w=d_w: o3d_cast(o_full, d_w, 90.0)
        ser = time_interleaved(fns, ROUNDS)
        ours = ser["covis"].result
        ref_np = ser["numpy"].result
        identical = bool(np.array_equal(ours.distance_m, ref_np.distance_m)
                         and np.array_equal(ours.kind, ref_np.kind)
                         and np.array_equal(ours.index, ref_np.index))
        fin = np.isfinite(ours.distance_m)
        peer_d = ser["numba"].result
        peer_ok = bool(np.array_equal(fin, np.isfinite(peer_d))
                       and np.allclose(peer_d[fin], ours.distance_m[fin], rtol=0, atol=1e-6))
        sub = slice(0, BASELINE_RAYS)
        t_py = _best(lambda o=o, d_w=d_w, sub=sub: _python_raycast(world, o[sub], d_w[sub], 90.0), 1)
        t_py_full = t_py * n / BASELINE_RAYS
        label = {"covis": "covis raycast_hits (compiled)", "numba": "numba textbook loop (peer)",
                 "numpy": "covis raycast_hits_numpy", "open3d": "Open3D RaycastingScene, 1 thread"}
        for k, srs in ser.items():
            if k == "covis":
                check = "bit-identical to numpy" if identical else "MISMATCH vs numpy"
            elif k == "numba":
                check = "same hits, 1e-6 m" if peer_ok else "MISMATCH"
            elif k == "open3d":
                t3 = srs.result
                same_hit = np.isfinite(t3) == fin
                err = np.abs(t3[fin & same_hit] - ours.distance_m[fin & same_hit])
                # planar hits (boxes, ground) are exact on both sides up to float32 rays;
                # sphere hits differ by the facets of Open3D's sphere mesh
                flat = (same_hit & fin & (ours.kind != HIT_SPHERE))
                flat_err = np.abs(t3[flat] - ours.distance_m[flat])
                flat_ok = bool(flat_err.max(initial=0.0) <= 1e-4)
                summary[f"raycast_{n // 1000}k_open3d_planar_hits_agree_1e-4"] = flat_ok
                check = (f"{same_hit.mean():.4%} same hit/miss, planar hits max |dt| "
                         f"{flat_err.max(initial=0.0):.1e} m, median |dt| "
                         f"{np.median(err):.1e} m")
            else:
                check = "reference"
            rows.append({"case": f"raycast {n // 1000}k beams: {label[k]}",
                         "time_s": srs.median_s, "spread": srs.spread(),
                         "rays_per_s": n / srs.median_s,
                         "covis_speedup": paired_ratio(srs, ser["covis"]), "check": check})
        rows.append({"case": f"raycast {n // 1000}k beams: pure-Python loop (2k, scaled)",
                     "time_s": t_py_full, "spread": "1 run", "rays_per_s": n / t_py_full,
                     "covis_speedup": t_py_full / ser["covis"].median_s, "check": ""})
        rng = np.random.default_rng(0)
        t_scan = time_interleaved(
            {"scan": lambda n=n, rng=rng: sc.lidar.scan(world, T, 0.0, n, rng, spheres)},
            ROUNDS)["scan"]
        rows.append({"case": f"livox scan {n // 1000}k beams (pattern + cast + noise)",
                     "time_s": t_scan.median_s, "spread": t_scan.spread(),
                     "rays_per_s": n / t_scan.median_s, "covis_speedup": "", "check": ""})
        key = f"{n // 1000}k"
        summary[f"raycast_{key}_ms"] = 1e3 * ser["covis"].median_s
        summary[f"raycast_{key}_numba_peer_ms"] = 1e3 * ser["numba"].median_s
        summary[f"raycast_{key}_speedup_vs_numba"] = paired_ratio(ser["numba"], ser["covis"])
        summary[f"raycast_{key}_speedup_vs_numpy"] = paired_ratio(ser["numpy"], ser["covis"])
        if "open3d" in ser:
            summary[f"raycast_{key}_speedup_vs_open3d"] = paired_ratio(ser["open3d"],
                                                                       ser["covis"])
        summary[f"raycast_{key}_identical_to_numpy"] = identical
        summary[f"raycast_{key}_agrees_with_numba_peer"] = peer_ok
        summary[f"scan_{key}_s"] = t_scan.median_s
    summary["goal_raycast_le_numba_met"] = bool(summary["raycast_100k_speedup_vs_numba"] >= 1.0)  # type: ignore[operator]
    summary["open3d"] = o3d_peer if isinstance(o3d_peer, str) else "installed"

    hover = MavState(0.0, np.array([3.5, 1.2, 1.0]), 0.0, np.zeros(3))
    for w, h in ((424, 240), (848, 480)):
        cam = sc.camera.model_copy(update={"width": w, "height": h})
        rng = np.random.default_rng(0)
        t = _best(lambda cam=cam, rng=rng: cam.capture(world, hover.T_world_cam(), rng, spheres))
        rows.append({"case": f"depth {w}x{h}", "time_s": t, "spread": "best of 3",
                     "rays_per_s": w * h / t, "covis_speedup": "", "check": ""})
        summary[f"depth_{w}x{h}_s"] = t

    for scen in (sc, large_scenario(0)):
        wld = scen.world()
        pos = scen.initial_positions_xyz()
        rng = np.random.default_rng(0)
        t = _best(lambda scen=scen, wld=wld, pos=pos, rng=rng: scen.uwb.measure(wld, pos, 0.0, rng))
        n_pairs = len(pos) * (len(pos) - 1) // 2
        rows.append({"case": f"uwb epoch {scen.name} ({len(pos)} nodes, {n_pairs} pairs)",
                     "time_s": t, "spread": "best of 3", "rays_per_s": n_pairs / t,
                     "covis_speedup": "", "check": ""})
        summary[f"uwb_epoch_{scen.name}_s"] = t

    summary["target_scan_100k_under_1s"] = bool(summary["scan_100k_s"] < 1.0)  # type: ignore[operator]
    summary["load_avg"] = load_avg()
    return BenchResult(
        name="sim",
        columns=["case", "time_s", "spread", "rays_per_s", "covis_speedup", "check"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
