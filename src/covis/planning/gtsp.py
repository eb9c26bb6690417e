"""(Generalized) asymmetric TSP through LKH (``elkai``), with integer scaling.

LKH works on integer costs: real costs are scaled so that the largest becomes
``_SCALE`` and rounded. The generalized TSP (visit exactly one node per cluster) is
reduced to an ATSP by the Noon-Bean transformation: the nodes of each cluster form
a zero-cost cycle, every arc leaving a cluster is charged the cost from the
*successor* of its tail plus a large constant ``M``. An optimal ATSP tour then
enters each cluster once, runs around its cycle, and the node it entered at is the
one the generalized tour visits.
"""

from __future__ import annotations

import math

import numpy as np

from covis.errors import PlanningError

__all__ = ["solve_atsp", "solve_gtsp"]

_SCALE = 10_000.0


def _lkh(weights: np.ndarray, *, seed: int, time_limit_s: float, runs: int = 1) -> list[int]:
    """Solve the (A)TSP with integer matrix ``weights`` by LKH; returns a node order."""
    from elkai import _elkai  # lazy: the solver is only needed here

    n = weights.shape[0]
    symmetric = bool(np.array_equal(weights, weights.T))
    params = (
        f"RUNS = {runs}\nPROBLEM_FILE = :stdin:\nSEED = {seed}\n"
        f"MAX_TRIALS = {max(10, n)}\nTIME_LIMIT = {max(time_limit_s, 0.01):.3f}\n"
        # no subgradient ascent: candidate sets from the plain costs, half the time at
        # these sizes (tens to a few hundred nodes) for the same tours in our tests
        "SUBGRADIENT = NO\n"
    )
    header = (
        f"TYPE : {'TSP' if symmetric else 'ATSP'}\nDIMENSION : {n}\n"
        "EDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n"
    )
    body = "\n".join(" ".join(map(str, row)) for row in weights.tolist())
    tour = _elkai.solve_problem(params, header + body + "\nEOF\n")
    return [int(t) - 1 for t in tour]


def _to_int(cost: np.ndarray) -> np.ndarray:
    c = np.asarray(cost, dtype=np.float64)
    if not np.all(np.isfinite(c)) or np.any(c < 0):
        raise PlanningError("TSP costs must be finite and non-negative")
    top = float(c.max()) if c.size else 0.0
    scale = _SCALE / top if top > 0 else 1.0
    return np.rint(c * scale).astype(np.int64)


def solve_atsp(cost: np.ndarray, *, seed: int, time_limit_s: float) -> list[int]:
    """Order of all nodes of a (possibly asymmetric) TSP with real costs ``(n, n)``."""
    n = cost.shape[0]
    if n <= 3:
        return list(range(n))
    w = _to_int(cost)
    np.fill_diagonal(w, 0)
    tour = _lkh(w, seed=seed, time_limit_s=time_limit_s)
    if sorted(tour) != list(range(n)):
        raise PlanningError("LKH returned an invalid tour")
    return tour


def solve_gtsp(cost: np.ndarray, clusters: np.ndarray, *, seed: int,
               time_limit_s: float) -> list[int]:
    """Generalized TSP: one node per cluster; returns the visited nodes in tour order.

    ``cost`` is ``(N, N)`` real, ``clusters`` ``(N,)`` cluster ids ``0..K-1``.
    """
    clusters = np.asarray(clusters, dtype=np.int64)
    n = cost.shape[0]
    k = int(clusters.max()) + 1
    if k <= 1:
        return [int(np.flatnonzero(clusters == 0)[0])]
    w = _to_int(cost)
    # successor of each node in its cluster's cycle
    succ = np.empty(n, dtype=np.int64)
    for c in range(k):
        members = np.flatnonzero(clusters == c)
        if members.size == 0:
            raise PlanningError(f"cluster {c} has no nodes")
        succ[members] = np.roll(members, -1)
    big_m = int(w.max()) * k + 1
    nb = w[succ] + big_m
    same = clusters[:, None] == clusters[None, :]
    nb[same] = 4 * big_m * 2  # forbidden inside a cluster, except the cycle arcs
    nb[np.arange(n), succ] = 0
    np.fill_diagonal(nb, 0)
    if n <= 3:
        tour = list(range(n))
    else:
        tour = _lkh(nb, seed=seed, time_limit_s=time_limit_s)
    # rotate to a cluster boundary, then take each cluster's entry node
    cl = clusters[np.asarray(tour)]
    change = np.flatnonzero(cl != np.roll(cl, 1))
    if change.size == 0:
        raise PlanningError("generalized TSP tour stays in one cluster")
    tour = tour[int(change[0]):] + tour[:int(change[0])]
    visited: list[int] = []
    seen: set[int] = set()
    prev = -1
    for node in tour:
        c = int(clusters[node])
        if c != prev and c not in seen:
            visited.append(node)
            seen.add(c)
        prev = c
    if len(visited) != k:
        raise PlanningError("generalized TSP tour misses a cluster")
    return visited


def tour_cost(cost: np.ndarray, tour: list[int]) -> float:
    """Closed-tour cost of a node sequence (for checks)."""
    t = np.asarray(tour)
    return float(cost[t, np.roll(t, -1)].sum()) if t.size else math.nan
