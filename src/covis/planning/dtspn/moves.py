"""Step 3-4: moves on the order (drop a covered visit, or-opt, 2-opt) and the
perturbation, each re-optimizing the configurations next to what it changed."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from covis.planning.dtspn.candidates import _local_reopt
from covis.planning.dtspn.instance import tour_legs
from covis.planning.dtspn.problem import _TWO_PI, _length, _Problem, _State
from covis.planning.dubins import dubins_lengths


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
        if prob.clock() >= deadline:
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
    for window, global_n in zip(prob.settings.eval_windows, (prob.settings.eval_global, 0, 0, 0), strict=False):
        cand = _local_reopt(prob, new, affected, window, prob.settings.eval_grid, global_n)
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
        if prob.clock() >= deadline:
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


def _cover_kernel() -> Any:
    """The compiled exact crossing of Dubins paths with circles (imported on first use)."""
    from covis.planning.dtspn._cover_jit import first_crossings

    return first_crossings


def _try_cover(prob: _Problem, state: _State, max_tries: int = 4,
               min_gain: float = 1e-6) -> _State | None:
    """Drop a visit whose disk the rest of the tour already crosses.

    Without region ``r`` the tour is shorter; if one of its legs crosses the boundary
    of disk ``r``, ``r`` is visited where that leg first crosses it. A sub-path of a
    shortest Dubins path is a shortest path, so the split leg keeps its length: the new
    tour is as long as the tour without ``r`` (up to rounding at the split point, which
    can turn a leg into a loop: the exact length is checked, and the next candidate
    tried, at most ``max_tries`` in all). The regions are tried by decreasing gain, the
    shortcut of the region's own two legs first, then the other legs in tour order;
    the crossings are exact (closed forms per segment, ``_cover_jit.first_crossings``).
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
    all_a = np.ascontiguousarray(np.vstack([leg_a, skip_a]))
    all_b = np.ascontiguousarray(np.vstack([leg_b, skip_b]))
    skip_len = dubins_lengths(skip_a, skip_b, prob.rho)[0]
    all_len = np.r_[legs, skip_len]
    gain = legs[inc] + legs[out] - skip_len
    least = max(1e-9, min_gain * float(legs.sum()))
    # a point p of a path of length L from a to b has |p - a| + |p - b| <= L: a leg
    # can enter disk r only if |c - a| + |c - b| - 2 r <= L (exact filter)
    regions = state.order[pos]
    c_t = prob.centers[regions]
    r_t = prob.radii[regions]
    tol = 1e-9 * (1.0 + float(all_len.max()))
    da = np.hypot(leg_a[None, :, 0] - c_t[:, None, 0], leg_a[None, :, 1] - c_t[:, None, 1])
    db = np.hypot(leg_b[None, :, 0] - c_t[:, None, 0], leg_b[None, :, 1] - c_t[:, None, 1])
    reach = da + db - 2.0 * r_t[:, None] <= legs[None, :] + tol  # (regions, legs)
    rows = np.arange(pos.size)
    reach[rows, inc] = False
    reach[rows, out] = False
    own = (np.hypot(*(skip_a[:, :2] - c_t).T) + np.hypot(*(skip_b[:, :2] - c_t).T)
           - 2.0 * r_t <= skip_len + tol)
    reach = np.c_[reach, np.diag(own)]  # column n_legs + t: region t's own shortcut
    reach[gain <= least] = False
    t_idx, leg_idx = np.nonzero(reach)
    if t_idx.size == 0:
        return None
    # grouped by leg for the kernel (one word per leg); the own shortcut's column is
    # n_legs + t, the leg index n_legs + t of all_a / all_b
    by_leg = np.argsort(leg_idx, kind="stable")
    t_idx, leg_idx = t_idx[by_leg], leg_idx[by_leg]
    hits = np.empty((t_idx.size, 4))
    _cover_kernel()(all_a, all_b, prob.rho, leg_idx, regions[t_idx], prob.centers,
                    prob.radii, hits)
    found = np.isfinite(hits[:, 0])
    tries = 0
    for t in np.argsort(-gain, kind="stable"):
        if gain[t] <= least or tries >= max_tries:
            break
        sel = np.flatnonzero(found & (t_idx == t))
        if sel.size == 0:
            continue
        # the own shortcut first (same place in the order), else the first leg
        sel = sel[np.argsort(np.where(leg_idx[sel] >= n_legs, -1, leg_idx[sel]), kind="stable")]
        k = int(sel[0])
        tries += 1
        new = _covered_state(prob, state, int(pos[t]), int(leg_idx[k]), n_legs, hits[k])
        if new.length < state.length - 1e-9:
            return new
    return None


