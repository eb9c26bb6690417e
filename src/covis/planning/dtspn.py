"""Dubins travelling salesman problem with disk neighbourhoods (DTSPN).

Find a short curvature-bounded tour that touches every disk. Each region is visited
at one configuration (x, y, heading). An optimal tour that is not contained in a
disk crosses or touches that disk's boundary, so the visit configurations can be
taken on the boundary: a region is parametrized by its boundary angle ``phi`` and
the heading ``theta``.

Steps of :func:`solve_dtspn`:

1. starting orders, each from LKH (through ``elkai``, integer-scaled costs): the
   Euclidean TSP with neighbourhoods (generalized TSP over boundary points, Noon-Bean
   transform), the Euclidean TSP of the centres, and for small instances the
   generalized TSP over sampled Dubins configurations;
2. for a fixed order, choose one sampled configuration per region by dynamic
   programming over the layered graph (exact over the samples, vectorized Dubins
   cost tensors), then resample around the choice in shrinking windows and repeat;
3. improve the order: drop a visit whose disk the rest of the tour already crosses,
   or-opt (batched chain DP screening of every slot), 2-opt (reverse a segment,
   flipping its headings, which keeps the inner legs' lengths), and LKH over the
   current configurations; every move re-optimizes the configurations next to it;
4. perturb (random segment reversal / double bridge) and repeat 2-3 while time is
   left; the starts share the time, the best tour is polished.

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
from covis.planning.dubins import dubins_lengths, dubins_path, dubins_sample_many
from covis.planning.gtsp import solve_atsp, solve_gtsp

__all__ = ["DtspnTour", "parse_disk_instance", "solve_dtspn", "tour_legs"]

log = logging.getLogger(__name__)

_TWO_PI = 2.0 * math.pi
# Visit points are put at radius * (1 - _INSET) so that rounding never lands outside.
_INSET = 1e-12
# Search settings (fixed; chosen on the shared benchmark, see benchmarks/bench_dtspn.py)
_JUMPS = 3  # random global candidates per dimension in windowed DP passes
_GTSP_GRID = (4, 4)  # boundary angles x headings per region for the Dubins GTSP start
_GTSP_MAX_NODES = 160  # ... used only while it stays this small (n <= 10)
_GLOBAL_FIRST = 8  # full uniform grid per dimension in the first pass after local search
_EVAL_GLOBAL = 0  # uniform grid added when re-optimizing around a move (0: windows only)
_USE_LKH_REORDER = True  # LKH over the current configurations at each round
_ETSPN_SAMPLES = 4  # boundary points per disk for the Euclidean TSPN start
_ETSPN_ORDER = True
_CENTRE_ORDER = True
_INFORMED = True  # chord-based candidates in every DP pass
_START_MIN_WINDOW = 0.05  # refinement depth of each start before local search
_EVAL_GRID = 3  # window grid (per dimension) when re-optimizing around a move
_EVAL_WINDOWS = (math.pi / 8, math.pi / 24)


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


def _dp_chain(prob: _Problem, layers: list[np.ndarray], src: np.ndarray | None,
              sink: np.ndarray | None) -> tuple[float, list[int]]:
    """Exact layered shortest path through layers of configurations ``(m_k, 3)``.

    ``src`` / ``sink`` are fixed configurations before the first / after the last
    layer (``None``: free end). One vectorized Dubins call for all the arcs.
    """
    n = len(layers)
    sizes = [q.shape[0] for q in layers]
    a_parts = [np.repeat(layers[k], sizes[k + 1], axis=0) for k in range(n - 1)]
    b_parts = [np.tile(layers[k + 1], (sizes[k], 1)) for k in range(n - 1)]
    if src is not None:
        a_parts.insert(0, np.broadcast_to(src, (sizes[0], 3)))
        b_parts.insert(0, layers[0])
    if sink is not None:
        a_parts.append(layers[-1])
        b_parts.append(np.broadcast_to(sink, (sizes[-1], 3)))
    if a_parts:
        costs = dubins_lengths(np.vstack(a_parts), np.vstack(b_parts), prob.rho)[0]
    else:
        costs = np.zeros(0)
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
    if sink is not None:
        v = v + costs[pos:pos + sizes[-1]]
    j = int(np.argmin(v))
    best = float(v[j])
    choice = [0] * n
    choice[n - 1] = j
    for k in range(n - 2, -1, -1):
        j = int(args[k][j])
        choice[k] = j
    return best, choice


def _runs(mask: np.ndarray, cyclic: bool) -> list[list[int]]:
    """Maximal runs of True positions (wrapping around when ``cyclic``)."""
    n = mask.shape[0]
    if not mask.any():
        return []
    if cyclic and mask.all():
        return [list(range(n))]
    first = 0
    if cyclic:
        first = int(np.flatnonzero(~mask)[0])  # start scanning at a fixed position
    runs: list[list[int]] = []
    cur: list[int] = []
    for off in range(n):
        k = (first + off) % n
        if mask[k]:
            cur.append(k)
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    return runs


def _local_reopt(prob: _Problem, state: _State, affected: np.ndarray, window: float,
                 grid_size: int, global_n: int = 0) -> _State:
    """Re-choose the configurations of the ``affected`` positions (bool mask) by DP.

    Runs of affected positions between fixed configurations are independent: each is
    a small chain DP from the fixed configuration before it to the one after it.
    """
    n = state.order.shape[0]
    cyclic = prob.closed and prob.start is None
    if cyclic and affected.all():
        grid = np.linspace(-1.0, 1.0, grid_size)
        phi, theta = _window_candidates(state, window, window, grid)
        length, choice = _dp(prob, state.order, phi, theta)
        new = state.copy()
        if length < state.length:
            _apply_choice(new, phi, theta, choice)
            new.length = length
        return new
    grid = np.linspace(-1.0, 1.0, grid_size)
    gp, gt = (g.reshape(-1) * window for g in np.meshgrid(grid, grid, indexing="ij"))
    if global_n:
        # offsets to a full uniform grid, relative to the current configuration
        ug = np.arange(1, global_n) * (_TWO_PI / global_n)
        up, ut = (g.reshape(-1) for g in np.meshgrid(np.r_[0.0, ug], np.r_[0.0, ug],
                                                     indexing="ij"))
        gp, gt = np.r_[gp, up[1:]], np.r_[gt, ut[1:]]
    window = 1.0
    q = prob.configs(state.order, state.phi, state.theta)
    legs = tour_legs(q, prob.rho, closed=prob.closed, start=prob.start)
    off = 1 if prob.start is not None else 0
    new = state.copy()
    total = float(legs.sum())
    for run in _runs(affected, cyclic):
        i, j = run[0], run[-1]
        # fixed neighbours and the legs the run replaces
        src: np.ndarray | None
        sink: np.ndarray | None
        old = 0.0
        if i > 0 or cyclic:
            src = q[(i - 1) % n]
            old += legs[(i - 1) % n] if not off else legs[i]
        elif prob.start is not None:
            src = prob.start
            old += legs[0]
        else:
            src = None
        if j < n - 1 or cyclic:
            sink = q[(j + 1) % n]
        elif prob.closed and prob.start is not None:
            sink = prob.start
        else:
            sink = None
        for k in run:
            has_out = (k < n - 1) or prob.closed
            if has_out and (sink is not None or k != j):
                old += legs[k + off] if off else legs[k]
        phis = [state.phi[k] + window * gp for k in run]
        thetas = [state.theta[k] + window * gt for k in run]
        layers = [prob.configs(np.full(gp.shape[0], state.order[k]), p, t)
                  for k, p, t in zip(run, phis, thetas, strict=True)]
        cost, picks = _dp_chain(prob, layers, src, sink)
        if cost < old:
            for k, p, t, c in zip(run, phis, thetas, picks, strict=True):
                new.phi[k] = np.mod(p[c], _TWO_PI)
                new.theta[k] = np.mod(t[c], _TWO_PI)
            total += cost - old
    new.length = total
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


def _coordinate_sweep(prob: _Problem, state: _State, n_phi: int = 16,
                      n_theta: int = 16) -> _State:
    """Re-choose each configuration over a full uniform grid, its neighbours fixed.

    Positions that are not adjacent are independent given their neighbours, so every
    other position is updated at once (even, then odd, then the last of an odd cycle).
    Removes loops that the windowed refinement cannot undo (a heading off by ~pi).
    """
    n = state.order.shape[0]
    cyclic = prob.closed and prob.start is None
    if n < 2 or (cyclic and n < 3):
        return state
    gp = np.repeat(np.arange(n_phi) * (_TWO_PI / n_phi), n_theta)
    gt = np.tile(np.arange(n_theta) * (_TWO_PI / n_theta), n_phi)
    idx = np.arange(n)
    groups = [idx[(idx % 2 == 0) & ~(cyclic & (n % 2 == 1) & (idx == n - 1))], idx[idx % 2 == 1]]
    if cyclic and n % 2 == 1:
        groups.append(np.array([n - 1]))
    new = state.copy()
    for grp in groups:
        if grp.size == 0:
            continue
        q = prob.configs(new.order, new.phi, new.theta)
        m = gp.shape[0] + 1
        cand_phi = np.concatenate([new.phi[grp][:, None], np.broadcast_to(gp, (grp.size, m - 1))],
                                  axis=1)
        cand_theta = np.concatenate(
            [new.theta[grp][:, None], np.broadcast_to(gt, (grp.size, m - 1))], axis=1)
        cand = prob.configs(new.order[grp][:, None], cand_phi, cand_theta)  # (g, m, 3)
        cost = np.zeros((grp.size, m))
        # incoming leg
        has_pred = (grp > 0) | cyclic | (prob.start is not None)
        pred = np.empty((grp.size, 3))
        pred[grp > 0] = q[grp[grp > 0] - 1]
        first = grp == 0
        if cyclic:
            pred[first] = q[n - 1]
        elif prob.start is not None:
            pred[first] = prob.start
        has_succ = (grp < n - 1) | prob.closed
        succ = np.empty((grp.size, 3))
        succ[grp < n - 1] = q[grp[grp < n - 1] + 1]
        last = grp == n - 1
        if prob.closed:
            succ[last] = q[0] if cyclic else prob.start
        a = np.vstack([np.repeat(pred, m, axis=0), cand.reshape(-1, 3)])
        b = np.vstack([cand.reshape(-1, 3), np.repeat(succ, m, axis=0)])
        legs = dubins_lengths(a, b, prob.rho)[0]
        half = grp.size * m
        cost += legs[:half].reshape(grp.size, m) * has_pred[:, None]
        cost += legs[half:].reshape(grp.size, m) * has_succ[:, None]
        best = np.argmin(cost, axis=1)
        new.phi[grp] = np.mod(cand_phi[np.arange(grp.size), best], _TWO_PI)
        new.theta[grp] = np.mod(cand_theta[np.arange(grp.size), best], _TWO_PI)
    new.length = _length(prob, new.order, new.phi, new.theta)
    return new if new.length < state.length else state


def _informed_candidates(prob: _Problem, state: _State) -> tuple[np.ndarray, np.ndarray]:
    """Per position, boundary points on or nearest the chord from the previous to the next
    configuration, heading along the chord: lets the tour run straight through a cluster.

    Returns ``(n, 3)`` boundary angles and headings (entry, exit, nearest point).
    """
    q = prob.configs(state.order, state.phi, state.theta)
    cyclic = prob.closed and prob.start is None
    prev = np.roll(q, 1, axis=0)
    nxt = np.roll(q, -1, axis=0)
    if not cyclic:
        prev[0] = prob.start if prob.start is not None else q[0]
        nxt[-1] = prob.start if (prob.start is not None and prob.closed) else q[-1]
    c = prob.centers[state.order]
    r = prob.radii[state.order]
    d = nxt[:, :2] - prev[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / np.maximum(length, 1e-12)[:, None]
    heading = np.arctan2(u[:, 1], u[:, 0])
    # line through prev along u: foot of the perpendicular from the centre
    t = np.einsum("ij,ij->i", c - prev[:, :2], u)
    foot = prev[:, :2] + t[:, None] * u
    off = foot - c
    dist = np.hypot(off[:, 0], off[:, 1])
    half = np.sqrt(np.maximum(r**2 - dist**2, 0.0))
    entry = foot - half[:, None] * u
    exit_ = foot + half[:, None] * u
    near = c + off / np.maximum(dist, 1e-12)[:, None] * np.minimum(dist, r)[:, None]
    pts = np.stack([entry, exit_, near], axis=1)  # (n, 3, 2)
    phi = np.arctan2(pts[..., 1] - c[:, None, 1], pts[..., 0] - c[:, None, 0])
    theta = np.repeat(heading[:, None], 3, axis=1)
    return phi, theta


def _refine(prob: _Problem, state: _State, *, window: float, min_window: float,
            grid_size: int, deadline: float, jumps: int = 0,
            rng: np.random.Generator | None = None, sweep: bool = True,
            global_first: int = 0) -> _State:
    """Iterated DP over shrinking windows around the current configurations."""
    grid = np.linspace(-1.0, 1.0, grid_size)
    w = window
    best = _coordinate_sweep(prob, state) if sweep and time.perf_counter() < deadline else state.copy()
    first = True
    while w >= min_window and time.perf_counter() < deadline:
        phi, theta = _window_candidates(best, w, w, grid)
        if first and global_first and rng is not None:
            # one pass over a full uniform grid per region: escapes loops and poor basins
            jp, jt = _uniform_candidates(best, global_first, global_first, rng)
            phi = np.concatenate([phi, jp[:, 1:]], axis=1)
            theta = np.concatenate([theta, jt[:, 1:]], axis=1)
        if _INFORMED:
            ip, it = _informed_candidates(prob, best)
            phi = np.concatenate([phi, ip], axis=1)
            theta = np.concatenate([theta, it], axis=1)
        if jumps and rng is not None and not (first and global_first):
            # a few random global candidates per region let the DP leave a poor basin
            jp, jt = _uniform_candidates(best, jumps, jumps, rng)
            phi = np.concatenate([phi, jp[:, 1:]], axis=1)
            theta = np.concatenate([theta, jt[:, 1:]], axis=1)
        length, choice = _dp(prob, best.order, phi, theta)
        first = False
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


def _neighbourhood(prob: _Problem, n: int, touched: Sequence[int]) -> np.ndarray:
    """Mask of the touched positions and their direct neighbours."""
    affected = np.zeros(n, dtype=bool)
    for k in touched:
        for d in (-1, 0, 1):
            kk = k + d
            if prob.closed and prob.start is None:
                kk %= n
            if 0 <= kk < n:
                affected[kk] = True
    return affected


def _evaluate_move(prob: _Problem, state: _State, new: _State,
                   touched: Sequence[int]) -> _State | None:
    """Re-optimize the configurations near the changed positions; keep if shorter."""
    affected = _neighbourhood(prob, new.order.shape[0], touched)
    new.length = _length(prob, new.order, new.phi, new.theta)
    for window, global_n in zip(_EVAL_WINDOWS, (_EVAL_GLOBAL, 0, 0, 0), strict=False):
        cand = _local_reopt(prob, new, affected, window, _EVAL_GRID, global_n)
        if cand.length <= new.length:
            new = cand
    return new if new.length < state.length - 1e-9 else None


def _chains_batch(prob: _Problem, layers: list[np.ndarray], src: np.ndarray, src_on: np.ndarray,
                  sink: np.ndarray, sink_on: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Many independent chain DPs with the same layer sizes, in one Dubins call.

    ``layers[k]`` is ``(B, m_k, 3)``; ``src`` / ``sink`` ``(B, 3)`` fixed ends, used where
    ``src_on`` / ``sink_on``. Returns the best cost ``(B,)`` and choices ``(B, L)``.
    """
    n_b = layers[0].shape[0]
    sizes = [q.shape[1] for q in layers]
    big_l = len(layers)
    a_parts = [np.repeat(src[:, None, :], sizes[0], axis=1).reshape(-1, 3)]
    b_parts = [layers[0].reshape(-1, 3)]
    for k in range(big_l - 1):
        a_parts.append(np.repeat(layers[k], sizes[k + 1], axis=1).reshape(-1, 3))
        b_parts.append(np.tile(layers[k + 1], (1, sizes[k], 1)).reshape(-1, 3))
    a_parts.append(layers[-1].reshape(-1, 3))
    b_parts.append(np.repeat(sink[:, None, :], sizes[-1], axis=1).reshape(-1, 3))
    costs = dubins_lengths(np.vstack(a_parts), np.vstack(b_parts), prob.rho)[0]
    pos = n_b * sizes[0]
    v = costs[:pos].reshape(n_b, sizes[0]) * src_on[:, None]
    args: list[np.ndarray] = []
    for k in range(big_l - 1):
        cnt = n_b * sizes[k] * sizes[k + 1]
        c = costs[pos:pos + cnt].reshape(n_b, sizes[k], sizes[k + 1])
        pos += cnt
        tot = v[:, :, None] + c
        arg = np.argmin(tot, axis=1)  # (B, m_{k+1})
        v = np.take_along_axis(tot, arg[:, None, :], axis=1)[:, 0, :]
        args.append(arg)
    v = v + costs[pos:].reshape(n_b, sizes[-1]) * sink_on[:, None]
    j = np.argmin(v, axis=1)
    best = v[np.arange(n_b), j]
    choice = np.empty((n_b, big_l), dtype=np.int64)
    choice[:, -1] = j
    for k in range(big_l - 2, -1, -1):
        j = args[k][np.arange(n_b), j]
        choice[:, k] = j
    return best, choice


