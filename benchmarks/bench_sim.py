"""Simulator throughput: Livox scans, D435 depth images and UWB epochs.

Protocol: the default scenario (seed 0: 4 obstacle boxes + 4 walls + ground, 2 MAV
spheres); the UGV lidar scans 10k and 100k beams, the vectorized slab test is compared
with a per-ray pure-Python slab loop over the same world, timed on the first 2,000
beams of the same scan and scaled per ray (the baseline gives the same distances,
checked). Each timing is the best of ``REPEATS`` runs. Depth capture at the D435's
424x240 and 848x480 modes from a hovering MAV; one all-pairs UWB epoch for the default
and large scenarios.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from benchmarks._common import BenchResult, time_calls
from covis.sim import (
    MavState,
    World,
    default_scenario,
    large_scenario,
    mav_sphere,
    raycast,
)

REPEATS = 3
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


def run() -> BenchResult:
    sc = default_scenario(0)
    world = sc.world()
    ugv = sc.ugvs[0].ugv()
    T = ugv.T_world_lidar
    spheres = [mav_sphere(np.array([m.x, m.y, m.hover_height_m]), m.body_radius_m, m.id)
               for m in sc.mavs]
    rows: list[dict[str, object]] = []
    summary: dict[str, object] = {}

    for n in (10_000, 100_000):
        rng = np.random.default_rng(0)
        t_vec = _best(lambda n=n, rng=rng: sc.lidar.scan(world, T, 0.0, n, rng, spheres))
        _, d_s = sc.lidar.beam_directions(0.0, n)
        d_w = d_s @ T[:3, :3].T
        o = np.broadcast_to(T[:3, 3], d_w.shape)
        sub = slice(0, BASELINE_RAYS)
        t_py = _best(lambda o=o, d_w=d_w, sub=sub: _python_raycast(world, o[sub], d_w[sub], 90.0), 1)
        ref = _python_raycast(world, o[sub], d_w[sub], 90.0)
        got = raycast(world, o[sub], d_w[sub], 90.0)
        agree = bool(np.allclose(np.nan_to_num(ref, posinf=-1), np.nan_to_num(got, posinf=-1)))
        t_py_full = t_py * n / BASELINE_RAYS
        rows.append({"case": f"livox scan {n // 1000}k beams", "time_s": t_vec,
                     "rays_per_s": n / t_vec, "baseline_s": t_py_full,
                     "speedup": t_py_full / t_vec, "check": "same distances" if agree else "MISMATCH"})
        summary[f"scan_{n // 1000}k_s"] = t_vec
        summary[f"scan_{n // 1000}k_speedup_vs_python"] = t_py_full / t_vec

    hover = MavState(0.0, np.array([3.5, 1.2, 1.0]), 0.0, np.zeros(3))
    for w, h in ((424, 240), (848, 480)):
        cam = sc.camera.model_copy(update={"width": w, "height": h})
        rng = np.random.default_rng(0)
        t = _best(lambda cam=cam, rng=rng: cam.capture(world, hover.T_world_cam(), rng, spheres))
        rows.append({"case": f"depth {w}x{h}", "time_s": t, "rays_per_s": w * h / t,
                     "baseline_s": "", "speedup": "", "check": ""})
        summary[f"depth_{w}x{h}_s"] = t

    for scen in (sc, large_scenario(0)):
        wld = scen.world()
        pos = scen.initial_positions_xyz()
        rng = np.random.default_rng(0)
        t = _best(lambda scen=scen, wld=wld, pos=pos, rng=rng: scen.uwb.measure(wld, pos, 0.0, rng))
        n_pairs = len(pos) * (len(pos) - 1) // 2
        rows.append({"case": f"uwb epoch {scen.name} ({len(pos)} nodes, {n_pairs} pairs)",
                     "time_s": t, "rays_per_s": n_pairs / t, "baseline_s": "", "speedup": "",
                     "check": ""})
        summary[f"uwb_epoch_{scen.name}_s"] = t

    summary["target_scan_100k_under_1s"] = bool(summary["scan_100k_s"] < 1.0)  # type: ignore[operator]
    return BenchResult(
        name="sim",
        columns=["case", "time_s", "rays_per_s", "baseline_s", "speedup", "check"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
