"""Ranging-graph health: connectivity + rigidity eigenvalue, fast path vs dense eigvalsh.

Protocol: N = 20, 200, 1000, 5000 nodes uniform in a sqrt(N) x sqrt(N) m square (unit
density), each joined to its 5 nearest neighbours (symmetric union: mean degree about 6,
i.e. about 3N edges). For each N the first seed (0, 1, ...) whose graph is generically
rigid (pebble game) is used, so the eigenvalue is a real positive number, not a zero mode
that a solver might find cheaply.

Timed task ("health"): ``is_connected`` + ``algebraic_connectivity`` + ``rigidity_eigenvalue``
(W = I, rows p_i - p_j), from positions and edges. Fast path: the library's ``auto``
method (dense eigvalsh up to 130 nodes for the rigidity eigenvalue and 250 for lambda_2,
the measured crossovers; above that the exact pseudo-inverse Lanczos solver on the
grounded matrix, sparse LU). Baseline, same run, same inputs: the same
combinatorial check and the same sparse assembly, then ``numpy.linalg.eigvalsh`` on the
dense Laplacian and on the dense ``R^T R`` (2N x 2N). Median of ``repeats`` runs each. The
dense baseline is skipped at N = 5000 (a 10000 x 10000 eigvalsh, minutes on this machine);
its time there is an n^3 extrapolation from N = 1000, marked as such. The values must agree
to rel 1e-6 (abs 1e-12). Also timed: the (2,3) pebble game alone and with rigid
components (pure Python). Wall time and process CPU time are both reported: on a shared
machine the CPU time is the one-core cost; the 1-minute load average is recorded. Sparse solvers (SuperLU, ARPACK) run on one core. Run with
``OPENBLAS_NUM_THREADS=1`` for the one-core target (the summary records the setting); with
more BLAS threads on a loaded machine the dense baseline can get slower, not faster.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from benchmarks._common import BenchResult, time_calls
from covis.graph import (
    algebraic_connectivity,
    is_connected,
    laplacian,
    pebble_game,
    rigidity_eigenvalue,
    rigidity_gram,
)

SIZES = (20, 200, 1000, 5000)
K_NEIGHBOURS = 5
DENSE_MAX_N = 1000
TARGET_N = 1000
TARGET_MS = 50.0


def knn_graph(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 2) and the symmetric k-NN edge list (E, 2), i < j."""
    p = rng.uniform(0.0, np.sqrt(n), size=(n, 2))
    k = min(K_NEIGHBOURS, n - 1)
    _, idx = cKDTree(p).query(p, k=k + 1)
    pairs = np.stack([np.repeat(np.arange(n), k), idx[:, 1:].reshape(-1)], axis=1)
    return p, np.unique(np.sort(pairs, axis=1), axis=0).astype(np.int64)


def rigid_instance(n: int) -> tuple[int, np.ndarray, np.ndarray]:
    for seed in range(100):
        p, e = knn_graph(n, np.random.default_rng(seed))
        if pebble_game(n, e, components=False).generically_rigid:
            return seed, p, e
    raise RuntimeError(f"no rigid k-NN instance for N={n}")


