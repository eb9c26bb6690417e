"""Dubins path lengths: vectorized throughput against a plain-Python loop.

Protocol: random configuration pairs (positions uniform in a 10 m x 10 m square,
headings uniform), rho = 1 m, seed 0. The vectorized ``dubins_lengths`` is timed on
2,000,000 pairs (best of ``REPEATS`` runs, one process, numpy single-threaded
kernels); the baseline is a scalar implementation of the same closed forms with the
``math`` module, one pair at a time in a Python loop, timed on the first 20,000
pairs of the same set. Both are checked to agree (max abs difference reported).
Also the pairs/s inside DTSPN-sized cost matrices (64 x 64 per region pair).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from benchmarks._common import BenchResult, time_calls
from covis.planning.dubins import dubins_lengths

REPEATS = 3
N_PAIRS = 2_000_000
N_BASELINE = 20_000
TWO_PI = 2.0 * math.pi


def _best(fn: Callable[[], object], repeats: int = REPEATS) -> float:
    return time_calls(fn, repeats).best_s


def _mod(a: float) -> float:
    return a - TWO_PI * math.floor(a / TWO_PI)


def _python_length(x0: float, y0: float, t0: float, x1: float, y1: float, t1: float,
                   rho: float) -> float:
    """Baseline: the six words one after the other, scalar ``math`` calls."""
    dx, dy = x1 - x0, y1 - y0
    d = math.hypot(dx, dy) / rho
    th = math.atan2(dy, dx)
    a, b = _mod(t0 - th), _mod(t1 - th)
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    best = math.inf
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if p2 >= 0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        best = min(best, _mod(tmp - a) + math.sqrt(p2) + _mod(b - tmp))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if p2 >= 0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        best = min(best, _mod(a - tmp) + math.sqrt(p2) + _mod(tmp - b))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        best = min(best, _mod(tmp - a) + p + _mod(tmp - b))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        best = min(best, _mod(a - tmp) + p + _mod(b - tmp))
    c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(c) <= 1:
        phi = math.atan2(ca - cb, d - sa + sb)
        p = TWO_PI - math.acos(c)
        t = _mod(a - phi + p / 2)
        best = min(best, t + p + _mod(a - b - t + p))
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(c) <= 1:
        phi = math.atan2(ca - cb, d + sa - sb)
        p = TWO_PI - math.acos(c)
        t = _mod(-a - phi + p / 2)
        best = min(best, t + p + _mod(b - a - t + p))
    return best * rho


def run() -> BenchResult:
    rng = np.random.default_rng(0)
    rho = 1.0
    q0 = np.c_[rng.uniform(0, 10, (N_PAIRS, 2)), rng.uniform(0, TWO_PI, N_PAIRS)]
    q1 = np.c_[rng.uniform(0, 10, (N_PAIRS, 2)), rng.uniform(0, TWO_PI, N_PAIRS)]

    t_vec = _best(lambda: dubins_lengths(q0, q1, rho))
    lengths, _ = dubins_lengths(q0, q1, rho)

    base = np.c_[q0[:N_BASELINE], q1[:N_BASELINE]].tolist()
    out: list[float] = []

    def loop() -> None:
        out.clear()
        out.extend(_python_length(*row, rho) for row in base)

    t_py = _best(loop, repeats=1)
    max_diff = float(np.max(np.abs(np.array(out) - lengths[:N_BASELINE])))

    # DTSPN-shaped workload: all pairs between two 64-sample layers, 30 layers
    layers = np.c_[rng.uniform(0, 10, (30 * 64, 2)), rng.uniform(0, TWO_PI, 30 * 64)]
    layers = layers.reshape(30, 64, 3)
    a = np.repeat(layers[:-1], 64, axis=1).reshape(-1, 3)
    b = np.tile(layers[1:], (1, 64, 1)).reshape(-1, 3)
    t_mat = _best(lambda: dubins_lengths(a, b, rho))

    vec_rate = N_PAIRS / t_vec
    py_rate = N_BASELINE / t_py
    rows = [
        {"method": "dubins_lengths (numpy)", "pairs": N_PAIRS, "seconds": t_vec,
         "pairs_per_s": vec_rate},
        {"method": "plain-Python loop (math)", "pairs": N_BASELINE, "seconds": t_py,
         "pairs_per_s": py_rate},
        {"method": "DTSPN layer matrices (numpy)", "pairs": a.shape[0], "seconds": t_mat,
         "pairs_per_s": a.shape[0] / t_mat},
    ]
    return BenchResult(
        name="dubins",
        columns=["method", "pairs", "seconds", "pairs_per_s"],
        rows=rows,
        summary={
            "vectorized_pairs_per_s": vec_rate,
            "python_loop_pairs_per_s": py_rate,
            "speedup_vs_python_loop": vec_rate / py_rate,
            "target_pairs_per_s": 2_000_000,
            "target_met": bool(vec_rate > 2_000_000),
            "max_abs_diff_vs_loop_m": max_diff,
        },
        protocol=__doc__ or "",
    )
