"""Candidate configurations per region and their DP refinement: uniform grids,
windows around the current choice, chord-informed points, shrinking-window passes."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from covis.planning.dtspn.dp import _dp, _dp_chain, _dp_skip, _runs
from covis.planning.dtspn.instance import tour_legs
from covis.planning.dtspn.problem import _TWO_PI, _length, _Problem, _State
from covis.planning.dubins import dubins_lengths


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
        pred = np.zeros((grp.size, 3))       # rows without a predecessor stay unused
        pred[grp > 0] = q[grp[grp > 0] - 1]
        first = grp == 0
        if cyclic:
            pred[first] = q[n - 1]
        elif prob.start is not None:
            pred[first] = prob.start
        has_succ = (grp < n - 1) | prob.closed
        succ = np.zeros((grp.size, 3))
        succ[grp < n - 1] = q[grp[grp < n - 1] + 1]
        last = grp == n - 1
        if prob.closed:
            succ[last] = q[0] if cyclic else prob.start
        a = np.vstack([np.repeat(pred, m, axis=0), cand.reshape(-1, 3)])
        b = np.vstack([cand.reshape(-1, 3), np.repeat(succ, m, axis=0)])
        legs = dubins_lengths(a, b, prob.rho)[0]
        half = grp.size * m
        # a missing leg adds 0 (not 0 * its length: an unreachable leg's inf would give NaN)
        cost += np.where(has_pred[:, None], legs[:half].reshape(grp.size, m), 0.0)
        cost += np.where(has_succ[:, None], legs[half:].reshape(grp.size, m), 0.0)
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
            global_first: int = 0, max_passes: int | None = None) -> _State:
    """Iterated DP over shrinking windows around the current configurations (at most
    ``max_passes`` DP passes)."""
    grid = np.linspace(-1.0, 1.0, grid_size)
    w = window
    best = _coordinate_sweep(prob, state) if sweep and prob.clock() < deadline else state.copy()
    first = True
    passes = 0
    skips = 0
    while (w >= min_window and prob.clock() < deadline
           and (max_passes is None or passes < max_passes)):
        phi, theta = _window_candidates(best, w, w, grid)
        if first and global_first and rng is not None:
            # one pass over a full uniform grid per region: escapes loops and poor basins
            jp, jt = _uniform_candidates(best, global_first, global_first, rng)
            phi = np.concatenate([phi, jp[:, 1:]], axis=1)
            theta = np.concatenate([theta, jt[:, 1:]], axis=1)
        if prob.settings.informed:
            ip, it = _informed_candidates(prob, best)
            phi = np.concatenate([phi, ip], axis=1)
            theta = np.concatenate([theta, it], axis=1)
        if jumps and rng is not None and not (first and global_first):
            # a few random global candidates per region let the DP leave a poor basin
            jp, jt = _uniform_candidates(best, jumps, jumps, rng)
            phi = np.concatenate([phi, jp[:, 1:]], axis=1)
            theta = np.concatenate([theta, jt[:, 1:]], axis=1)
        skip = (prob.settings.max_skip > 0 and phi.shape[1] <= prob.settings.skip_max_candidates
                and (prob.settings.skip_passes is None or skips < prob.settings.skip_passes))
        skips += skip
        cand = _skip_pass(prob, best, phi, theta, passes) if skip else None
        if cand is None:
            length, choice = _dp(prob, best.order, phi, theta)
            cand = best.copy()
            _apply_choice(cand, phi, theta, choice)
            cand.length = length
        first = False
        passes += 1
        if cand.length < best.length - 1e-12:
            best = cand
        else:
            w *= 0.5
    return best


def _skip_pass(prob: _Problem, state: _State, phi: np.ndarray, theta: np.ndarray,
               count: int) -> _State | None:
    """One :func:`_dp_skip` pass; a closed tour is rotated by a different amount each
    pass (``count``) so that no region stays the DP's fixed first or last layer."""
    n = state.order.shape[0]
    if n < 3:
        return None
    rot = (count * 7 + 3) % n if prob.closed and prob.start is None else 0
    roll = np.roll(np.arange(n), -rot)
    rolled = _State(state.order[roll], state.phi[roll], state.theta[roll], state.length)
    length, choice = _dp_skip(prob, rolled.order, phi[roll], theta[roll], prob.settings.max_skip)
    return _apply_skip_choice(prob, rolled, phi[roll], theta[roll], choice, length)