def _median_ms(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Median wall-clock time (ms) and the last result."""
    t = time_calls(fn, repeats)
    return 1e3 * t.median_s, t.result


def _median_cpu_ms(fn: Callable[[], Any], repeats: int) -> float:
    """Median process CPU time (ms): the one-core cost, robust to other load."""
    return 1e3 * time_calls(fn, repeats, clock=time.process_time).median_s


def fast_health(p: np.ndarray, e: np.ndarray) -> tuple[bool, float, float]:
    n = len(p)
    return is_connected(n, e), algebraic_connectivity(n, e), rigidity_eigenvalue(p, e)


def dense_health(p: np.ndarray, e: np.ndarray) -> tuple[bool, float, float]:
    n = len(p)
    connected = is_connected(n, e)
    lam2 = float(np.linalg.eigvalsh(laplacian(n, e).toarray())[1]) if connected else 0.0
    lam4 = float(np.linalg.eigvalsh(rigidity_gram(p, e).toarray())[3])
    return connected, lam2, lam4


def _agree(a: float, b: float) -> bool:
    return abs(a - b) <= max(1e-12, 1e-6 * abs(b))


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    dense_1000_ms: float | None = None
    for n in SIZES:
        seed, p, e = rigid_instance(n)
        repeats = 15 if n <= 200 else (7 if n <= 1000 else 5)
        fast_health(p, e)  # warm-up (imports, first-call overheads)
        fast_ms, (conn, lam2, lam4) = _median_ms(lambda p=p, e=e: fast_health(p, e), repeats)
        fast_cpu_ms = _median_cpu_ms(lambda p=p, e=e: fast_health(p, e), repeats)
        conn_ms, _ = _median_ms(
            lambda p=p, e=e: (is_connected(len(p), e), algebraic_connectivity(len(p), e)), repeats
        )
        rig_ms, _ = _median_ms(lambda p=p, e=e: rigidity_eigenvalue(p, e), repeats)
        peb_ms, _ = _median_ms(lambda n=n, e=e: pebble_game(n, e, components=False),
                               3 if n >= 1000 else repeats)
        comp_ms, res = _median_ms(lambda n=n, e=e: pebble_game(n, e), 3 if n >= 1000 else repeats)
        row: dict[str, Any] = {
            "N": n,
            "edges": len(e),
            "mean_degree": round(2 * len(e) / n, 2),
            "seed": seed,
            "fast_ms": fast_ms,
            "fast_cpu_ms": fast_cpu_ms,
            "conn_ms": conn_ms,
            "lambda4_ms": rig_ms,
            "lambda2": lam2,
            "lambda4": lam4,
            "pebble_ms": peb_ms,
            "pebble+comp_ms": comp_ms,
            "n_components": len(res.components or []),
        }
        if n <= DENSE_MAX_N:
            dense_ms, (dconn, dlam2, dlam4) = _median_ms(
                lambda p=p, e=e: dense_health(p, e), 3 if n >= 1000 else repeats
            )
            row["dense_ms"] = dense_ms
            row["dense_cpu_ms"] = _median_cpu_ms(lambda p=p, e=e: dense_health(p, e),
                                                 3 if n >= 1000 else repeats)
            row["ratio"] = dense_ms / fast_ms
            row["cpu_ratio"] = row["dense_cpu_ms"] / fast_cpu_ms
            row["agree"] = bool(conn == dconn and _agree(lam2, dlam2) and _agree(lam4, dlam4))
            row["max_rel_diff"] = max(abs(lam2 - dlam2) / dlam2, abs(lam4 - dlam4) / dlam4)
            if n == 1000:
                dense_1000_ms = dense_ms
        else:
            est = dense_1000_ms * (n / 1000) ** 3 if dense_1000_ms else float("nan")
            row["dense_ms"] = f"skip ~{est / 1e3:.0f}s est"
            row["dense_ms_estimate"] = est
            row["ratio"] = f"~{est / fast_ms:.0f} est"
            row["agree"] = "n/a"
        rows.append(row)
    target_row = next(r for r in rows if r["N"] == TARGET_N)
    summary = {
        "target": f"N={TARGET_N} connectivity + rigidity eigenvalue < {TARGET_MS:.0f} ms",
        "target_wall_ms": target_row["fast_ms"],
        "target_cpu_ms": target_row["fast_cpu_ms"],
        "target_met_wall": bool(target_row["fast_ms"] < TARGET_MS),
        "target_met_cpu": bool(target_row["fast_cpu_ms"] < TARGET_MS),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "all_agree": all(r["agree"] in (True, "n/a") for r in rows),
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
    }
    return BenchResult(
        name="graph",
        columns=["N", "edges", "seed", "fast_ms", "fast_cpu_ms", "dense_ms", "ratio",
                 "cpu_ratio", "agree", "lambda4", "pebble_ms", "pebble+comp_ms"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