def _window_layer(prob: _Problem, red: _State, e_cfg: np.ndarray, e_pos: np.ndarray,
                  idx: np.ndarray, wp: np.ndarray, wt: np.ndarray) -> np.ndarray:
    """Window candidates ``(len(idx), m, 3)`` of sequence entries; fixed entries repeated."""
    fixed = e_pos[idx] < 0
    rp = np.where(fixed, 0, e_pos[idx])
    lay = prob.configs(red.order[rp][:, None], red.phi[rp][:, None] + wp[None, :],
                       red.theta[rp][:, None] + wt[None, :])
    lay[fixed] = e_cfg[idx[fixed]][:, None, :]
    return lay


def _try_or_opt(prob: _Problem, state: _State, cand: tuple[np.ndarray, np.ndarray],
                rng: np.random.Generator, deadline: float, top_k: int = 2,
                max_slots: int = 6, active: set[int] | None = None) -> _State | None:
    """Move one region elsewhere (first improvement over regions in random order).

    The region is removed and the junction it leaves re-optimized; then every slot is
    scored at once by a chain DP over (slot tail, region, slot head) with the tail and
    head free in a small window and the region over a full set of boundary samples.
    """
    n = state.order.shape[0]
    if n < 3:
        return None
    gp, gt = cand
    win = np.linspace(-1.0, 1.0, 3) * (math.pi / 16)
    wp, wt = (g.reshape(-1) for g in np.meshgrid(win, win, indexing="ij"))
    cyclic = prob.closed and prob.start is None
    slack_m = 0.25 * prob.rho  # a neighbour re-optimization may still close this gap
    for pos in rng.permutation(n):
        if time.perf_counter() >= deadline:
            return None
        pos = int(pos)
        region = int(state.order[pos])
        if active is not None:
            if region not in active:
                continue
            active.discard(region)  # re-activated when a move changes its surroundings
        red = _State(np.delete(state.order, pos), np.delete(state.phi, pos),
                     np.delete(state.theta, pos), math.inf)
        n1 = n - 1
        red.length = _length(prob, red.order, red.phi, red.theta)
        junction = np.zeros(n1, dtype=bool)
        for k in (pos - 1, pos):
            if cyclic:
                junction[k % n1] = True
            elif 0 <= k < n1:
                junction[k] = True
        red = _local_reopt(prob, red, junction, math.pi / 16, 5)
        q_red = prob.configs(red.order, red.phi, red.theta)
        # extended sequence E with fixed entries (the start) and the slots between entries
        if cyclic:
            e_cfg, e_pos = q_red, np.arange(n1)
            ks = np.arange(n1)
            a_i, b_i = ks, (ks + 1) % n1
            src_i, sink_i = (ks - 1) % n1, (ks + 2) % n1
            src_on = np.ones(n1, dtype=bool)
            sink_on = np.ones(n1, dtype=bool)
            insert_at = ks + 1
        else:
            parts = [q_red]
            e_pos_l = [np.arange(n1)]
            if prob.start is not None:
                parts.insert(0, prob.start[None, :])
                e_pos_l.insert(0, np.array([-1]))
                if prob.closed:
                    parts.append(prob.start[None, :])
                    e_pos_l.append(np.array([-1]))
            e_cfg, e_pos = np.vstack(parts), np.concatenate(e_pos_l)
            n_e = e_cfg.shape[0]
            ks = np.arange(n_e - 1)
            a_i, b_i = ks, ks + 1
            src_on = ks - 1 >= 0
            sink_on = ks + 2 < n_e
            src_i = np.where(src_on, ks - 1, 0)
            sink_i = np.where(sink_on, ks + 2, 0)
            insert_at = ks + (0 if prob.start is not None else 1)
        # keep the slots that are cheapest for a point at the centre (Euclidean detour)
        c_r = prob.centers[region]
        pa, pb = e_cfg[a_i, :2], e_cfg[b_i, :2]
        detour = (np.hypot(*(pa - c_r).T) + np.hypot(*(pb - c_r).T) - np.hypot(*(pa - pb).T))
        keep = np.argsort(detour, kind="stable")[:max_slots]
        a_i, b_i, src_i, sink_i = a_i[keep], b_i[keep], src_i[keep], sink_i[keep]
        src_on, sink_on, insert_at = src_on[keep], sink_on[keep], insert_at[keep]
        n_b = a_i.shape[0]

        lay_r = prob.configs(np.full((n_b, gp.shape[0]), region),
                             np.broadcast_to(gp + state.phi[pos], (n_b, gp.shape[0])),
                             np.broadcast_to(gt + state.theta[pos], (n_b, gp.shape[0])))
        layers = [_window_layer(prob, red, e_cfg, e_pos, a_i, wp, wt), lay_r,
                  _window_layer(prob, red, e_cfg, e_pos, b_i, wp, wt)]
        cost, choice = _chains_batch(prob, layers, e_cfg[src_i], src_on, e_cfg[sink_i], sink_on)
        old_a = e_cfg[np.r_[src_i, a_i, b_i]]
        old_b = e_cfg[np.r_[a_i, b_i, sink_i]]
        old = dubins_lengths(old_a, old_b, prob.rho)[0].reshape(3, n_b)
        old_sum = old[0] * src_on + old[1] + old[2] * sink_on
        delta = cost - old_sum
        options = [(float(delta[b]), "slot", b) for b in range(n_b)]
        if not prob.closed and prob.start is None:
            # the region becomes the new first or last element of the open path
            e_end = dubins_lengths(np.broadcast_to(q_red[-1], (gp.shape[0], 3)), lay_r[0],
                                   prob.rho)[0]
            e_front = dubins_lengths(lay_r[0], np.broadcast_to(q_red[0], (gp.shape[0], 3)),
                                     prob.rho)[0]
            options.append((float(e_end.min()), "end", int(np.argmin(e_end))))
            options.append((float(e_front.min()), "front", int(np.argmin(e_front))))
        options.sort(key=lambda o: o[0])
        for est, kind, b in options[:top_k]:
            if red.length + est >= state.length + slack_m:
                break
            new = red.copy()
            if kind == "slot":
                for layer_k, e_idx in ((0, a_i[b]), (2, b_i[b])):
                    rp = int(e_pos[e_idx])
                    if rp >= 0:
                        c = int(choice[b, layer_k])
                        new.phi[rp] = np.mod(red.phi[rp] + wp[c], _TWO_PI)
                        new.theta[rp] = np.mod(red.theta[rp] + wt[c], _TWO_PI)
                c = int(choice[b, 1])
                at = int(insert_at[b])
            else:
                c = b
                at = n1 if kind == "end" else 0
            order = np.insert(new.order, at, region)
            phi = np.insert(new.phi, at, np.mod(gp[c] + state.phi[pos], _TWO_PI))
            theta = np.insert(new.theta, at, np.mod(gt[c] + state.theta[pos], _TWO_PI))
            cand_state = _State(order, phi, theta, math.inf)
            junction_new = [k + (1 if k >= at else 0) for k in (pos - 1, pos) if 0 <= k < n1]
            found = _evaluate_move(prob, state, cand_state, (at, *junction_new))
            if found is not None:
                if active is not None:
                    for k in (at, *junction_new):
                        for d in (-2, -1, 0, 1, 2):
                            active.add(int(found.order[(k + d) % n]))
                return found
    return None