def _place_kernel() -> Any:
    """The compiled placement of skipped visits (imported on first use)."""
    from covis.planning.dtspn._dp_jit import place_skipped

    return place_skipped


def _apply_skip_choice(prob: _Problem, state: _State, phi: np.ndarray, theta: np.ndarray,
                       choice: np.ndarray, dp_length: float) -> _State | None:
    """The state of a :func:`_dp_skip` choice: skipped regions are visited where the
    straight middle segment of the leg that passes through them meets their circle, in
    the order along that leg.

    Returns None if a crossing cannot be placed or the tour so made is longer than the
    DP's ``dp_length`` (then the plain DP is the fallback).
    """
    n = state.order.shape[0]
    idx = np.arange(n)
    new = state.copy()
    kept = choice >= 0
    new.phi[kept] = np.mod(phi[idx[kept], choice[kept]], _TWO_PI)
    new.theta[kept] = np.mod(theta[idx[kept], choice[kept]], _TWO_PI)
    if not kept.all():
        q = prob.configs(new.order, new.phi, new.theta)
        out = np.empty_like(q)
        order = new.order.copy()
        if not _place_kernel()(q, order, kept, prob.centers, prob.radii, prob.rho, out):
            return None
        c = prob.centers[order]
        new.order = order
        new.phi = np.mod(np.arctan2(out[:, 1] - c[:, 1], out[:, 0] - c[:, 0]), _TWO_PI)
        new.theta = np.mod(out[:, 2], _TWO_PI)
        # kept visits keep their exact angles (atan2 of the recomputed point may round)
        new.phi[kept] = np.mod(phi[idx[kept], choice[kept]], _TWO_PI)
    new.length = _length(prob, new.order, new.phi, new.theta)
    return new if new.length <= dp_length + 1e-9 * max(1.0, dp_length) else None


def _repair_loops(prob: _Problem, state: _State, count: int, deadline: float,
                  global_n: int = 8) -> _State:
    """Re-choose the configurations around the ``count`` legs that exceed their chord the
    most, over a full uniform grid per region (a heading about pi off makes a loop of
    about 2 pi rho that shrinking windows cannot undo); keep what is shorter."""
    n = state.order.shape[0]
    if n < 3 or count <= 0:
        return state
    q = prob.configs(state.order, state.phi, state.theta)
    legs = tour_legs(q, prob.rho, closed=prob.closed, start=prob.start)
    seq = q if prob.start is None else np.vstack([prob.start[None, :], q])
    nxt = np.roll(seq, -1, axis=0)[:legs.shape[0]]
    excess = legs - np.hypot(*(nxt[:, :2] - seq[:legs.shape[0], :2]).T)
    off = 1 if prob.start is not None else 0
    cyclic = prob.closed and prob.start is None
    best = state
    for leg in np.argsort(-excess)[:count]:
        if excess[leg] < 0.5 * math.pi * prob.rho or prob.clock() >= deadline:
            break
        k = int(leg) - off  # the leg runs from position k to k + 1
        affected = np.zeros(n, dtype=bool)
        for d in (-1, 0, 1, 2):
            kk = (k + d) % n if cyclic else k + d
            if 0 <= kk < n:
                affected[kk] = True
        cand = _local_reopt(prob, best, affected, math.pi / 16, 3, global_n)
        cand.length = _length(prob, cand.order, cand.phi, cand.theta)
        if cand.length < best.length - 1e-9:
            best = cand
    return best