def _covered_state(prob: _Problem, state: _State, p: int, leg: int, n_legs: int,
                   hit: np.ndarray) -> _State:
    """The tour with the visit at position ``p`` moved to crossing ``hit`` (arc length,
    x, y, heading) of leg ``leg`` (``>= n_legs``: its own shortcut)."""
    r = int(state.order[p])
    phi_r = math.atan2(hit[2] - prob.centers[r, 1], hit[1] - prob.centers[r, 0]) % _TWO_PI
    theta_r = float(np.mod(hit[3], _TWO_PI))
    if leg >= n_legs:  # the shortcut itself crosses the disk: same place in the order
        new = state.copy()
        new.phi[p], new.theta[p] = phi_r, theta_r
    else:
        at = leg if prob.start is not None else leg + 1
        order = np.insert(state.order, at, r)
        phi = np.insert(state.phi, at, phi_r)
        theta = np.insert(state.theta, at, theta_r)
        drop = p if p < at else p + 1
        new = _State(np.delete(order, drop), np.delete(phi, drop), np.delete(theta, drop), 0.0)
    new.length = _length(prob, new.order, new.phi, new.theta)
    return new


def _perturb(prob: _Problem, state: _State, rng: np.random.Generator) -> _State:
    """Random segment reversal, double bridge or block move (``settings.block_kick``,
    closed tours without a fixed start), then re-optimize around the junctions."""
    n = state.order.shape[0]
    new = state.copy()
    if n < 4:
        return new
    kinds = 3 if prob.settings.block_kick and prob.closed and prob.start is None else 2
    kind = int(rng.integers(kinds))
    if kind == 2:
        new, touched = _block_kick(prob, state, rng)
    elif kind == 0:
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


