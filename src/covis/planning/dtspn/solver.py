"""The DTSPN driver: validation, starts, iterated local search, polish (``solve_dtspn``)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from covis.errors import PlanningError
from covis.planning.dtspn.candidates import (
    _apply_choice,
    _refine,
    _repair_loops,
    _uniform_candidates,
)
from covis.planning.dtspn.dp import _dp
from covis.planning.dtspn.instance import DtspnTour, tour_legs
from covis.planning.dtspn.moves import (
    _perturb,
    _try_cover,
    _try_or_opt,
    _try_or_opt_tables,
    _try_two_opt,
    _try_two_opt_tables,
)
from covis.planning.dtspn.problem import _TWO_PI, _length, _Problem, _State
from covis.planning.dtspn.settings import DtspnSettings
from covis.planning.dtspn.starts import _initial_orders, _orient_open
from covis.planning.dubins import dubins_lengths
from covis.planning.gtsp import solve_gtsp

__all__ = ["solve_dtspn"]

log = logging.getLogger("covis.planning.dtspn")

# Visit points are put at radius * (1 - _INSET) so that rounding never lands outside.
_INSET = 1e-12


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
    settings: DtspnSettings | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> DtspnTour:
    """Short Dubins tour (``closed``) or path (``closed=False``) touching every disk.

    ``start`` fixes the first configuration (not a region); regions containing the
    start position are visited there. ``time_limit_s`` bounds the search;
    ``max_rounds`` (perturbation rounds, default unlimited) makes the run independent
    of the machine's speed: with it and a generous time limit the result depends
    only on the inputs and ``rng``. ``settings``: the search knobs (default
    ``DtspnSettings()``). ``clock``: what ``time_limit_s`` is measured on (default
    wall-clock ``time.perf_counter``; ``time.process_time`` gives a CPU-time budget,
    which a loaded machine does not shrink).
    """
    t0 = clock()
    centers, radii, rho_f, st = _validate(centers_xy, radii_m, rho, start)
    if not math.isfinite(time_limit_s) or time_limit_s <= 0:
        raise PlanningError(f"time limit must be positive, got {time_limit_s!r}")
    deadline = t0 + 0.9 * float(time_limit_s)  # margin for the last pass and the output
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

    # inset relative to the radius, and at least a few rounding units of the coordinates
    # (tiny disks far from the origin: c + r cos(phi) must still land inside)
    r_todo = radii[todo]
    slack = np.maximum(r_todo * _INSET,
                       8.0 * np.finfo(np.float64).eps * (np.abs(centers[todo]).max(axis=1) + r_todo))
    prob = _Problem(centers[todo], np.maximum(r_todo - slack, 0.5 * r_todo), rho_f, st, closed,
                    settings if settings is not None else DtspnSettings(), clock)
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
    budget = max(deadline - prob.clock(), 1e-3)
    polish = 0.08 * budget
    main_deadline = deadline - polish
    # 1. candidate orders; 2. for each, coarse uniform sampling (one DP), then windowed
    # refinement of the ``refine_starts`` shortest coarse tours
    coarse: list[_State] = []
    starts_until = prob.clock() + prob.settings.start_share * (main_deadline - prob.clock())
    for order in _initial_orders(prob, 0.2 * budget, rng):
        if coarse and prob.clock() >= starts_until:
            break  # the rest of the time goes to the local search
        state = _State(_orient_open(prob, order), np.zeros(n), np.zeros(n), math.inf)
        g = (prob.settings.coarse_grid_free if prob.closed and prob.start is None
             else prob.settings.coarse_grid)
        phi, theta = _uniform_candidates(state, g, g, rng)
        state.length, choice = _dp(prob, state.order, phi, theta)
        _apply_choice(state, phi, theta, choice)
        coarse.append(state)
    coarse.sort(key=lambda st: st.length)
    keep = prob.settings.refine_starts
    starts: list[_State] = []
    for state in coarse[:keep] if keep > 0 else coarse:
        if starts and prob.clock() >= starts_until:
            break
        starts.append(_refine(prob, state, window=math.pi / 8, min_window=prob.settings.start_min_window,
                              grid_size=3, deadline=main_deadline, jumps=2, rng=rng,
                              max_passes=prob.settings.start_passes))
        starts[-1] = _repair_loops(prob, starts[-1], prob.settings.loop_repairs, main_deadline)
        log.debug("DTSPN start %d: length %.6f (coarse %.6f) at %.3f s", len(starts),
                  starts[-1].length, state.length, prob.clock() - (deadline - budget))
    # 3-4. improve each start in an equal share of the remaining time; keep the best
    best = min(starts, key=lambda st: st.length)
    chosen = sorted(starts, key=lambda st: st.length)[:max(1, prob.settings.improve_starts)]
    for k, state in enumerate(chosen):
        now = prob.clock()
        share = now + max(main_deadline - now, 0.0) / (len(chosen) - k)
        found = _improve(prob, state, share, rng, max_rounds, budget)
        if found.length < best.length:
            best = found
    # final polish of the best solution
    best = _repair_loops(prob, best, prob.settings.loop_repairs, deadline)
    return _refine(prob, best, window=0.02, min_window=1e-6, grid_size=5, deadline=deadline)


def _improve(prob: _Problem, state: _State, deadline: float, rng: np.random.Generator,
             max_rounds: int | None, budget: float) -> _State:
    """Iterated local search from one start until the deadline (or ``max_rounds``)."""
    best = state.copy()
    # or-opt candidates: uniform set relative to the current configuration
    g = prob.settings.oropt_grid
    gp = np.repeat(np.arange(g) * (_TWO_PI / g), g)
    gt = np.tile(np.arange(g) * (_TWO_PI / g), g)
    cand = (gp, gt)
    rounds = 0
    while prob.clock() < deadline:
        # 3. reorder the current configurations (LKH), then local search on the order
        if prob.settings.lkh_reorder:
            state = _lkh_reorder(prob, state, rng, 0.05 * budget)
        state = _local_search(prob, state, cand, rng, deadline)
        state = _refine(prob, state, window=math.pi / 32, min_window=0.01, grid_size=3,
                        deadline=deadline, jumps=2, rng=rng, global_first=prob.settings.global_first,
                        max_passes=prob.settings.round_passes)
        state = _repair_loops(prob, state, prob.settings.loop_repairs, deadline)
        log.debug("DTSPN round %d: length %.6f (best %.6f) at %.3f", rounds, state.length,
                  best.length, prob.clock())
        if state.length < best.length - 1e-9:
            best = state.copy()
        rounds += 1
        if max_rounds is not None and rounds >= max_rounds:
            break
        # 4. perturb the best solution
        state = _perturb(prob, best, rng)
    log.debug("DTSPN improve: %d rounds, length %.6f at %.3f", rounds, best.length, prob.clock())
    return best


def _local_search(prob: _Problem, state: _State, cand: tuple[np.ndarray, np.ndarray],
                  rng: np.random.Generator, deadline: float) -> _State:
    """Or-opt, 2-opt and covered-region moves (first improvement) until none improves
    (the covered-region test first at every step with ``settings.cover_first``).

    Or-opt keeps "don't look" marks: a region is tried again only after a move changed
    the tour near it.
    """
    active = {int(r) for r in state.order}
    first = prob.settings.cover_first
    tables = prob.settings.table_moves
    while prob.clock() < deadline:
        new = _try_cover(prob, state) if first else None
        if new is None:
            if tables:
                new = _try_or_opt_tables(prob, state, rng, deadline, active=active)
            else:
                new = _try_or_opt(prob, state, cand, rng, deadline, active=active)
        if new is None:
            new = (_try_two_opt_tables(prob, state, deadline) if tables
                   else _try_two_opt(prob, state, deadline))
            if new is not None:
                active = {int(r) for r in new.order}
        if new is None and not first:
            new = _try_cover(prob, state)
            if new is not None:
                active = {int(r) for r in new.order}
        if new is None:
            break
        state = new
    return state
