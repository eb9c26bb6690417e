"""Rigidity-aware UWB ranging schedule: which pairs to range in each localization cycle.

Two-way ranging shares one radio channel, so a cycle at ``rate_hz`` can range at most
``budget_ranges_per_s / rate_hz`` pairs (repeats allowed). :func:`plan_schedule` picks them
from the candidate pairs (those within radio range) to make every cycle's graph rigid and
its anchor-free Cramer-Rao bound small (A-optimal design: ``trace(pinv(F))`` with
``F = sum_k c_k / sigma_k^2 r_k r_k^T`` over the unit rigidity rows, ``c_k`` the number of
exchanges of pair k):

1. Rigid basis: greedy on ``trace((F + eps P)^+)`` (``P`` projects out the trivial
   motions), restricted to pairs independent in the rigidity matroid (incremental (2,3)
   pebble game; in space, see below), until the rank is 2N - 3 (3N - 6). A dependent pair stays dependent, so this
   always ends with a generically rigid cycle when the candidate graph is rigid.
2. Remaining exchanges: greedy on the exact ``trace(pinv(F))``, repeats allowed. Adding one
   exchange of row ``r`` with weight ``w`` lowers the trace by ``w r^T Z^2 r / (1 + w r^T Z r)``
   (Sherman-Morrison, ``Z = pinv(F)``); ``Z``, ``Z^2`` and the two quadratic forms of every
   candidate are updated in O(n^2 + E) per pick.
3. Refresh (``previous=``): the previous cycles, re-weighted at the new positions,
   improved by exchange swaps (drop the copy whose loss ``w r^T Z^2 r / (1 - w r^T Z r)``
   is smallest, add the best gain) while that lowers the trace; a cold solve when the
   old cycle is no longer rigid or lost pairs.

In the plane, independence in step 1 is the generic one (the pebble game); in space (no
combinatorial test exists) it is the numerical independence of the unit rows at the given
positions, so the basis has 3N - 6 rows and is infinitesimally rigid there. Positions are
the current estimate, never the truth.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack as lapack

from covis.errors import GraphError
from covis.graph._validate import (
    FloatArray,
    IntArray,
    check_edges,
    check_positions,
    check_sigmas,
)
from covis.graph.crlb import crlb_anchor_free
from covis.graph.pebble import _Game
from covis.graph.rigidity import expected_rank, rigidity_eigenvalue, trivial_motions

__all__ = [
    "RangingSchedule",
    "ScheduleQuality",
    "auto_rate_hz",
    "counts_of",
    "cycle_quality",
    "cycles_per_second",
    "plan_schedule",
    "random_cycles",
    "round_robin_cycles",
    "schedule_quality",
]

_EPS_REL = 1e-3
_ROW_TOL = 1e-6
"""A unit rigidity row is independent of the kept ones above this distance from their span."""
_MAX_SWAPS = 2
"""Swaps per cycle and refresh: each refresh improves a little more (anytime)."""


@dataclass(frozen=True)
class ScheduleQuality:
    """Rigidity eigenvalue (W = exchange counts, rows p_i - p_j) and team CRLB of a graph.

    ``crlb_team_rmse_m`` is the RMS over nodes of the anchor-free per-node bound (m), None
    when the graph is not infinitesimally rigid (unbounded).
    """

    rigidity_eigenvalue: float
    crlb_team_rmse_m: float | None
    infinitesimally_rigid: bool


@dataclass(frozen=True, eq=False)
class RangingSchedule:
    """The exchanges of one second: ``cycles[c]`` lists candidate-edge indices (repeats
    allowed, at most ``pairs_per_cycle = floor(budget_ranges_per_s / rate_hz)`` of them),
    cycle c of ``len(cycles) = ceil(rate_hz)``; the sequence repeats every second.
    """

    rate_hz: float
    budget_ranges_per_s: float
    pairs_per_cycle: int
    cycles: tuple[tuple[int, ...], ...]
    swaps: int = 0


def _unit_rows(p: FloatArray, e: IntArray) -> tuple[npt.NDArray[np.intp], FloatArray]:
    """Coordinate indices (E, 2d) and values (E, 2d) of the unit rigidity rows."""
    d = p.shape[1]
    diff = p[e[:, 0]] - p[e[:, 1]]
    length = np.linalg.norm(diff, axis=1)
    if np.any(length == 0.0):
        k = int(np.flatnonzero(length == 0.0)[0])
        raise GraphError(f"candidate pair {k} joins coincident positions")
    u = diff / length[:, None]
    a = np.arange(d)
    idx = np.concatenate([d * e[:, :1] + a, d * e[:, 1:] + a], axis=1).astype(np.intp)
    return idx, np.concatenate([u, -u], axis=1)


class _Design:
    """``Z = (F + eps P)^+`` with the quadratic forms ``r^T Z r``, ``r^T Z^2 r`` of every row.

    ``(F + eps P + T T^T)^{-1} = Z + T T^T`` because ``F T = 0`` and ``P T = 0``.
    """

    def __init__(self, fim: FloatArray, t: FloatArray, eps: float,
                 idx: npt.NDArray[np.intp], vals: FloatArray, w: FloatArray) -> None:
        tt = t @ t.T
        shifted = fim + tt if eps == 0.0 else fim + eps * (np.eye(fim.shape[0]) - tt) + tt
        self.z = _spd_inverse(shifted) - tt
        self.z = 0.5 * (self.z + self.z.T)
        self.idx, self.vals, self.w = idx, vals, w
        self.q1 = self._forms(self.z)
        self.q2 = self._forms(self.z @ self.z)

    def _forms(self, m: FloatArray) -> FloatArray:
        sub = m[self.idx[:, :, None], self.idx[:, None, :]]
        out: FloatArray = np.einsum("ka,kab,kb->k", self.vals, sub, self.vals)
        return out

    def gains(self) -> FloatArray:
        out: FloatArray = self.w * self.q2 / (1.0 + self.w * self.q1)
        return out

    def losses(self) -> FloatArray:
        """Trace increase when one exchange of each candidate is removed (inf: breaks rank)."""
        lev = self.w * self.q1
        with np.errstate(divide="ignore", invalid="ignore"):
            out: FloatArray = np.where(lev < 1.0 - 1e-9, self.w * self.q2 / (1.0 - lev), np.inf)
        return out

    def update(self, k: int, sign: float) -> None:
        """Add (sign = +1) or remove (-1) one exchange of candidate k (Sherman-Morrison)."""
        i, r, w = self.idx[k], self.vals[k], sign * self.w[k]
        u = self.z[:, i] @ r
        v = self.z @ u  # Z^2 r
        beta = w / (1.0 + w * float(r @ u[i]))
        uu = float(u @ u)
        self.z -= beta * np.outer(u, u)
        ru = np.einsum("ka,ka->k", self.vals, u[self.idx])
        rv = np.einsum("ka,ka->k", self.vals, v[self.idx])
        self.q1 -= beta * ru**2
        self.q2 += -2.0 * beta * ru * rv + beta**2 * uu * ru**2


def _spd_inverse(a: FloatArray) -> FloatArray:
    """Inverse of a symmetric positive definite matrix (Cholesky; LU if that fails)."""
    c, info = lapack.dpotrf(a, lower=False, clean=False)
    if info == 0:
        inv, info = lapack.dpotri(c, lower=False)
        if info == 0:
            upper = np.triu(inv)
            out: FloatArray = upper + np.triu(upper, 1).T
            return out
    full: FloatArray = np.asarray(np.linalg.inv(a), dtype=np.float64)
    return full


def _rigid(fim: FloatArray, t: FloatArray) -> bool:
    """Is ``F`` positive definite beyond the trivial motions (Cholesky of ``F + T T^T``)?"""
    shifted = fim + t @ t.T
    chol, info = lapack.dpotrf(shifted, lower=False, clean=False)
    if info != 0:
        return False
    diag = np.diagonal(chol) ** 2
    return bool(diag.min() > 1e-10 * float(np.diagonal(shifted).max()))


def _fim(n_coords: int, idx: npt.NDArray[np.intp], vals: FloatArray, weights: FloatArray,
         counts: npt.NDArray[np.float64]) -> FloatArray:
    """Dense ``sum_k counts_k w_k r_k r_k^T`` over the candidates ranged at least once."""
    used = np.flatnonzero(counts)
    wk = weights[used] * counts[used]
    v, ix = vals[used], idx[used]
    outer = wk[:, None, None] * v[:, :, None] * v[:, None, :]
    flat = (ix[:, :, None] * n_coords + ix[:, None, :]).reshape(-1)
    fim = np.bincount(flat, weights=outer.reshape(-1), minlength=n_coords * n_coords)
    out: FloatArray = np.asarray(fim, dtype=np.float64).reshape(n_coords, n_coords)
    return out


def cycle_quality(positions: npt.ArrayLike, edges: npt.ArrayLike, sigmas_m: npt.ArrayLike,
                  counts: npt.ArrayLike) -> ScheduleQuality:
    """:class:`ScheduleQuality` of ranging candidate k ``counts[k]`` times (may be fractional)."""
    p = check_positions(positions)
    n = p.shape[0]
    e = check_edges(n, edges)
    s = check_sigmas(sigmas_m, e.shape[0])
    c = np.asarray(counts, dtype=np.float64).reshape(-1)
    used = c > 0
    if not used.any() or n < 2:
        return ScheduleQuality(0.0, None, False)
    eu, cu, su = e[used], c[used], s[used]
    lam4 = rigidity_eigenvalue(p, eu, weights=cu)
    per = crlb_anchor_free(p, eu, su / np.sqrt(cu))
    rigid = bool(np.all(np.isfinite(per)))
    crlb = float(np.sqrt(np.mean(per**2))) if rigid else None
    return ScheduleQuality(float(lam4), crlb, rigid)


def auto_rate_hz(n_nodes: int, budget_ranges_per_s: float, dim: int = 2) -> float:
    """Highest rate (0.1 Hz steps) whose cycle still holds the pairs of a minimally rigid
    graph: 2N - 3 in the plane, 3N - 6 in space (``dim``)."""
    need = max(expected_rank(n_nodes, dim), 1)
    rate = math.floor(10.0 * budget_ranges_per_s / need + 1e-9) / 10.0
    if rate <= 0.0:
        raise GraphError(f"a budget of {budget_ranges_per_s:g} ranges/s cannot hold one rigid "
                         f"cycle of {need} pairs per second")
    return rate


def cycles_per_second(rate_hz: float) -> int:
    """Distinct cycles in one second of a schedule at ``rate_hz`` (at least one)."""
    return max(1, math.ceil(rate_hz - 1e-9))


def plan_schedule(
    positions: npt.ArrayLike,
    edges: npt.ArrayLike,
    sigmas_m: npt.ArrayLike,
    budget_ranges_per_s: float,
    rate_hz: float,
    *,
    previous: RangingSchedule | None = None,
) -> RangingSchedule:
    """Choose one second of cycles (see the module docstring); GraphError if impossible.

    ``edges`` are the candidate pairs (within radio range) with per-pair ``sigmas_m``
    (scalar or (E,)); ``previous`` warm-starts from an earlier schedule on the same
    candidate list (same order, same rate).
    """
    p = check_positions(positions)
    n, d = p.shape
    e = check_edges(n, edges)
    s = check_sigmas(sigmas_m, e.shape[0])
    if not (math.isfinite(budget_ranges_per_s) and budget_ranges_per_s > 0):
        raise GraphError(f"budget must be a finite number > 0, got {budget_ranges_per_s!r}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise GraphError(f"rate must be a finite number > 0, got {rate_hz!r}")
    m = math.floor(budget_ranges_per_s / rate_hz + 1e-9)
    if n < d + 1:
        raise GraphError(f"a rigid ranging graph in dim {d} needs at least {d + 1} nodes, "
                         f"got {n}")
    need = expected_rank(n, d)
    if m < need:
        raise GraphError(f"{m} exchanges per cycle (budget {budget_ranges_per_s:g}/s at "
                         f"{rate_hz:g} Hz) cannot make {n} nodes rigid (needs {need})")
    idx, vals = _unit_rows(p, e)
    w = 1.0 / s**2
    t = np.linalg.qr(trivial_motions(p))[0]
    n_cycles = cycles_per_second(rate_hz)
    if (previous is not None and len(previous.cycles) == n_cycles
            and previous.pairs_per_cycle == m
            and all(len(c) and max(c) < e.shape[0] for c in previous.cycles)):
        warm = _refresh(previous, d * n, t, idx, vals, w)
        if warm is not None:
            cycles, swaps = warm
            return RangingSchedule(float(rate_hz), float(budget_ranges_per_s), m, cycles, swaps)
    cycles = _cold(n, d, e, m, n_cycles, t, idx, vals, w)
    return RangingSchedule(float(rate_hz), float(budget_ranges_per_s), m, cycles, 0)


def schedule_quality(positions: npt.ArrayLike, edges: npt.ArrayLike,
                     sigmas_m: npt.ArrayLike, cycles: Sequence[Sequence[int]],
                     rate_hz: float) -> tuple[ScheduleQuality, ScheduleQuality]:
    """(worst single cycle, one second) of a sequence of cycles at ``rate_hz``.

    The worst cycle has the largest team CRLB (an unbounded one first); one second is
    ``rate_hz`` cycles, the listed ones weighted equally.
    """
    n_e = np.asarray(edges).reshape(-1, 2).shape[0]
    per = [cycle_quality(positions, edges, sigmas_m, counts_of([c], n_e)) for c in cycles]
    worst = max(per, key=lambda q: (not q.infinitesimally_rigid,
                                    q.crlb_team_rmse_m or 0.0, -q.rigidity_eigenvalue))
    second = cycle_quality(positions, edges, sigmas_m,
                           counts_of(cycles, n_e, rate_hz / max(len(cycles), 1)))
    return worst, second


def _score(cycle: _Design, second: _Design) -> FloatArray:
    """Gain on this cycle's design plus gain on the one-second design, each scaled to 1."""
    g1, g2 = cycle.gains(), second.gains()
    out: FloatArray = g1 / max(float(g1.max()), 1e-300) + g2 / max(float(g2.max()), 1e-300)
    return out