def _leg_ends(prob: _Problem, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end configurations of every leg, in the order of :func:`tour_legs`."""
    seq = q if prob.start is None else np.vstack([prob.start[None, :], q])
    a, b = seq[:-1], seq[1:]
    if prob.closed:
        a = np.vstack([a, seq[-1:]])
        b = np.vstack([b, seq[:1]])
    return a, b


def _try_cover(prob: _Problem, state: _State) -> _State | None:
    """Drop a visit whose disk the rest of the tour already crosses.

    Without region ``r`` the tour is shorter; if one of its legs enters disk ``r``,
    ``r`` is visited where that leg crosses the disk boundary. A sub-path of a shortest
    Dubins path is a shortest path, so the split leg keeps its length: the new tour is
    as long as the tour without ``r``.
    """
    n = state.order.shape[0]
    if n < 3:
        return None
    q = prob.configs(state.order, state.phi, state.theta)
    legs = tour_legs(q, prob.rho, closed=prob.closed, start=prob.start)
    leg_a, leg_b = _leg_ends(prob, q)
    n_legs = legs.shape[0]
    off = 1 if prob.start is not None else 0
    cyclic = prob.closed and prob.start is None
    pos = np.arange(n)
    inc = (pos - 1) % n if cyclic else pos - 1 + off
    out = pos + off
    ok = (inc >= 0) & (out < n_legs)
    pos, inc, out = pos[ok], inc[ok], out[ok]
    if pos.size == 0:
        return None
    skip_a, skip_b = leg_a[inc], leg_b[out]
    step = 0.5 * float(prob.radii.min())
    k = int(min(400, max(16, math.ceil(float(max(legs.max(), 1e-9)) / step) + 1)))
    samples, s_m = dubins_sample_many(np.vstack([leg_a, skip_a]), np.vstack([leg_b, skip_b]),
                                      prob.rho, k)
    skip_len = s_m[n_legs:, -1]
    gain = legs[inc] + legs[out] - skip_len
    best: tuple[float, int, int] | None = None  # (gain, index into pos, leg index)
    for t in np.argsort(-gain):
        if gain[t] <= 1e-9:
            break
        r = int(state.order[pos[t]])
        d = np.hypot(samples[..., 0] - prob.centers[r, 0], samples[..., 1] - prob.centers[r, 1])
        inside = d <= prob.radii[r]
        inside[inc[t]] = False
        inside[out[t]] = False
        inside[n_legs:] = False
        inside[n_legs + t] = d[n_legs + t] <= prob.radii[r]
        hit = np.flatnonzero(inside.any(axis=1) & ~inside.all(axis=1))
        if hit.size:
            leg = n_legs + t if (n_legs + t) in hit else int(hit[0])
            best = (float(gain[t]), int(t), leg)
            break
    if best is None:
        return None
    _, t, leg = best
    p = int(pos[t])
    r = int(state.order[p])
    a_cfg = np.vstack([leg_a, skip_a])[leg]
    b_cfg = np.vstack([leg_b, skip_b])[leg]
    inside = np.hypot(samples[leg, :, 0] - prob.centers[r, 0],
                      samples[leg, :, 1] - prob.centers[r, 1]) <= prob.radii[r]
    change = np.flatnonzero(inside[1:] != inside[:-1])
    j = int(change[0])
    lo, hi = float(s_m[leg, j]), float(s_m[leg, j + 1])
    path = dubins_path(a_cfg, b_cfg, prob.rho)
    lo_in = bool(inside[j])
    for _ in range(4):  # bracket the boundary crossing: 4 rounds of 65 points
        grid = np.linspace(lo, hi, 65)
        cfg = path.config_at(grid)
        now_in = np.hypot(cfg[:, 0] - prob.centers[r, 0],
                          cfg[:, 1] - prob.centers[r, 1]) <= prob.radii[r]
        flip = np.flatnonzero(now_in != lo_in)
        if flip.size == 0:
            break
        lo, hi = float(grid[flip[0] - 1]), float(grid[flip[0]])
    # the inside end of the final bracket (within ~1e-9 of the boundary)
    cross = path.config_at(np.array([hi if not lo_in else lo]))[0]
    phi_r = math.atan2(cross[1] - prob.centers[r, 1], cross[0] - prob.centers[r, 0])
    theta_r = float(np.mod(cross[2], _TWO_PI))
    new = state.copy()
    if leg >= n_legs:  # the shortcut itself crosses the disk: same place in the order
        new.phi[p], new.theta[p] = phi_r % _TWO_PI, theta_r
    else:
        at = leg if prob.start is not None else leg + 1
        order = np.insert(state.order, at, r)
        phi = np.insert(state.phi, at, phi_r % _TWO_PI)
        theta = np.insert(state.theta, at, theta_r)
        drop = p if p < at else p + 1
        new = _State(np.delete(order, drop), np.delete(phi, drop), np.delete(theta, drop), 0.0)
    new.length = _length(prob, new.order, new.phi, new.theta)
    return new if new.length < state.length - 1e-9 else None


# --------------------------------------------------------------------------------------
# Step 1: initial order
# --------------------------------------------------------------------------------------


def _initial_orders(prob: _Problem, time_budget_s: float,
                    rng: np.random.Generator) -> list[np.ndarray]:
    """Candidate visiting orders, each from a TSP solved by LKH.

    * the Euclidean TSP with neighbourhoods (boundary points, generalized TSP): right
      when the turning radius is small against the distances;
    * the Euclidean TSP of the centres;
    * for small instances, the generalized TSP over sampled Dubins configurations.
    """
    n = prob.centers.shape[0]
    if n <= 3:
        return [np.arange(n)]
    orders: list[np.ndarray] = []
    # Euclidean TSP with neighbourhoods over boundary points
    k = _ETSPN_SAMPLES if _ETSPN_ORDER else 0
    seed = int(rng.integers(1, 2**31 - 1))
    if k:
        ang = np.arange(k) * (_TWO_PI / k)
        pts = (prob.centers[:, None, :] + prob.radii[:, None, None]
               * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]).reshape(-1, 2)
        regions = np.repeat(np.arange(n), k)
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        tour = solve_gtsp(d, regions, seed=seed, time_limit_s=0.5 * time_budget_s)
        orders.append(np.asarray(regions[np.asarray(tour)], dtype=np.int64))
    if _CENTRE_ORDER or not orders:
        # Euclidean TSP of the centres
        d = np.hypot(*(prob.centers[:, None, :] - prob.centers[None, :, :]).transpose(2, 0, 1))
        seed = int(rng.integers(1, 2**31 - 1))
        orders.append(np.asarray(solve_atsp(d, seed=seed, time_limit_s=0.25 * time_budget_s)))
    n_phi, n_theta = _GTSP_GRID
    nodes = n * n_phi * n_theta
    if nodes <= _GTSP_MAX_NODES:
        # generalized TSP over sampled boundary configurations with Dubins costs
        regions = np.repeat(np.arange(n), n_phi * n_theta)
        ph = np.tile(np.repeat(np.arange(n_phi) * (_TWO_PI / n_phi), n_theta), n)
        th = np.tile(np.tile(np.arange(n_theta) * (_TWO_PI / n_theta), n_phi), n)
        q = prob.configs(regions, ph, th)
        cost = dubins_lengths(np.repeat(q, nodes, axis=0), np.tile(q, (nodes, 1)), prob.rho)[0]
        seed = int(rng.integers(1, 2**31 - 1))
        tour = solve_gtsp(cost.reshape(nodes, nodes), regions, seed=seed,
                          time_limit_s=0.25 * time_budget_s)
        orders.append(np.asarray(regions[np.asarray(tour)], dtype=np.int64))
    return orders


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
    deadline = t0 + 0.93 * float(time_limit_s)  # margin for the last pass and the output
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


def _lkh_reorder(prob: _Problem, state: _State, rng: np.random.Generator,
                 time_limit_s: float) -> _State:
    """Best order for the current configurations (each also allowed reversed) by LKH.

    A generalized TSP with two nodes per region, its configuration and the same point
    with the opposite heading (a reversed stretch of tour); a fixed start or a free end
    is one more single-node cluster. The current tour is feasible, so LKH's answer is
    usually no worse; it is kept only if the exact length is shorter.
    """
    n = state.order.shape[0]
    if n < 3:
        return state
    q = prob.configs(state.order, state.phi, state.theta)
    flipped = q.copy()
    flipped[:, 2] = np.mod(q[:, 2] + math.pi, _TWO_PI)
    nodes = np.vstack([q, flipped])  # node k < n: position k; node n + k: reversed
    clusters = np.r_[np.arange(n), np.arange(n)]
    m = nodes.shape[0]
    cost = dubins_lengths(np.repeat(nodes, m, axis=0), np.tile(nodes, (m, 1)), prob.rho)[0]
    cost = cost.reshape(m, m)
    extra = prob.start is not None or not prob.closed
    if extra:
        to_x = np.zeros(m)
        from_x = np.zeros(m)
        if prob.start is not None:
            from_x = dubins_lengths(np.broadcast_to(prob.start, (m, 3)), nodes, prob.rho)[0]
            if prob.closed:
                to_x = dubins_lengths(nodes, np.broadcast_to(prob.start, (m, 3)), prob.rho)[0]
        full = np.zeros((m + 1, m + 1))
        full[:m, :m] = cost
        full[m, :m] = from_x
        full[:m, m] = to_x
        cost = full
        clusters = np.r_[clusters, n]
    seed = int(rng.integers(1, 2**31 - 1))
    try:
        tour = solve_gtsp(cost, clusters, seed=seed, time_limit_s=time_limit_s)
    except PlanningError:
        return state
    if extra:
        k = tour.index(m)
        tour = tour[k + 1:] + tour[:k]
    pos = np.array([t % n for t in tour])
    rev = np.array([t >= n for t in tour])
    theta = np.mod(state.theta[pos] + np.where(rev, math.pi, 0.0), _TWO_PI)
    new = _State(state.order[pos].copy(), state.phi[pos].copy(), theta, math.inf)
    new.length = _length(prob, new.order, new.phi, new.theta)
    return new if new.length < state.length - 1e-9 else state


def _search(prob: _Problem, deadline: float, rng: np.random.Generator,
            max_rounds: int | None) -> _State:
    n = prob.centers.shape[0]
    budget = max(deadline - time.perf_counter(), 1e-3)
    polish = 0.08 * budget
    main_deadline = deadline - polish
    # 1. candidate orders; 2. for each, coarse uniform sampling then windowed refinement
    starts: list[_State] = []
    for order in _initial_orders(prob, 0.2 * budget, rng):
        state = _State(_orient_open(prob, order), np.zeros(n), np.zeros(n), math.inf)
        phi, theta = _uniform_candidates(state, 8, 8, rng)
        state.length, choice = _dp(prob, state.order, phi, theta)
        _apply_choice(state, phi, theta, choice)
        starts.append(_refine(prob, state, window=math.pi / 8, min_window=_START_MIN_WINDOW,
                              grid_size=3, deadline=main_deadline, jumps=2, rng=rng))
    # 3-4. improve each start in an equal share of the remaining time; keep the best
    best = min(starts, key=lambda st: st.length)
    for k, state in enumerate(starts):
        now = time.perf_counter()
        share = now + max(main_deadline - now, 0.0) / (len(starts) - k)
        found = _improve(prob, state, share, rng, max_rounds, budget)
        if found.length < best.length:
            best = found
    # final polish of the best solution
    return _refine(prob, best, window=0.02, min_window=1e-6, grid_size=5, deadline=deadline)


def _improve(prob: _Problem, state: _State, deadline: float, rng: np.random.Generator,
             max_rounds: int | None, budget: float) -> _State:
    """Iterated local search from one start until the deadline (or ``max_rounds``)."""
    best = state.copy()
    # or-opt candidates: uniform set relative to the current configuration
    gp = np.repeat(np.arange(8) * (_TWO_PI / 8), 8)
    gt = np.tile(np.arange(8) * (_TWO_PI / 8), 8)
    cand = (gp, gt)
    rounds = 0
    while time.perf_counter() < deadline:
        # 3. reorder the current configurations (LKH), then local search on the order
        if _USE_LKH_REORDER:
            state = _lkh_reorder(prob, state, rng, 0.05 * budget)
        state = _local_search(prob, state, cand, rng, deadline)
        state = _refine(prob, state, window=math.pi / 32, min_window=0.01, grid_size=3,
                        deadline=deadline, jumps=2, rng=rng, global_first=_GLOBAL_FIRST)
        if state.length < best.length - 1e-9:
            best = state.copy()
        rounds += 1
        if max_rounds is not None and rounds >= max_rounds:
            break
        # 4. perturb the best solution
        state = _perturb(prob, best, rng)
    log.debug("DTSPN start: %d rounds, length %.6f", rounds, best.length)
    return best


def _local_search(prob: _Problem, state: _State, cand: tuple[np.ndarray, np.ndarray],
                  rng: np.random.Generator, deadline: float) -> _State:
    """Covered-region, or-opt and 2-opt moves (first improvement) until none improves.

    Or-opt keeps "don't look" marks: a region is tried again only after a move changed
    the tour near it.
    """
    active = {int(r) for r in state.order}
    while time.perf_counter() < deadline:
        new = _try_cover(prob, state)
        if new is None:
            new = _try_or_opt(prob, state, cand, rng, deadline, active=active)
        if new is None:
            new = _try_two_opt(prob, state, deadline)
            if new is not None:
                active = {int(r) for r in new.order}
        if new is None:
            break
        state = new
    return state


def _perturb(prob: _Problem, state: _State, rng: np.random.Generator) -> _State:
    """Random segment reversal or double bridge, then re-optimize around the junctions."""
    n = state.order.shape[0]
    new = state.copy()
    if n < 4:
        return new
    if rng.random() < 0.5:
        i, j = sorted(rng.choice(n, size=2, replace=False).tolist())
        new.order[i:j + 1] = state.order[i:j + 1][::-1]
        new.phi[i:j + 1] = state.phi[i:j + 1][::-1]
        new.theta[i:j + 1] = np.mod(state.theta[i:j + 1][::-1] + math.pi, _TWO_PI)
        touched = [i, j]
    else:
        a, b, c = sorted(rng.choice(np.arange(1, n), size=3, replace=False).tolist())
        idx = np.r_[0:a, b:c, a:b, c:n]
        new.order, new.phi, new.theta = state.order[idx], state.phi[idx], state.theta[idx]
        touched = [0, a - 1, a, a + c - b - 1, a + c - b, c - 1, c % n, n - 1]
    new.length = _length(prob, new.order, new.phi, new.theta)
    affected = _neighbourhood(prob, n, touched)
    for window in (math.pi / 8, math.pi / 24):
        new = _local_reopt(prob, new, affected, window, 5)
    return new