def _block_kick(prob: _Problem, state: _State,
                rng: np.random.Generator) -> tuple[_State, list[int]]:
    """Closed tours without a fixed start: move a random block of 2 to n / 4 consecutive
    visits (either way round, headings flipped when reversed) to one of the three slots
    where the centres' detour is smallest (at random).

    A stretch of tour that visits a cluster from the wrong side cannot be moved by
    single-region or-opt (its other visits still hold the legs in place); moving the
    block as a whole can.
    """
    n = state.order.shape[0]
    size = int(rng.integers(2, max(3, n // 4 + 1)))
    i = int(rng.integers(n))
    idx = (i + np.arange(size)) % n
    rest = (i + size + np.arange(n - size)) % n
    c = prob.centers[state.order]
    a, b = c[rest], c[np.roll(rest, -1)]  # slot k: between rest[k] and rest[k + 1]
    head, tail = c[idx[0]], c[idx[-1]]
    base = np.hypot(*(b - a).T)
    fwd = np.hypot(*(head - a).T) + np.hypot(*(b - tail).T) - base
    bwd = np.hypot(*(tail - a).T) + np.hypot(*(b - head).T) - base
    cost = np.r_[fwd, bwd]
    cost[[a.shape[0] - 1, 2 * a.shape[0] - 1]] = np.inf  # the block's own slot
    finite = np.flatnonzero(np.isfinite(cost))
    if finite.size == 0:
        return state.copy(), []
    k = int(rng.choice(finite[np.argsort(cost[finite])[:3]]))
    rev, slot = divmod(k, a.shape[0])
    blk = idx[::-1] if rev else idx
    seq = np.r_[rest[:slot + 1], blk, rest[slot + 1:]]
    new = _State(state.order[seq].copy(), state.phi[seq].copy(), state.theta[seq].copy(), math.inf)
    if rev:
        new.theta[slot + 1:slot + 1 + size] = np.mod(new.theta[slot + 1:slot + 1 + size] + math.pi,
                                                     _TWO_PI)
    return new, [slot, slot + 1, slot + size, (slot + size + 1) % n, n - 1, 0]


def _tables_kernels() -> Any:
    """The compiled table evaluation of moves (imported on first use)."""
    from covis.planning.dtspn import _moves_jit

    return _moves_jit


@dataclass(frozen=True)
class _Layers:
    """The tour as layers of candidates for the table evaluation of moves: a fixed start
    is a layer of one (first, and last for a closed tour); the positions' layers hold
    the current configuration (candidate 0) and a window grid around it."""

    q: np.ndarray  # (N, M, 3)
    cnt: np.ndarray  # (N,)
    phi: np.ndarray  # (n, M) candidates of the positions (layer = position + off)
    theta: np.ndarray  # (n, M)
    off: int
    cyclic: bool
    arcs: np.ndarray  # (N, M, M) consecutive arcs


def _offsets(grid: int, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Product grid of offsets (phi, theta) with (0, 0) first."""
    g = np.linspace(-1.0, 1.0, grid) * half_width if grid > 1 else np.zeros(1)
    op, ot = (a.reshape(-1) for a in np.meshgrid(g, g, indexing="ij"))
    zero = np.flatnonzero((op == 0.0) & (ot == 0.0))
    rest = np.setdiff1d(np.arange(op.shape[0]), zero)
    first = np.r_[0.0], np.r_[0.0]
    return np.r_[first[0], op[rest]], np.r_[first[1], ot[rest]]


def _layers(prob: _Problem, state: _State) -> _Layers:
    n = state.order.shape[0]
    op, ot = _offsets(prob.settings.move_grid, prob.settings.move_window)
    m = op.shape[0]
    phi = state.phi[:, None] + op[None, :]
    theta = state.theta[:, None] + ot[None, :]
    qpos = prob.configs(state.order[:, None], phi, theta)
    parts = [qpos]
    counts = [np.full(n, m, dtype=np.int64)]
    off = 0
    if prob.start is not None:
        st = np.broadcast_to(prob.start, (1, m, 3))
        parts.insert(0, st)
        counts.insert(0, np.ones(1, dtype=np.int64))
        off = 1
        if prob.closed:
            parts.append(st)
            counts.append(np.ones(1, dtype=np.int64))
    q = np.ascontiguousarray(np.concatenate(parts, axis=0))
    cnt = np.concatenate(counts)
    cyclic = prob.closed and prob.start is None
    arcs = _tables_kernels().consecutive_arcs(q, cnt, cyclic, prob.rho)
    return _Layers(q, cnt, phi, theta, off, cyclic, arcs)


def _rebuild(prob: _Problem, lay: _Layers, extra_q: np.ndarray, extra_cnt: np.ndarray,
             extra_angles: list[tuple[int, np.ndarray, np.ndarray]],
             seq: np.ndarray) -> _State:
    """The state of the best choice over the layer sequence ``seq`` (ids into the layers
    followed by ``extra_q``); ``extra_angles[t]``: (region, phi, theta candidates) of
    extra layer ``t``."""
    big_n, m = lay.q.shape[:2]
    width = max(m, extra_q.shape[1])
    q = np.zeros((big_n + extra_q.shape[0], width, 3))
    q[:big_n, :m] = lay.q
    q[big_n:, :extra_q.shape[1]] = extra_q
    cnt = np.r_[lay.cnt, extra_cnt]
    choice = np.empty(seq.shape[0], dtype=np.int64)
    _tables_kernels().tour_value(q, cnt, lay.arcs, big_n, seq, lay.cyclic, prob.rho, choice)
    order: list[int] = []
    phis: list[float] = []
    thetas: list[float] = []
    n = lay.phi.shape[0]
    for layer, c in zip(seq.tolist(), choice.tolist(), strict=True):
        if layer >= big_n:
            region, ph, th = extra_angles[layer - big_n]
            order.append(region)
            phis.append(float(ph[c]))
            thetas.append(float(th[c]))
        elif lay.off <= layer < lay.off + n:
            pos = layer - lay.off
            order.append(-1 - pos)  # resolved by the caller's order below
            phis.append(float(lay.phi[pos, c]))
            thetas.append(float(lay.theta[pos, c]))
    return _State(np.array(order, dtype=np.int64), np.mod(np.array(phis), _TWO_PI),
                  np.mod(np.array(thetas), _TWO_PI), math.inf)


def _resolve(state: _State, new: _State) -> _State:
    """Region ids of the positions that :func:`_rebuild` marked ``-1 - position``."""
    marked = new.order < 0
    new.order[marked] = state.order[-1 - new.order[marked]]
    return new


def _try_or_opt_tables(prob: _Problem, state: _State, rng: np.random.Generator,
                       deadline: float, active: set[int] | None = None) -> _State | None:
    """Move one region elsewhere (first improvement over regions in random order), each
    move evaluated exactly over every position's window candidates and a full grid of
    the moved region's (prefix and suffix tables, ``_moves_jit.oropt_scan``)."""
    n = state.order.shape[0]
    if n < 3:
        return None
    kern = _tables_kernels()
    lay = _layers(prob, state)
    g = prob.settings.oropt_grid
    gp = np.r_[0.0, np.repeat(np.arange(g) * (_TWO_PI / g), g)[1:]]
    gt = np.r_[0.0, np.tile(np.arange(g) * (_TWO_PI / g), g)[1:]]
    allow_front = prob.start is None and not prob.closed
    allow_end = not prob.closed
    big_n = lay.q.shape[0]
    for pos in rng.permutation(n):
        if prob.clock() >= deadline:
            return None
        pos = int(pos)
        region = int(state.order[pos])
        if active is not None:
            if region not in active:
                continue
            active.discard(region)
        ph = state.phi[pos] + gp
        th = state.theta[pos] + gt
        cand = prob.configs(np.full(gp.shape[0], region), ph, th)
        p = pos + lay.off
        best, k = kern.oropt_scan(lay.q, lay.cnt, lay.arcs, p, cand,
                                  float(prob.centers[region, 0]), float(prob.centers[region, 1]),
                                  lay.cyclic, allow_front, allow_end,
                                  prob.settings.oropt_slots, state.length - 1e-9, prob.rho)
        if not best < state.length - 1e-9:
            continue
        if lay.cyclic:
            reduced = (p + 1 + np.arange(big_n - 1)) % big_n
        else:
            reduced = np.delete(np.arange(big_n), p)
        seq = np.insert(reduced, k + 1, big_n)
        new = _rebuild(prob, lay, cand[None], np.array([gp.shape[0]]), [(region, ph, th)], seq)
        new = _resolve(state, new)
        new.length = _length(prob, new.order, new.phi, new.theta)
        if new.length < state.length - 1e-9:
            if active is not None:
                at = int(np.flatnonzero(new.order == region)[0])
                for d in (-2, -1, 0, 1, 2):
                    active.add(int(new.order[(at + d) % n]))
                for d in (-1, 1):  # the old neighbours of the region
                    active.add(int(state.order[(pos + d) % n]))
            return new
    return None


def _try_two_opt_tables(prob: _Problem, state: _State, deadline: float) -> _State | None:
    """Best segment reversal (headings flipped), evaluated exactly over every position's
    window candidates (``_moves_jit.two_opt_scan``)."""
    n = state.order.shape[0]
    if n < 3 or prob.clock() >= deadline:
        return None
    lay = _layers(prob, state)
    big_n = lay.q.shape[0]
    qf = lay.q.copy()
    qf[..., 2] = np.mod(qf[..., 2] + math.pi, _TWO_PI)
    if lay.cyclic:
        lo, hi = 1, big_n - 1
    else:
        lo, hi = lay.off, lay.off + n - 1
    best, i, j = _tables_kernels().two_opt_scan(lay.q, qf, lay.cnt, lay.arcs, lo, hi,
                                                lay.cyclic, state.length - 1e-9, prob.rho)
    if not best < state.length - 1e-9:
        return None
    seq = np.r_[np.arange(i), big_n + np.arange(j, i - 1, -1), np.arange(j + 1, big_n)]
    angles = [(int(state.order[k - lay.off]), lay.phi[k - lay.off],
               lay.theta[k - lay.off] + math.pi) for k in range(big_n)
              if lay.off <= k < lay.off + n]
    # extra layer t is the flipped layer t (start layers never enter the span)
    pad = [(-1, np.zeros(1), np.zeros(1))] * lay.off
    new = _rebuild(prob, lay, qf, lay.cnt, pad + angles, seq)
    new = _resolve(state, new)
    new.length = _length(prob, new.order, new.phi, new.theta)
    return new if new.length < state.length - 1e-9 else None