class _PebbleIndependence:
    """Independence in the plane's generic rigidity matroid: the (2,3) pebble game."""

    def __init__(self, n: int) -> None:
        self.game = _Game(n)

    def try_add(self, k: int, u: int, v: int) -> bool:
        if not self.game.gather(u, v, 2, 2):
            return False
        self.game.pebbles[u] -= 1
        self.game.out[u].append(v)
        return True


class _RowIndependence:
    """Independence of unit rigidity rows at the given positions (any dimension): a row is
    kept when its part outside the span of the kept rows exceeds ``_ROW_TOL`` (rows have
    unit length per end); the span is held as an orthonormal basis (modified Gram-Schmidt,
    twice)."""

    def __init__(self, n_coords: int, rank: int, idx: npt.NDArray[np.intp],
                 vals: FloatArray) -> None:
        self.basis = np.zeros((rank, n_coords))
        self.size = 0
        self.idx, self.vals = idx, vals

    def try_add(self, k: int, u: int, v: int) -> bool:
        row = np.zeros(self.basis.shape[1])
        row[self.idx[k]] = self.vals[k]
        q = self.basis[:self.size]
        for _ in range(2):
            row -= q.T @ (q @ row)
        norm = float(np.linalg.norm(row))
        if norm <= _ROW_TOL or self.size == self.basis.shape[0]:
            return False
        self.basis[self.size] = row / norm
        self.size += 1
        return True


