"""Dubins path lengths: pairs per second against the implementations a user would pick.

Protocol: random configuration pairs (positions uniform in a 10 m x 10 m square,
headings uniform), rho = 1 m, seed 0; one kernel thread (``pin_threads``). Timed
interleaved (A, B, C, ... repeated ``ROUNDS`` times, one warm-up call each, so numba
compiles before timing); medians, spread (min-max) and the paired ratio (median over
rounds of the per-round time ratio) are reported.

- ``dubins_lengths``: covis, compiled kernel (numba, one thread, branch-free on unit-stride
  columns so that LLVM vectorizes it: inline polynomial sin/cos/atan2, all six words,
  selects), 2,000,000 pairs.
- numba loop (the peer): the textbook closed forms (all six words, ``math`` calls, one
  pair at a time) compiled with ``numba.njit``, same 2,000,000 pairs.
- ``dubins`` C library (Andrew Walker's), ``dubins.shortest_path(q0, q1, rho)
  .path_length()`` once per pair from Python, first 200,000 pairs (skipped if the
  package is not installed: its 2018 sdist does not build on Python 3.11, so the
  ``bench`` extra leaves it out).
- numpy: covis's vectorized kernel (``dubins_lengths_numpy``), 2,000,000 pairs.
- plain-Python loop: the textbook loop uncompiled, first 20,000 pairs (extra row).

All answers are checked against ``dubins_lengths``: max abs difference (must be < 1e-6).
Also the pairs/s inside DTSPN-sized cost matrices (64 x 64 per region pair, 29 pairs).
Goal (issue 15): covis >= 2x the numba loop.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from benchmarks._common import BenchResult, load_avg, paired_ratio, time_interleaved
from covis.planning.dubins import dubins_lengths, dubins_lengths_numpy

ROUNDS = 7
N_PAIRS = 2_000_000
N_C_LIB = 200_000
N_PY = 20_000
TWO_PI = 2.0 * math.pi
C_LIB_MISSING = ("row skipped: `dubins` not installed (its 1.0.1 sdist does not build on "
                 "Python >= 3.11: the shipped C includes longintrepr.h, the .pyx lacks its "
                 "core.pxd)")


def _mod(a: float) -> float:
    return a - TWO_PI * math.floor(a / TWO_PI)


def _textbook_length(x0: float, y0: float, t0: float, x1: float, y1: float, t1: float,
                     rho: float) -> float:
    """The six words one after the other, scalar ``math`` calls (what a user writes)."""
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


def _numba_loop() -> Any:
    """The textbook loop compiled with numba (the peer)."""
    import numba

    mod = numba.njit(_mod)
    g = dict(_textbook_length.__globals__, _mod=mod)
    scalar = numba.njit(type(_textbook_length)(_textbook_length.__code__, g))

    @numba.njit
    def loop(q0: np.ndarray, q1: np.ndarray, rho: float) -> np.ndarray:
        out = np.empty(q0.shape[0])
        for k in range(q0.shape[0]):
            out[k] = scalar(q0[k, 0], q0[k, 1], q0[k, 2], q1[k, 0], q1[k, 1], q1[k, 2], rho)
        return out

    return loop


def _c_library() -> Any:
    try:
        import dubins
    except ImportError:
        return None

    def loop(q0: list[tuple[float, ...]], q1: list[tuple[float, ...]], rho: float
             ) -> np.ndarray:
        sp = dubins.shortest_path
        return np.array([sp(a, b, rho).path_length() for a, b in zip(q0, q1, strict=True)])

    return loop


def run() -> BenchResult:
    rng = np.random.default_rng(0)
    rho = 1.0
    q0 = np.c_[rng.uniform(0, 10, (N_PAIRS, 2)), rng.uniform(0, TWO_PI, N_PAIRS)]
    q1 = np.c_[rng.uniform(0, 10, (N_PAIRS, 2)), rng.uniform(0, TWO_PI, N_PAIRS)]
    numba_loop = _numba_loop()
    c_lib = _c_library()
    c0 = [tuple(r) for r in q0[:N_C_LIB].tolist()]
    c1 = [tuple(r) for r in q1[:N_C_LIB].tolist()]
    py_rows = np.c_[q0[:N_PY], q1[:N_PY]].tolist()

    fns: dict[str, Any] = {
        "covis": lambda: dubins_lengths(q0, q1, rho)[0],
        "numba": lambda: numba_loop(q0, q1, rho),
        "numpy": lambda: dubins_lengths_numpy(q0, q1, rho)[0],
    }
    if c_lib is not None:
        fns["c_lib"] = lambda: c_lib(c0, c1, rho)
    series = time_interleaved(fns, ROUNDS)
    py = time_interleaved({"py": lambda: np.array([_textbook_length(*r, rho) for r in py_rows])},
                          1, warmup=0)["py"]
    ref = series["covis"].result
    n_of = {"covis": N_PAIRS, "numba": N_PAIRS, "numpy": N_PAIRS, "c_lib": N_C_LIB}
    label = {"covis": "covis dubins_lengths (compiled)", "numba": "numba-compiled loop (peer)",
             "numpy": "covis dubins_lengths_numpy", "c_lib": "dubins C library, 1 call/pair"}
    rate = {k: n_of[k] / s.median_s for k, s in series.items()}
    rows: list[dict[str, Any]] = []
    diffs: dict[str, float] = {}
    for k, s in series.items():
        diffs[k] = float(np.max(np.abs(s.result - ref[: n_of[k]])))
        # paired ratio per pair: time_k / n_k over time_covis / n_covis, per round
        per_pair = paired_ratio(s, series["covis"]) * N_PAIRS / n_of[k]
        rows.append({"method": label[k], "pairs": n_of[k], "median_s": s.median_s,
                     "spread": s.spread(1.0, "s"), "M_pairs_per_s": rate[k] / 1e6,
                     "covis_speedup": per_pair, "max_abs_diff_m": diffs[k]})
    diffs["python"] = float(np.max(np.abs(py.result - ref[:N_PY])))
    rows.append({"method": "plain-Python loop (extra)", "pairs": N_PY, "median_s": py.median_s,
                 "spread": "1 run", "M_pairs_per_s": N_PY / py.median_s / 1e6,
                 "covis_speedup": rate["covis"] / (N_PY / py.median_s),
                 "max_abs_diff_m": diffs["python"]})

    # DTSPN-shaped workload: all pairs between two 64-sample layers, 30 layers
    layers = np.c_[rng.uniform(0, 10, (30 * 64, 2)), rng.uniform(0, TWO_PI, 30 * 64)]
    layers = layers.reshape(30, 64, 3)
    a = np.repeat(layers[:-1], 64, axis=1).reshape(-1, 3)
    b = np.tile(layers[1:], (1, 64, 1)).reshape(-1, 3)
    mat = time_interleaved({"covis": lambda: dubins_lengths(a, b, rho),
                            "numba": lambda: numba_loop(a, b, rho)}, ROUNDS)
    rows.append({"method": "DTSPN layer matrices, covis", "pairs": a.shape[0],
                 "median_s": mat["covis"].median_s, "spread": mat["covis"].spread(1.0, "s"),
                 "M_pairs_per_s": a.shape[0] / mat["covis"].median_s / 1e6,
                 "covis_speedup": paired_ratio(mat["numba"], mat["covis"]),
                 "max_abs_diff_m": float(np.max(np.abs(mat["numba"].result
                                                       - mat["covis"].result[0])))})
    speedup = paired_ratio(series["numba"], series["covis"])
    summary: dict[str, Any] = {
        "covis_M_pairs_per_s": rate["covis"] / 1e6,
        "numba_loop_M_pairs_per_s": rate["numba"] / 1e6,
        "numpy_M_pairs_per_s": rate["numpy"] / 1e6,
        "c_library_M_pairs_per_s": rate.get("c_lib", float("nan")) / 1e6,
        "speedup_vs_numba_loop": speedup,
        "speedup_vs_c_library": (paired_ratio(series["c_lib"], series["covis"]) * N_PAIRS
                                 / N_C_LIB) if "c_lib" in series else C_LIB_MISSING,
        "goal_2x_numba_met": bool(speedup >= 2.0),
        "answers_agree_1e-6": bool(max(diffs.values()) < 1e-6),
        "load_avg": load_avg(),
    }
    return BenchResult(
        name="dubins",
        columns=["method", "pairs", "median_s", "spread", "M_pairs_per_s", "covis_speedup",
                 "max_abs_diff_m"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
