"""Dubins travelling salesman problem with disk neighbourhoods (DTSPN).

Find a short curvature-bounded tour that touches every disk. Each region is visited
at one configuration (x, y, heading). An optimal tour that is not contained in a
disk crosses or touches that disk's boundary, so the visit configurations can be
taken on the boundary: a region is parametrized by its boundary angle ``phi`` and
the heading ``theta``.

Steps of :func:`solve_dtspn`:

1. initial visiting order: generalized TSP over sampled boundary configurations
   (Noon-Bean transform, LKH through ``elkai``), or the Euclidean TSP of the centres
   for large instances;
2. for a fixed order, choose one sampled configuration per region by dynamic
   programming over the layered graph (exact over the samples, vectorized Dubins
   cost tensors), then resample around the choice in shrinking windows and repeat;
3. improve the order with or-opt (move one region to its best insertion with its
   best sample) and 2-opt (reverse a segment, flipping its headings, which keeps the
   inner legs' lengths) moves, each followed by step 2;
4. perturb (random segment reversal / double bridge) and repeat 2-3 while time is left.

The reported length is recomputed as the exact sum of the shortest Dubins paths.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from covis.errors import InputError, PlanningError
from covis.planning.dubins import dubins_lengths
from covis.planning.gtsp import solve_atsp, solve_gtsp

__all__ = ["DtspnTour", "parse_disk_instance", "solve_dtspn", "tour_legs"]

log = logging.getLogger(__name__)

_TWO_PI = 2.0 * math.pi
# Visit points are put at radius * (1 - _INSET) so that rounding never lands outside.
_INSET = 1e-12
JUMPS = 3


@dataclass(frozen=True)
class DtspnTour:
    """A Dubins tour (or open path) through disk regions.

    ``order[k]`` is the region visited ``k``-th and ``configs[k]`` its visit
    configuration ``(x, y, theta)``. With ``start`` the path begins at that fixed
    configuration (and returns to it when ``closed``); without it a closed tour
    returns from the last configuration to the first. ``length`` is the exact sum of
    the shortest Dubins paths (``leg_lengths_m``) along the sequence.
    """

    rho: float
    length: float
    order: list[int]
    configs: np.ndarray
    closed: bool
    start: np.ndarray | None = None
    leg_lengths_m: np.ndarray = field(default_factory=lambda: np.zeros(0))


def tour_legs(
    configs: np.ndarray, rho: float, *, closed: bool, start: np.ndarray | None = None
) -> np.ndarray:
    """Lengths of the Dubins legs along ``[start,] configs[0], ..., configs[-1] [, back]``."""
    seq = np.asarray(configs, dtype=np.float64).reshape(-1, 3)
    if start is not None:
        seq = np.vstack([np.asarray(start, dtype=np.float64)[None, :], seq])
    if seq.shape[0] == 0:
        return np.zeros(0)
    a = seq[:-1]
    b = seq[1:]
    if closed:
        a = np.vstack([a, seq[-1:]])
        b = np.vstack([b, seq[:1]])
    if a.shape[0] == 0:
        return np.zeros(0)
    return dubins_lengths(a, b, rho)[0]


def parse_disk_instance(text: str, *, source: str = "instance") -> tuple[np.ndarray, np.ndarray]:
    """Parse ``x y radius`` lines (blank lines and ``#`` comments ignored).

    Raises :class:`InputError` naming the line for anything that is not three finite
    numbers with a positive radius, or for an instance without regions.
    """
    rows: list[tuple[float, float, float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 3:
            raise InputError(
                f"expected 'x y radius', got {len(parts)} fields: {raw.strip()!r}",
                source=source, field=f"line {lineno}")
        try:
            x, y, r = (float(p) for p in parts)
        except ValueError:
            raise InputError(f"not a number in {raw.strip()!r}", source=source,
                             field=f"line {lineno}") from None
        if not all(math.isfinite(v) for v in (x, y, r)):
            raise InputError(f"non-finite value in {raw.strip()!r}", source=source,
                             field=f"line {lineno}")
        if r <= 0.0:
            raise InputError(f"radius must be positive, got {r!r}", source=source,
                             field=f"line {lineno}")
        rows.append((x, y, r))
    if not rows:
        raise InputError("no regions (expected one 'x y radius' line per disk)", source=source)
    arr = np.array(rows, dtype=np.float64)
    return arr[:, :2].copy(), arr[:, 2].copy()


# --------------------------------------------------------------------------------------
# The problem in boundary coordinates
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Problem:
    centers: np.ndarray  # (n, 2)
    radii: np.ndarray  # (n,) effective (inset) radii
    rho: float
    start: np.ndarray | None
    closed: bool

    def configs(self, regions: np.ndarray, phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Boundary configurations; ``regions`` broadcasts against ``phi`` / ``theta``."""
        c = self.centers[regions]
        r = self.radii[regions]
        out = np.empty((*np.broadcast(phi, theta).shape, 3))
        out[..., 0] = c[..., 0] + r * np.cos(phi)
        out[..., 1] = c[..., 1] + r * np.sin(phi)
        out[..., 2] = np.mod(theta, _TWO_PI)
        return out


@dataclass
class _State:
    """A solution: order plus boundary angle and heading per position in the order."""

    order: np.ndarray  # (n,) region ids
    phi: np.ndarray  # (n,)
    theta: np.ndarray  # (n,)
    length: float

    def copy(self) -> _State:
        return _State(self.order.copy(), self.phi.copy(), self.theta.copy(), self.length)


def _length(prob: _Problem, order: np.ndarray, phi: np.ndarray, theta: np.ndarray) -> float:
    q = prob.configs(order, phi, theta)
    return float(tour_legs(q, prob.rho, closed=prob.closed, start=prob.start).sum())


# --------------------------------------------------------------------------------------
# Step 2: best sample per region for a fixed order (layered-graph dynamic programming)
# --------------------------------------------------------------------------------------


def _dp(prob: _Problem, order: np.ndarray, cand_phi: np.ndarray,
        cand_theta: np.ndarray) -> tuple[float, np.ndarray]:
    """Exact best choice of one candidate per layer; candidates are ``(n, m)`` arrays.

    Returns the length and the chosen candidate index per layer ``(n,)``.
    """
    n, m = cand_phi.shape
    q = prob.configs(order[:, None], cand_phi, cand_theta)  # (n, m, 3)
    rho = prob.rho
    # all consecutive-layer cost matrices in one vectorized call
    if n > 1:
        a = np.repeat(q[:-1], m, axis=1).reshape(-1, 3)
        b = np.tile(q[1:], (1, m, 1)).reshape(-1, 3)
        inner = dubins_lengths(a, b, rho)[0].reshape(n - 1, m, m)
    else:
        inner = np.zeros((0, m, m))
    if prob.start is not None:
        s = prob.start
        v = dubins_lengths(np.broadcast_to(s, (m, 3)), q[0], rho)[0]
        back = dubins_lengths(q[-1], np.broadcast_to(s, (m, 3)), rho)[0] if prob.closed else None
        return _dp_vector(v, inner, back)
    if not prob.closed:
        return _dp_vector(np.zeros(m), inner, None)
    # closed, free start: min-plus products keep the start candidate as a row index
    if n == 1:
        return 0.0, np.zeros(1, dtype=np.int64)
    closing = dubins_lengths(np.repeat(q[-1], m, axis=0), np.tile(q[0], (m, 1)), rho)[0]
    closing = closing.reshape(m, m)  # [j, s]: last layer j -> first layer s
    big_v = inner[0]  # (s, j)
    args: list[np.ndarray] = []
    for k in range(1, n - 1):
        tot = big_v[:, :, None] + inner[k][None, :, :]
        arg = np.argmin(tot, axis=1)  # (s, j)
        big_v = np.take_along_axis(tot, arg[:, None, :], axis=1)[:, 0, :]
        args.append(arg)
    final = big_v + closing.T  # [s, j]
    flat = int(np.argmin(final))
    s0, j = divmod(flat, m)
    best = float(final[s0, j])
    choice = np.empty(n, dtype=np.int64)
    choice[0] = s0
    choice[n - 1] = j
    for k in range(n - 2, 0, -1):
        j = int(args[k - 1][s0, j])
        choice[k] = j
    return best, choice


def _dp_vector(v0: np.ndarray, inner: np.ndarray,
               back: np.ndarray | None) -> tuple[float, np.ndarray]:
    """Layered shortest path from a fixed source (open or closing to it)."""
    v = v0
    args: list[np.ndarray] = []
    for k in range(inner.shape[0]):
        tot = v[:, None] + inner[k]
        arg = np.argmin(tot, axis=0)
        v = tot[arg, np.arange(tot.shape[1])]
        args.append(arg)
    if back is not None:
        v = v + back
    j = int(np.argmin(v))
    best = float(v[j])
    n = inner.shape[0] + 1
    choice = np.empty(n, dtype=np.int64)
    choice[n - 1] = j
    for k in range(n - 2, -1, -1):
        j = int(args[k][j])
        choice[k] = j
    return best, choice


def _dp_layers(prob: _Problem, layers: list[np.ndarray]) -> tuple[float, list[int]]:
    """Exact layered shortest path with layers of different sizes (configs ``(m_k, 3)``).

    For a closed tour without a fixed start, layer 0 must hold a single configuration.
    """
    n = len(layers)
    sizes = [q.shape[0] for q in layers]
    a_parts = [np.repeat(layers[k], sizes[k + 1], axis=0) for k in range(n - 1)]
    b_parts = [np.tile(layers[k + 1], (sizes[k], 1)) for k in range(n - 1)]
    src = prob.start
    if src is not None:
        a_parts.insert(0, np.broadcast_to(src, (sizes[0], 3)))
        b_parts.insert(0, layers[0])
    sink = src if src is not None else (layers[0][0] if prob.closed else None)
    if prob.closed and sink is not None:
        a_parts.append(layers[-1])
        b_parts.append(np.broadcast_to(sink, (sizes[-1], 3)))
    costs = dubins_lengths(np.vstack(a_parts), np.vstack(b_parts), prob.rho)[0]
    pos = 0
    if src is not None:
        v = costs[:sizes[0]]
        pos = sizes[0]
    else:
        v = np.zeros(sizes[0])
    args: list[np.ndarray] = []
    for k in range(n - 1):
        c = costs[pos:pos + sizes[k] * sizes[k + 1]].reshape(sizes[k], sizes[k + 1])
        pos += sizes[k] * sizes[k + 1]
        tot = v[:, None] + c
        arg = np.argmin(tot, axis=0)
        v = tot[arg, np.arange(sizes[k + 1])]
        args.append(arg)
    if prob.closed and sink is not None:
        v = v + costs[pos:pos + sizes[-1]]
    j = int(np.argmin(v))
    best = float(v[j])
    choice = [0] * n
    choice[n - 1] = j
    for k in range(n - 2, -1, -1):
        j = int(args[k][j])
        choice[k] = j
    return best, choice


def _local_reopt(prob: _Problem, state: _State, affected: np.ndarray, window: float,
                 grid_size: int) -> _State:
    """Re-choose the configurations of the ``affected`` positions (bool mask) by DP."""
    n = state.order.shape[0]
    grid = np.linspace(-1.0, 1.0, grid_size)
    gp, gt = (g.reshape(-1) for g in np.meshgrid(grid, grid, indexing="ij"))
    shift = 0
    if prob.start is None and prob.closed:
        fixed = np.flatnonzero(~affected)
        if fixed.size == 0:
            return _refine(prob, state, window=window, min_window=window, grid_size=grid_size,
                           deadline=math.inf)
        shift = int(fixed[0])
    idx = np.roll(np.arange(n), -shift)
    phis: list[np.ndarray] = []
    thetas: list[np.ndarray] = []
    for k in idx:
        if affected[k]:
            phis.append(state.phi[k] + window * gp)
            thetas.append(state.theta[k] + window * gt)
        else:
            phis.append(state.phi[k:k + 1])
            thetas.append(state.theta[k:k + 1])
    layers = [prob.configs(np.full(p.shape[0], state.order[k]), p, t)
              for k, p, t in zip(idx, phis, thetas, strict=True)]
    length, choice = _dp_layers(prob, layers)
    new = state.copy()
    for pos_k, (k, c) in enumerate(zip(idx, choice, strict=True)):
        new.phi[k] = np.mod(phis[pos_k][c], _TWO_PI)
        new.theta[k] = np.mod(thetas[pos_k][c], _TWO_PI)
    new.length = length
    return new


def _uniform_candidates(state: _State, n_phi: int, n_theta: int,
                        rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Uniform grid of boundary angles x headings per layer (random offset), plus the current."""
    n = state.order.shape[0]
    off_p = rng.uniform(0.0, _TWO_PI / n_phi, size=(n, 1))
    off_t = rng.uniform(0.0, _TWO_PI / n_theta, size=(n, 1))
    gp = np.arange(n_phi) * (_TWO_PI / n_phi)
    gt = np.arange(n_theta) * (_TWO_PI / n_theta)
    phi = (off_p + gp[None, :])[:, :, None] + np.zeros((1, 1, n_theta))
    theta = (off_t + gt[None, :])[:, None, :] + np.zeros((1, n_phi, 1))
    phi = np.concatenate([state.phi[:, None], phi.reshape(n, -1)], axis=1)
    theta = np.concatenate([state.theta[:, None], theta.reshape(n, -1)], axis=1)
    return phi, theta


def _window_candidates(state: _State, dphi: float, dtheta: float,
                       grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Product grid around the current angles; the current configuration is included."""
    n = state.order.shape[0]
    gp, gt = np.meshgrid(grid, grid, indexing="ij")
    phi = state.phi[:, None] + dphi * gp.reshape(1, -1)
    theta = state.theta[:, None] + dtheta * gt.reshape(1, -1)
    return phi.reshape(n, -1), theta.reshape(n, -1)


def _apply_choice(state: _State, phi: np.ndarray, theta: np.ndarray,
                  choice: np.ndarray) -> None:
    idx = np.arange(state.order.shape[0])
    state.phi = np.mod(phi[idx, choice], _TWO_PI)
    state.theta = np.mod(theta[idx, choice], _TWO_PI)


def _refine(prob: _Problem, state: _State, *, window: float, min_window: float,
            grid_size: int, deadline: float, jumps: int = 0,
            rng: np.random.Generator | None = None) -> _State:
    """Iterated DP over shrinking windows around the current configurations."""
    grid = np.linspace(-1.0, 1.0, grid_size)
    w = window
    best = state.copy()
    while w >= min_window and time.perf_counter() < deadline:
        phi, theta = _window_candidates(best, w, w, grid)
        if jumps and rng is not None:
            # a few random global candidates per region let the DP leave a poor basin
            jp, jt = _uniform_candidates(best, jumps, jumps, rng)
            phi = np.concatenate([phi, jp[:, 1:]], axis=1)
            theta = np.concatenate([theta, jt[:, 1:]], axis=1)
        length, choice = _dp(prob, best.order, phi, theta)
        if length < best.length - 1e-12:
            _apply_choice(best, phi, theta, choice)
            best.length = length
        else:
            w *= 0.5
    return best


# --------------------------------------------------------------------------------------
# Step 3: order moves with the configurations of the other regions fixed
# --------------------------------------------------------------------------------------


def _sequence(prob: _Problem, state: _State) -> np.ndarray:
    return prob.configs(state.order, state.phi, state.theta)


def _try_two_opt(prob: _Problem, state: _State, deadline: float,
                 top_k: int = 3) -> _State | None:
    """Best segment reversal (headings flipped by pi) with all configurations kept."""
    n = state.order.shape[0]
    if n < 3:
        return None
    q = _sequence(prob, state)
    flipped = q.copy()
    flipped[:, 2] = np.mod(q[:, 2] + math.pi, _TWO_PI)
    # sequence with optional fixed start as index -1 handled by padding
    i_idx, j_idx = np.triu_indices(n, k=1)
    if prob.closed and prob.start is None:
        keep = ~((i_idx == 0) & (j_idx == n - 1))
        i_idx, j_idx = i_idx[keep], j_idx[keep]
    if i_idx.size == 0:
        return None
    old = tour_legs(q, prob.rho, closed=prob.closed, start=prob.start)
    # leg k (with start) goes into position k; without start leg k goes k -> k+1
    off = 1 if prob.start is not None else 0
    pred = _pred_configs(prob, q, i_idx)
    succ = _succ_configs(prob, q, j_idx)
    gain = np.zeros(i_idx.shape[0])
    new_in = np.zeros(i_idx.shape[0])
    has_pred = pred is not None
    if pred is not None:
        mask, pq = pred
        li = dubins_lengths(pq, flipped[j_idx[mask]], prob.rho)[0]
        new_in[mask] += li
        gain[mask] += old[(i_idx[mask] - 1 + off) % old.shape[0]]
    if succ is not None:
        mask, sq = succ
        lj = dubins_lengths(flipped[i_idx[mask]], sq, prob.rho)[0]
        new_in[mask] += lj
        gain[mask] += old[(j_idx[mask] + off) % old.shape[0]]
    del has_pred
    delta = new_in - gain
    for k in np.argsort(delta)[:top_k]:
        if time.perf_counter() >= deadline:
            return None
        i, j = int(i_idx[k]), int(j_idx[k])
        new = state.copy()
        new.order[i:j + 1] = state.order[i:j + 1][::-1]
        new.phi[i:j + 1] = state.phi[i:j + 1][::-1]
        new.theta[i:j + 1] = np.mod(state.theta[i:j + 1][::-1] + math.pi, _TWO_PI)
        found = _evaluate_move(prob, state, new, (i, j))
        if found is not None:
            return found
    return None


def _pred_configs(prob: _Problem, q: np.ndarray,
                  i_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Configuration before position i (start, previous, or wrap-around), where one exists."""
    n = q.shape[0]
    prev = np.empty((i_idx.shape[0], 3))
    mask = np.ones(i_idx.shape[0], dtype=bool)
    inner = i_idx > 0
    prev[inner] = q[i_idx[inner] - 1]
    first = ~inner
    if prob.start is not None:
        prev[first] = prob.start
    elif prob.closed:
        prev[first] = q[n - 1]
    else:
        mask[first] = False
    return mask, prev[mask]


def _succ_configs(prob: _Problem, q: np.ndarray,
                  j_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    n = q.shape[0]
    nxt = np.empty((j_idx.shape[0], 3))
    mask = np.ones(j_idx.shape[0], dtype=bool)
    inner = j_idx < n - 1
    nxt[inner] = q[j_idx[inner] + 1]
    last = ~inner
    if prob.closed:
        nxt[last] = prob.start if prob.start is not None else q[0]
    else:
        mask[last] = False
    return mask, nxt[mask]


def _evaluate_move(prob: _Problem, state: _State, new: _State,
                   touched: Sequence[int]) -> _State | None:
    """Re-optimize the configurations near the changed positions; keep if shorter."""
    n = new.order.shape[0]
    affected = np.zeros(n, dtype=bool)
    for k in touched:
        for d in (-1, 0, 1):
            kk = k + d
            if prob.closed and prob.start is None:
                kk %= n
            if 0 <= kk < n:
                affected[kk] = True
    new.length = _length(prob, new.order, new.phi, new.theta)
    for window in (math.pi / 8, math.pi / 24):
        cand = _local_reopt(prob, new, affected, window, 5)
        if cand.length <= new.length:
            new = cand
    return new if new.length < state.length - 1e-9 else None


def _try_or_opt(prob: _Problem, state: _State, cand: tuple[np.ndarray, np.ndarray],
                rng: np.random.Generator, deadline: float, top_k: int = 2) -> _State | None:
    """Move one region to one of its best insertion points (first improvement)."""
    n = state.order.shape[0]
    if n < 3:
        return None
    gp, gt = cand
    m = gp.shape[0]
    q = _sequence(prob, state)
    for pos in rng.permutation(n):
        if time.perf_counter() >= deadline:
            return None
        pos = int(pos)
        region = int(state.order[pos])
        rest = np.delete(np.arange(n), pos)
        q_rest = q[rest]
        seq = q_rest if prob.start is None else np.vstack([prob.start[None, :], q_rest])
        legs_rest = tour_legs(q_rest, prob.rho, closed=prob.closed, start=prob.start)
        n_seq = seq.shape[0]
        a_idx = np.arange(n_seq - 1)
        b_idx = np.arange(1, n_seq)
        if prob.closed:
            a_idx = np.r_[a_idx, n_seq - 1]
            b_idx = np.r_[b_idx, 0]
        qc = prob.configs(np.full(m, region), gp + state.phi[pos], gt + state.theta[pos])
        ns = a_idx.shape[0]
        into = dubins_lengths(np.repeat(seq[a_idx], m, axis=0), np.tile(qc, (ns, 1)), prob.rho)[0]
        out = dubins_lengths(np.tile(qc, (ns, 1)), np.repeat(seq[b_idx], m, axis=0), prob.rho)[0]
        cost = (into + out).reshape(ns, m) - legs_rest[a_idx][:, None]
        # (insert position in the new order, candidate index, cost)
        options: list[tuple[int, int, float]] = []
        shift = 0 if prob.start is not None else 1
        for slot in range(ns):
            c = int(np.argmin(cost[slot]))
            options.append((int(a_idx[slot]) + shift, c, float(cost[slot, c])))
        if not prob.closed:
            e = dubins_lengths(np.broadcast_to(seq[-1], (m, 3)), qc, prob.rho)[0]
            options.append((n - 1, int(np.argmin(e)), float(e.min())))
            if prob.start is None:
                e = dubins_lengths(qc, np.broadcast_to(seq[0], (m, 3)), prob.rho)[0]
                options.append((0, int(np.argmin(e)), float(e.min())))
        options.sort(key=lambda o: o[2])
        for insert_at, c, _ in options[:top_k]:
            if insert_at == pos:
                continue
            order = np.insert(state.order[rest], insert_at, region)
            phi = np.insert(state.phi[rest], insert_at, gp[c] + state.phi[pos])
            theta = np.insert(state.theta[rest], insert_at, gt[c] + state.theta[pos])
            new = _State(order, np.mod(phi, _TWO_PI), np.mod(theta, _TWO_PI), math.inf)
            removed_at = pos if pos < insert_at else pos + 1  # junction left by the removal
            found = _evaluate_move(prob, state, new, (insert_at, removed_at - 1, removed_at))
            if found is not None:
                return found
    return None


# --------------------------------------------------------------------------------------
# Step 1: initial order
# --------------------------------------------------------------------------------------


def _initial_order(prob: _Problem, n_phi: int, n_theta: int, time_budget_s: float,
                   rng: np.random.Generator) -> np.ndarray:
    n = prob.centers.shape[0]
    if n <= 3:
        return np.arange(n)
    seed = int(rng.integers(1, 2**31 - 1))
    nodes = n * n_phi * n_theta
    if nodes <= 160:
        # generalized TSP over sampled boundary configurations
        regions = np.repeat(np.arange(n), n_phi * n_theta)
        ph = np.tile(np.repeat(np.arange(n_phi) * (_TWO_PI / n_phi), n_theta), n)
        th = np.tile(np.tile(np.arange(n_theta) * (_TWO_PI / n_theta), n_phi), n)
        q = prob.configs(regions, ph, th)
        cost = dubins_lengths(np.repeat(q, nodes, axis=0), np.tile(q, (nodes, 1)), prob.rho)[0]
        cost = cost.reshape(nodes, nodes)
        tour = solve_gtsp(cost, regions, seed=seed, time_limit_s=time_budget_s)
        return np.asarray(regions[np.asarray(tour)], dtype=np.int64)
    # Euclidean TSP of the centres
    d = np.hypot(*(prob.centers[:, None, :] - prob.centers[None, :, :]).transpose(2, 0, 1))
    return np.asarray(solve_atsp(d, seed=seed, time_limit_s=time_budget_s))


def _orient_open(prob: _Problem, order: np.ndarray) -> np.ndarray:
    """Rotate a cyclic order for an open path: start nearest the fixed start, or cut the longest edge."""
    n = order.shape[0]
    if prob.closed or n < 2:
        return order
    c = prob.centers[order]
    if prob.start is not None:
        d0 = np.hypot(c[:, 0] - prob.start[0], c[:, 1] - prob.start[1])
        k = int(np.argmin(d0))
        fwd = np.roll(order, -k)
        bwd = np.roll(order[::-1], -(n - 1 - k))
        def path_len(o: np.ndarray) -> float:
            cc = prob.centers[o]
            return float(np.hypot(*np.diff(cc, axis=0).T).sum())
        return fwd if path_len(fwd) <= path_len(bwd) else bwd
    edges = np.hypot(*(np.roll(c, -1, axis=0) - c).T)
    k = int(np.argmax(edges))
    return np.roll(order, -(k + 1))


# --------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------


def _validate(centers_xy: np.ndarray, radii_m: np.ndarray, rho: float,
              start: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None]:
    centers = np.asarray(centers_xy, dtype=np.float64)
    radii = np.asarray(radii_m, dtype=np.float64)
    if centers.ndim != 2 or centers.shape[1] != 2:
        raise PlanningError(f"centers_xy must have shape (n, 2), got {centers.shape}")
    if radii.shape != (centers.shape[0],):
        raise PlanningError(f"radii_m must have shape ({centers.shape[0]},), got {radii.shape}")
    if centers.shape[0] == 0:
        raise PlanningError("no regions to visit")
    if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(radii))):
        raise PlanningError("centers and radii must be finite")
    bad = np.flatnonzero(radii <= 0.0)
    if bad.size:
        raise PlanningError(f"region {int(bad[0])}: radius must be positive, got {radii[bad[0]]!r}")
    rho_f = float(rho)
    if not math.isfinite(rho_f) or rho_f <= 0.0:
        raise PlanningError(f"turning radius rho must be positive and finite, got {rho!r}")
    st: np.ndarray | None = None
    if start is not None:
        st = np.asarray(start, dtype=np.float64).reshape(-1)
        if st.shape != (3,) or not np.all(np.isfinite(st)):
            raise PlanningError(f"start must be a finite (x, y, theta) configuration, got {start!r}")
    return centers, radii, rho_f, st


def _common_point(centers: np.ndarray, radii: np.ndarray) -> np.ndarray | None:
    """A point inside every disk, if the disks have one in common.

    The intersection of disks, when not empty, contains its leftmost point, which is
    the leftmost point of one disk or an intersection point of two circles. The disks
    are shrunk slightly so that the point found lies strictly inside the originals.
    """
    radii = radii * (1.0 - 1e-9)
    cands = [centers - np.c_[radii, np.zeros_like(radii)]]
    n = centers.shape[0]
    if n > 1:
        i, j = np.triu_indices(n, k=1)
        d = np.hypot(*(centers[j] - centers[i]).T)
        ok = (d > 0) & (d <= radii[i] + radii[j]) & (d >= np.abs(radii[i] - radii[j]))
        i, j, d = i[ok], j[ok], d[ok]
        if i.size:
            a = (radii[i] ** 2 - radii[j] ** 2 + d**2) / (2 * d)
            h = np.sqrt(np.maximum(radii[i] ** 2 - a**2, 0.0))
            u = (centers[j] - centers[i]) / d[:, None]
            base = centers[i] + a[:, None] * u
            perp = np.c_[-u[:, 1], u[:, 0]]
            cands += [base + h[:, None] * perp, base - h[:, None] * perp]
        cands.append(centers)
    pts = np.vstack(cands)
    dist = np.hypot(pts[:, None, 0] - centers[None, :, 0], pts[:, None, 1] - centers[None, :, 1])
    inside = np.all(dist <= radii[None, :] * (1.0 + 1e-12), axis=1)
    if np.any(inside):
        return np.asarray(pts[int(np.argmax(inside))])
    return None


def solve_dtspn(
    centers_xy: np.ndarray,
    radii_m: np.ndarray,
    rho: float,
    *,
    time_limit_s: float = 1.0,
    rng: np.random.Generator,
    start: np.ndarray | None = None,
    closed: bool = True,
    max_rounds: int | None = None,
) -> DtspnTour:
    """Short Dubins tour (``closed``) or path (``closed=False``) touching every disk.

    ``start`` fixes the first configuration (not a region); regions containing the
    start position are visited there. ``time_limit_s`` bounds the search;
    ``max_rounds`` (perturbation rounds, default unlimited) makes the run independent
    of the machine's speed: with it and a generous time limit the result depends
    only on the inputs and ``rng``.
    """
    t0 = time.perf_counter()
    centers, radii, rho_f, st = _validate(centers_xy, radii_m, rho, start)
    if not math.isfinite(time_limit_s) or time_limit_s <= 0:
        raise PlanningError(f"time limit must be positive, got {time_limit_s!r}")
    deadline = t0 + 0.97 * float(time_limit_s)  # margin for the last pass and the output
    n_all = centers.shape[0]

    # regions that contain the fixed start are visited right there
    at_start: list[int] = []
    if st is not None:
        inside = np.hypot(centers[:, 0] - st[0], centers[:, 1] - st[1]) <= radii
        at_start = [int(i) for i in np.flatnonzero(inside)]
    todo = np.array([i for i in range(n_all) if i not in set(at_start)], dtype=np.int64)

    if todo.size == 0:
        return _finish(rho_f, st, closed, at_start, np.zeros((0, 3)), np.zeros(0, dtype=np.int64))

    if st is None and closed:
        common = _common_point(centers, radii)
        if common is not None:  # one point touches every disk: zero-length tour
            q = np.tile(np.r_[common, 0.0], (n_all, 1))
            return _finish(rho_f, None, closed, [], q, np.arange(n_all))

    prob = _Problem(centers[todo], radii[todo] * (1.0 - _INSET), rho_f, st, closed)
    state = _search(prob, deadline, rng, max_rounds)
    q = prob.configs(state.order, state.phi, state.theta)
    return _finish(rho_f, st, closed, at_start, q, todo[state.order])


def _finish(rho: float, start: np.ndarray | None, closed: bool, at_start: Sequence[int],
            q: np.ndarray, order: np.ndarray) -> DtspnTour:
    if at_start:
        assert start is not None
        q = np.vstack([np.tile(start, (len(at_start), 1)), q])
        order = np.r_[np.asarray(at_start, dtype=np.int64), order]
    q = q.copy()
    q[:, 2] = np.mod(q[:, 2], _TWO_PI)
    legs = tour_legs(q, rho, closed=closed, start=start)
    return DtspnTour(rho=rho, length=float(legs.sum()), order=[int(i) for i in order],
                     configs=q, closed=closed, start=None if start is None else start.copy(),
                     leg_lengths_m=legs)


def _search(prob: _Problem, deadline: float, rng: np.random.Generator,
            max_rounds: int | None) -> _State:
    n = prob.centers.shape[0]
    budget = max(deadline - time.perf_counter(), 1e-3)
    polish = 0.08 * budget
    main_deadline = deadline - polish
    # 1. initial order
    order = _initial_order(prob, 4, 4, 0.2 * budget, rng)
    order = _orient_open(prob, order)
    state = _State(order, np.zeros(n), np.zeros(n), math.inf)
    # 2. coarse uniform sampling, then windowed refinement
    phi, theta = _uniform_candidates(state, 8, 8, rng)
    state.length, choice = _dp(prob, state.order, phi, theta)
    _apply_choice(state, phi, theta, choice)
    state = _refine(prob, state, window=math.pi / 8, min_window=0.02, grid_size=5,
                    deadline=main_deadline, jumps=JUMPS, rng=rng)
    best = state.copy()
    # or-opt candidates: uniform set relative to the current configuration
    gp = np.repeat(np.arange(8) * (_TWO_PI / 8), 8)
    gt = np.tile(np.arange(8) * (_TWO_PI / 8), 8)
    cand = (gp, gt)
    rounds = 0
    while time.perf_counter() < main_deadline:
        # 3. local search on the order: moves with fixed configurations, short re-optimization
        while time.perf_counter() < main_deadline:
            new = _try_two_opt(prob, state, main_deadline)
            if new is None:
                new = _try_or_opt(prob, state, cand, rng, main_deadline)
            if new is None:
                break
            state = _refine(prob, new, window=math.pi / 16, min_window=math.pi / 64,
                            grid_size=5, deadline=main_deadline)
        state = _refine(prob, state, window=math.pi / 32, min_window=0.01, grid_size=5,
                        deadline=main_deadline, jumps=JUMPS, rng=rng)
        if state.length < best.length - 1e-9:
            best = state.copy()
        rounds += 1
        if max_rounds is not None and rounds >= max_rounds:
            break
        # 4. perturb the best solution
        state = _perturb(prob, best, rng)
        state = _refine(prob, state, window=math.pi / 8, min_window=math.pi / 64, grid_size=5,
                        deadline=main_deadline, jumps=JUMPS, rng=rng)
    log.debug("DTSPN search: %d rounds, length %.6f before polish", rounds, best.length)
    # final polish of the best solution
    return _refine(prob, best, window=0.02, min_window=1e-6, grid_size=5,
                   deadline=max(deadline, time.perf_counter() + 0.01))


def _perturb(prob: _Problem, state: _State, rng: np.random.Generator) -> _State:
    n = state.order.shape[0]
    new = state.copy()
    if n < 4:
        return new
    if rng.random() < 0.5:
        i, j = sorted(rng.choice(n, size=2, replace=False).tolist())
        new.order[i:j + 1] = state.order[i:j + 1][::-1]
        new.phi[i:j + 1] = state.phi[i:j + 1][::-1]
        new.theta[i:j + 1] = np.mod(state.theta[i:j + 1][::-1] + math.pi, _TWO_PI)
    else:
        a, b, c = sorted(rng.choice(np.arange(1, n), size=3, replace=False).tolist())
        idx = np.r_[0:a, b:c, a:b, c:n]
        new.order, new.phi, new.theta = state.order[idx], state.phi[idx], state.theta[idx]
    new.length = _length(prob, new.order, new.phi, new.theta)
    return new