def _cold(n: int, d: int, e: IntArray, m: int, n_cycles: int, t: FloatArray,
          idx: npt.NDArray[np.intp], vals: FloatArray,
          w: FloatArray) -> tuple[tuple[int, ...], ...]:
    """Greedy cycles: each one rigid (pebble game in the plane, row independence at the
    positions in space), chosen on its own and the one-second design together (a
    well-conditioned cycle that adds what the second still lacks)."""
    nc = d * n
    n_e = e.shape[0]
    eps = _EPS_REL * float(np.median(w))
    total = np.zeros(n_e)
    second = _Design(np.zeros((nc, nc)), t, eps, idx, vals, w)
    need = expected_rank(n, d)
    cycles: list[tuple[int, ...]] = []
    for c in range(n_cycles):
        counts = np.zeros(n_e)
        cycle = second if c == 0 else _Design(np.zeros((nc, nc)), t, eps, idx, vals, w)
        independent: _PebbleIndependence | _RowIndependence = (
            _PebbleIndependence(n) if d == 2 else _RowIndependence(nc, need, idx, vals))
        usable = np.ones(n_e, dtype=bool)
        rank = 0
        while rank < need:
            score = np.where(usable, _score(cycle, second), -np.inf)
            for k in np.argsort(-score).tolist():
                if not usable[k]:
                    raise GraphError(f"the candidate pairs are not rigid: rank {rank} < "
                                     f"{need}")
                usable[k] = False  # used now, or dependent for good
                if independent.try_add(k, int(e[k, 0]), int(e[k, 1])):
                    counts[k] += 1.0
                    cycle.update(k, 1.0)
                    if cycle is not second:
                        second.update(k, 1.0)
                    rank += 1
                    break
        total += counts
        # rigid now: exact trace(pinv F) for the cycle (and, after the first, the second)
        cycle = _Design(_fim(nc, idx, vals, w, counts), t, 0.0, idx, vals, w)
        if c == 0:
            second = _Design(_fim(nc, idx, vals, w, total), t, 0.0, idx, vals, w)
        for _ in range(m - need):
            k = int(np.argmax(_score(cycle, second)))
            counts[k] += 1.0
            total[k] += 1.0
            cycle.update(k, 1.0)
            second.update(k, 1.0)
        cycles.append(tuple(np.repeat(np.arange(n_e), counts.astype(np.int64)).tolist()))
    return tuple(cycles)


def _refresh(previous: RangingSchedule, nc: int, t: FloatArray, idx: npt.NDArray[np.intp],
             vals: FloatArray, w: FloatArray
             ) -> tuple[tuple[tuple[int, ...], ...], int] | None:
    """Re-weight the previous cycles at the new positions and swap exchanges while the
    one-second trace drops; None (plan afresh) if a cycle is no longer rigid."""
    n_e = idx.shape[0]
    per = [np.bincount(np.asarray(c), minlength=n_e).astype(np.float64)
           for c in previous.cycles]
    for counts in per:
        if not _rigid(_fim(nc, idx, vals, w, counts), t):
            return None
    total = np.sum(per, axis=0)
    design = _Design(_fim(nc, idx, vals, w, total), t, 0.0, idx, vals, w)
    swaps = 0
    for counts in per:
        for _ in range(_MAX_SWAPS):
            # only exchanges beyond a single copy may go (the cycle stays rigid)
            losses = np.where(counts > 1, design.losses(), np.inf)
            out = int(np.argmin(losses))
            if not np.isfinite(losses[out]):
                break
            design.update(out, -1.0)
            gains = design.gains()
            into = int(np.argmax(gains))
            if into == out or gains[into] <= losses[out] * (1.0 + 1e-9):
                design.update(out, 1.0)
                break
            design.update(into, 1.0)
            counts[out] -= 1.0
            counts[into] += 1.0
            swaps += 1
    cycles = tuple(tuple(np.repeat(np.arange(n_e), c.astype(np.int64)).tolist())
                   for c in per)
    return cycles, swaps


def round_robin_cycles(n_edges: int, pairs_per_cycle: int, n_cycles: int) -> list[list[int]]:
    """Every candidate in turn: cycle c ranges candidates ``c*m .. c*m + m - 1`` (mod E)."""
    return [[(c * pairs_per_cycle + j) % n_edges for j in range(pairs_per_cycle)]
            for c in range(n_cycles)]


def random_cycles(rng: np.random.Generator, n_edges: int, pairs_per_cycle: int,
                  n_cycles: int) -> list[list[int]]:
    """Uniformly random candidates (distinct within a cycle when there are enough)."""
    replace = pairs_per_cycle > n_edges
    return [rng.choice(n_edges, size=pairs_per_cycle, replace=replace).tolist()
            for _ in range(n_cycles)]


def counts_of(cycles: Sequence[Sequence[int]], n_edges: int,
              scale: float = 1.0) -> npt.NDArray[np.float64]:
    """Exchange counts per candidate over ``cycles``, times ``scale``."""
    tally = Counter(k for cyc in cycles for k in cyc)
    out = np.zeros(n_edges)
    for k, c in tally.items():
        out[k] = c * scale
    return out

