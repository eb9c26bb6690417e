"""Compiled (numba) kernel of :func:`covis.planning.timing.advance_jointly`'s step loop
(and ``first_clear_delay``, the start-delay search of the trackers' coordination).

The same per-step rules as the pure-Python loop (``advance_jointly_python``, kept as the
reference and checked against this kernel in the tests): each MAV's three options (go,
hold, brake), the braking reaches, the FoV window test (sweep invariant or pairwise),
the MAV-MAV separation of the stretches (pairwise and against the other trackers'
occupancy), the priority yield test, the best-scoring admissible combination among the
first ``_MAX_TRIES`` (with the "finish one at a time" look-ahead, whose permutations
move to the front when they work), the always-valid fallback and the standstill count.
Expressions are written in the same order as the Python ones (no fastmath), so that
both produce the same histories up to rounding of numpy's reductions.

Paths are passed concatenated: ``off[j]:off[j + 1]`` are MAV j's samples in ``s``,
``v``, ``vf``, ``suf_lo``, ``suf_hi``, ``xyz`` and ``occ``; ``boff`` likewise in the
bearing blocks ``bmin``/``bmax`` (``BLOCK`` samples each). Imported lazily (numba is
slow to import); compiled on first use and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

BLOCK = 8
SEP_STRIDE = 10
TERMINAL_M = 0.3
MAX_TRIES = 4
STUCK_STEPS = 200
YIELD_TOL_M = 0.015  # a sample or so of path: the 'comes no closer' test's slack
YIELD_AHEAD_M = 15.0

# status codes of advance_kernel
FINISHED = 0      # every MAV arrived
EXHAUSTED = 1     # max_steps taken
STEP_LIMIT = 2    # a MAV cannot arrive within the steps left
BLOCKED = 3       # standstill with nothing admissible


@njit(cache=True, inline="always")
def _pmin(x: float, y: float) -> float:
    return y if y < x else x  # Python's min(x, y)


@njit(cache=True, inline="always")
def _pmax(x: float, y: float) -> float:
    return y if y > x else x  # Python's max(x, y)


@njit(cache=True, inline="always")
def _bisect_right(a: np.ndarray, o0: int, n: int, q: float) -> int:
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if q < a[o0 + mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, inline="always")
def _bisect_left(a: np.ndarray, o0: int, n: int, q: float) -> int:
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if a[o0 + mid] < q:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, inline="always")
def _index(s: np.ndarray, o0: int, n: int, q: float) -> int:
    i = _bisect_right(s, o0, n, q) - 1
    return i if i > 0 else 0


@njit(cache=True, inline="always")
def _index_up(s: np.ndarray, o0: int, n: int, q: float) -> int:
    i = _bisect_left(s, o0, n, q)
    return i if i < n - 1 else n - 1


@njit(cache=True, inline="always")
def _interp(vals: np.ndarray, s: np.ndarray, o0: int, n: int, q: float) -> float:
    i = _bisect_right(s, o0, n, q) - 1
    if i < 0:
        return float(vals[o0])
    s0, s1 = s[o0 + i], s[o0 + i + 1]
    w = (q - s0) / (s1 - s0) if s1 > s0 else 0.0
    return float(vals[o0 + i] + w * (vals[o0 + i + 1] - vals[o0 + i]))


@njit(cache=True, inline="always")
def _step(s: float, v: float, acc: float, dt: float, length: float) -> tuple[float, float]:
    v_new = v + acc * dt
    if v_new < 0.0:
        s_new = s + (v * v / (-2.0 * acc) if acc < 0.0 else 0.0)
        v_new = 0.0
    else:
        s_new = s + 0.5 * (v + v_new) * dt
    if s_new >= length - 1e-12:
        return length, 0.0
    return s_new, v_new


@njit(cache=True)
def _min_dist(xyz: np.ndarray, a0: int, a_i0: int, a_i1: int,
              b0: int, b_i0: int, b_i1: int) -> float:
    """Smallest distance between two strided point sets: samples ``i0, i0 + stride, ...
    < i1`` and ``i1`` of the paths starting at rows ``a0`` / ``b0``."""
    best = math.inf
    ia = a_i0
    while True:
        if ia >= a_i1:
            ia = a_i1
        pa = a0 + ia
        ib = b_i0
        while True:
            if ib >= b_i1:
                ib = b_i1
            pb = b0 + ib
            dx = xyz[pa, 0] - xyz[pb, 0]
            dy = xyz[pa, 1] - xyz[pb, 1]
            dz = xyz[pa, 2] - xyz[pb, 2]
            d = dx * dx + dy * dy + dz * dz
            if d < best:
                best = d
            if ib == b_i1:
                break
            ib += SEP_STRIDE
        if ia == a_i1:
            break
        ia += SEP_STRIDE
    return math.sqrt(best)


@njit(cache=True)
def completion_exists(wl: np.ndarray, wh: np.ndarray, sl: np.ndarray, sh: np.ndarray,
                      en: np.ndarray, window: float, perms: np.ndarray) -> bool:
    """``covis.planning.timing._completion_exists`` on a (P, K) array of permutations
    (the one that worked moves to the front, in place)."""
    k = en.shape[0]
    lo_w = np.empty(k)
    hi_w = np.empty(k)
    for n_p in range(perms.shape[0]):
        for q in range(k):
            lo_w[q] = wl[q]
            hi_w[q] = wh[q]
        ok = True
        for pj in range(k):
            j = perms[n_p, pj]
            for q in range(k):
                if q == j:
                    continue
                if sh[j] - lo_w[q] > window or hi_w[q] - sl[j] > window:
                    ok = False
                    break
                for r in range(q + 1, k):
                    if r != j and (hi_w[q] - lo_w[r] > window or hi_w[r] - lo_w[q] > window):
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
            lo_w[j] = en[j]
            hi_w[j] = en[j]
        if ok:
            if n_p:
                row = perms[n_p].copy()
                for i in range(n_p, 0, -1):
                    perms[i] = perms[i - 1]
                perms[0] = row
            return True
    return False


@njit(cache=True)
def advance_kernel(s_arr: np.ndarray, v_arr: np.ndarray, vf_arr: np.ndarray,
                   suf_lo: np.ndarray, suf_hi: np.ndarray, xyz: np.ndarray, occ: np.ndarray,
                   off: np.ndarray, bmin: np.ndarray, bmax: np.ndarray, boff: np.ndarray,
                   decel: np.ndarray, lengths: np.ndarray, step_top: np.ndarray,
                   ends: np.ndarray, priority: np.ndarray, has_priority: bool,
                   order_rank: np.ndarray, order_gap: float, combos: np.ndarray, perms: np.ndarray, dt: float, a: float,
                   window: float, has_window: bool, sig: float, sep: float, has_sep: bool,
                   has_occ: bool, release: int, hold_steps: int, max_steps: int,
                   hist_s: np.ndarray, hist_v: np.ndarray) -> tuple[int, int]:
    """The step loop; returns (status, rows of ``hist_s``/``hist_v`` written). Rows
    ``0..hold_steps`` are at rest; a ``BLOCKED`` or ``STEP_LIMIT`` return leaves the
    state the test was made in as the last row. ``order_gap > 0`` (with a sweep): the
    bearing order of ``order_rank`` (``timing.advance_jointly_python``'s
    ``bearing_order``)."""
    k = lengths.shape[0]
    n_c = combos.shape[0]
    s = np.zeros(k)
    v = np.zeros(k)
    for r in range(hold_steps + 1):
        for j in range(k):
            hist_s[r, j] = 0.0
            hist_v[r, j] = 0.0
    row = hold_steps
    done = np.zeros(k, dtype=np.bool_)
    opt_s = np.empty((k, 3))
    opt_v = np.empty((k, 3))
    lo = np.empty((k, 3))
    hi = np.empty((k, 3))
    sl = np.empty((k, 3))
    sh = np.empty((k, 3))
    reach = np.empty((k, 3))
    win_ok = np.ones(n_c, dtype=np.bool_)
    sep_ok = np.ones(n_c, dtype=np.bool_)
    yld_ok = np.ones(n_c, dtype=np.bool_)
    score = np.empty(n_c)
    used = np.zeros(n_c, dtype=np.bool_)
    fit2 = np.empty((3, 3), dtype=np.bool_)
    fit1 = np.empty(3, dtype=np.bool_)
    remaining = np.empty(k)
    choice = np.zeros(k, dtype=np.int64)
    cw_lo = np.empty(k)
    cw_hi = np.empty(k)
    c_sl = np.empty(k)
    c_sh = np.empty(k)
    new_s = np.empty(k)
    new_v = np.empty(k)
    here = np.empty(3)
    centre = np.empty(3)
    pred = np.full(k, -1, dtype=np.int64)
    top_prev = np.empty(k)
    for j in range(k):  # the stretch at rest at the start: the first bearing block
        top_prev[j] = bmax[boff[j]] if sig > 0 else -bmin[boff[j]]
    ordered = order_gap > 0.0 and sig != 0.0 and has_window and k > 1
    stuck = 0
    half_a_dt2 = 0.5 * a * dt * dt
    constrained = has_window or has_sep
    for it in range(max_steps):
        step_index = row
        all_done = True
        for j in range(k):
            done[j] = s[j] >= lengths[j] and v[j] == 0.0
            all_done = all_done and done[j]
        if all_done:
            return FINISHED, row + 1
        left = max_steps - it - 1
        for j in range(k):
            if not done[j] and (lengths[j] - s[j]) > left * step_top[j]:
                return STEP_LIMIT, row + 1
        # the options of every MAV
        for j in range(k):
            o0 = off[j]
            n = off[j + 1] - o0
            if done[j]:
                for o in range(3):
                    opt_s[j, o] = lengths[j]
                    opt_v[j, o] = 0.0
                continue
            look = s[j] + v[j] * dt + 0.5 * a * dt * dt
            sp_look = 0.0 if look >= lengths[j] else _interp(v_arr, s_arr, o0, n, look)
            sp_here = 0.0 if s[j] >= lengths[j] else _interp(v_arr, s_arr, o0, n, s[j])
            vt = _pmin(sp_look, sp_here)
            a_go = _pmin(_pmax((vt - v[j]) / dt, -a), a)
            rem = lengths[j] - s[j]
            if rem < TERMINAL_M:
                if v[j] == 0.0 and rem <= half_a_dt2:
                    a_go = 2.0 * rem / (dt * dt)
                elif v[j] > 0.0 and v[j] * v[j] >= 0.9 * 2.0 * decel[j] * rem:
                    last = o0 + n - 1
                    f_look = vf_arr[last] if look >= lengths[j] else _interp(vf_arr, s_arr, o0, n, look)
                    f_here = vf_arr[last] if s[j] >= lengths[j] else _interp(vf_arr, s_arr, o0, n, s[j])
                    vf = _pmin(f_look, f_here)
                    a_free = _pmin(_pmax((vf - v[j]) / dt, -a), a)
                    a_go = _pmax(-a, _pmin(a_free, -v[j] * v[j] / (2.0 * rem)))
            for o in range(3):
                acc = a_go if o == 0 else (_pmin(0.0, a_go) if o == 1 else -a)
                opt_s[j, o], opt_v[j, o] = _step(s[j], v[j], acc, dt, lengths[j])
            if v[j] == 0.0 and rem <= half_a_dt2:
                opt_s[j, 0] = lengths[j]
                opt_v[j, 0] = 0.0
        for j in range(k):
            for o in range(3):
                w = opt_v[j, o]
                reach[j, o] = _pmin(opt_s[j, o] + w * w / (2.0 * a) + w * dt, lengths[j])
        if not constrained:
            for j in range(k):
                choice[j] = 0
        else:
            for c in range(n_c):
                win_ok[c] = True
                sep_ok[c] = True
                yld_ok[c] = True
            if has_window:
                for j in range(k):
                    o0 = off[j]
                    n = off[j + 1] - o0
                    b_off = boff[j]
                    for o in range(3):
                        q0 = opt_s[j, o]
                        i0 = _index(s_arr, o0, n, q0)
                        i1 = _bisect_left(s_arr, o0, n, reach[j, o])
                        if i1 > n - 1:
                            i1 = n - 1
                        b0 = i0 // BLOCK
                        b1 = i1 // BLOCK + 1
                        mn = bmin[b_off + b0]
                        mx = bmax[b_off + b0]
                        for b in range(b0 + 1, b1):
                            mn = _pmin(mn, bmin[b_off + b])
                            mx = _pmax(mx, bmax[b_off + b])
                        lo[j, o] = mn
                        hi[j, o] = mx
                        sl[j, o] = suf_lo[o0 + i0]
                        sh[j, o] = suf_hi[o0 + i0]
                if k > 1:
                    for c in range(n_c):
                        gmax = -math.inf
                        for j in range(k):
                            cj = combos[c, j]
                            if sig != 0.0:
                                top = hi[j, cj] if sig > 0 else -lo[j, cj]
                            else:
                                top = hi[j, cj]
                            for q in range(k):
                                if q == j:
                                    continue
                                cq = combos[c, q]
                                if sig != 0.0:
                                    other = sl[q, cq] if sig > 0 else -sh[q, cq]
                                else:
                                    other = lo[q, cq]
                                g = top - other
                                if g > gmax:
                                    gmax = g
                        win_ok[c] = gmax <= window
                    if ordered:
                        # the nearest unfinished MAV ranked before each unfinished one
                        for j in range(k):
                            pred[j] = -1
                            if done[j]:
                                continue
                            for q in range(k):
                                if (q != j and not done[q] and order_rank[q] < order_rank[j]
                                        and (pred[j] < 0 or order_rank[q] > order_rank[pred[j]])):
                                    pred[j] = q
                        for c in range(n_c):
                            if not win_ok[c]:
                                continue
                            for j in range(k):
                                q = pred[j]
                                if q < 0:
                                    continue
                                cj = combos[c, j]
                                cq = combos[c, q]
                                top = hi[j, cj] if sig > 0 else -lo[j, cj]
                                other = sl[q, cq] if sig > 0 else -sh[q, cq]
                                if top > _pmax(other - order_gap, top_prev[j]):
                                    win_ok[c] = False
                                    break
            if has_sep:
                if has_occ:
                    for j in range(k):
                        o0 = off[j]
                        n = off[j + 1] - o0
                        i0 = _index(s_arr, o0, n, s[j])
                        all_free = True
                        for o in range(3):
                            iu = _index_up(s_arr, o0, n, reach[j, o])
                            m = occ[o0 + i0]
                            for i in range(i0 + 1, iu + 1):
                                if occ[o0 + i] > m:
                                    m = occ[o0 + i]
                            fit1[o] = m < step_index
                            all_free = all_free and fit1[o]
                        if not all_free:
                            for c in range(n_c):
                                sep_ok[c] = sep_ok[c] and fit1[combos[c, j]]
                for j in range(k):
                    oj = off[j]
                    nj = off[j + 1] - oj
                    ij = _index(s_arr, oj, nj, s[j])
                    rj = _pmax(_pmax(reach[j, 0], reach[j, 1]), reach[j, 2])
                    for q in range(j + 1, k):
                        oq = off[q]
                        nq = off[q + 1] - oq
                        iq = _index(s_arr, oq, nq, s[q])
                        dx = xyz[oj + ij, 0] - xyz[oq + iq, 0]
                        dy = xyz[oj + ij, 1] - xyz[oq + iq, 1]
                        dz = xyz[oj + ij, 2] - xyz[oq + iq, 2]
                        gap = math.sqrt(dx * dx + dy * dy + dz * dz)
                        rq = _pmax(_pmax(reach[q, 0], reach[q, 1]), reach[q, 2])
                        span = (rj - s[j]) + (rq - s[q])
                        if gap - span > sep + 0.05:
                            continue
                        if _min_dist(xyz, oj, ij, _index_up(s_arr, oj, nj, reach[j, 0]),
                                     oq, iq, _index_up(s_arr, oq, nq, reach[q, 0])) >= sep:
                            continue
                        for o in range(3):
                            uj = _index_up(s_arr, oj, nj, reach[j, o])
                            for r in range(3):
                                uq = _index_up(s_arr, oq, nq, reach[q, r])
                                fit2[o, r] = _min_dist(xyz, oj, ij, uj, oq, iq, uq) >= sep
                        for c in range(n_c):
                            sep_ok[c] = sep_ok[c] and fit2[combos[c, j], combos[c, q]]
                if has_priority:
                    for q in range(k):
                        if done[q]:
                            continue
                        oq = off[q]
                        nq = off[q + 1] - oq
                        ai0 = _index(s_arr, oq, nq, s[q])
                        ai1 = _index_up(s_arr, oq, nq, _pmin(s[q] + YIELD_AHEAD_M, lengths[q]))
                        # centre (mean of the strided points) and radius of the path ahead
                        for d in range(3):
                            centre[d] = 0.0
                        cnt = 0
                        i = ai0
                        while True:
                            if i >= ai1:
                                i = ai1
                            for d in range(3):
                                centre[d] += xyz[oq + i, d]
                            cnt += 1
                            if i == ai1:
                                break
                            i += SEP_STRIDE
                        for d in range(3):
                            centre[d] /= cnt
                        rad2 = 0.0
                        i = ai0
                        while True:
                            if i >= ai1:
                                i = ai1
                            ex = xyz[oq + i, 0] - centre[0]
                            ey = xyz[oq + i, 1] - centre[1]
                            ez = xyz[oq + i, 2] - centre[2]
                            d2 = ex * ex + ey * ey + ez * ez
                            if d2 > rad2:
                                rad2 = d2
                            if i == ai1:
                                break
                            i += SEP_STRIDE
                        radius = math.sqrt(rad2)
                        for j in range(k):
                            if priority[j] <= priority[q]:
                                continue
                            oj = off[j]
                            nj = off[j + 1] - oj
                            ij = _index(s_arr, oj, nj, s[j])
                            for d in range(3):
                                here[d] = xyz[oj + ij, d] - centre[d]
                            dist = math.sqrt(here[0] * here[0] + here[1] * here[1]
                                             + here[2] * here[2])
                            rj = _pmax(_pmax(reach[j, 0], reach[j, 1]), reach[j, 2])
                            if dist - radius - (rj - s[j]) > sep:
                                continue
                            # already within the separation of that path: free to move as
                            # long as it does not come closer (it can only get out of the way)
                            d_here = _min_dist(xyz, oj, ij, ij, oq, ai0, ai1)
                            all_fit = True
                            for o in range(3):
                                uj = _index_up(s_arr, oj, nj, reach[j, o])
                                if d_here < sep:
                                    fit1[o] = _min_dist(xyz, oj, uj, uj, oq, ai0, ai1) >= d_here - YIELD_TOL_M
                                else:
                                    fit1[o] = _min_dist(xyz, oj, ij, uj, oq, ai0, ai1) >= sep
                                all_fit = all_fit and fit1[o]
                            if not all_fit:
                                for c in range(n_c):
                                    yld_ok[c] = yld_ok[c] and fit1[combos[c, j]]
            for j in range(k):
                rem_j = lengths[j] - s[j]
                remaining[j] = (rem_j if rem_j > 0.0 else 0.0) + 1e-3
            for c in range(n_c):
                tot = 0.0
                for j in range(k):
                    tot += (opt_s[j, combos[c, j]] - s[j]) * remaining[j]
                score[c] = tot
                used[c] = False
            found = False
            for _n_try in range(MAX_TRIES):
                best = -1
                for c in range(n_c):
                    if used[c] or not (win_ok[c] and sep_ok[c] and yld_ok[c]):
                        continue
                    if best < 0 or score[c] > score[best]:
                        best = c
                if best < 0:
                    break
                used[best] = True
                if sig != 0.0 or not has_window:
                    ok = True
                else:
                    for j in range(k):
                        cj = combos[best, j]
                        cw_lo[j] = lo[j, cj]
                        cw_hi[j] = hi[j, cj]
                        c_sl[j] = sl[j, cj]
                        c_sh[j] = sh[j, cj]
                    ok = completion_exists(cw_lo, cw_hi, c_sl, c_sh, ends, window, perms)
                if ok:
                    for j in range(k):
                        choice[j] = combos[best, j]
                    found = True
                    break
            if not found:
                # the order that validated the current state stays valid if its first
                # unfinished MAV goes on and the others brake (if that keeps them apart)
                for j in range(k):
                    choice[j] = 2
                lead = -1
                for pj in range(k):
                    if not done[perms[0, pj]]:
                        lead = perms[0, pj]
                        break
                if lead >= 0 and sig == 0.0 and has_window:
                    idx = 0
                    for j in range(k):
                        idx = idx * 3 + (0 if j == lead else 2)
                    if not has_sep or sep_ok[idx]:
                        choice[lead] = 0
        if ordered:
            for j in range(k):
                top_prev[j] = hi[j, choice[j]] if sig > 0 else -lo[j, choice[j]]
        same = True
        for j in range(k):
            new_s[j] = opt_s[j, choice[j]]
            new_v[j] = opt_v[j, choice[j]]
            if new_s[j] != s[j] or new_v[j] != 0.0:
                same = False
        if same:
            stuck += 1
            patience = 2
            if has_occ:
                patience = STUCK_STEPS if STUCK_STEPS > release - step_index + 20 else (
                    release - step_index + 20)
            if stuck > patience:
                return BLOCKED, row + 1
        else:
            stuck = 0
        row += 1
        for j in range(k):
            s[j] = new_s[j]
            v[j] = new_v[j]
            hist_s[row, j] = s[j]
            hist_v[row, j] = v[j]
    return EXHAUSTED, row + 1


@njit(cache=True)
def first_clear_delay(own: np.ndarray, own_off: np.ndarray, others: np.ndarray,
                      oth_off: np.ndarray, step: int, min_dist_m: float) -> int:
    """``covis.planning.dmtspn._delayed``'s search: the first delay (a multiple of
    ``step`` samples, at most the others' horizon) with which every trajectory of
    ``own`` (concatenated, ``own_off``), held at its start for the delay and at its end
    after it, stays at least ``min_dist_m`` from every trajectory of ``others`` (held at
    its end) at every sample; -1 if none. The same distances as the reference
    (``sqrt`` of the squares summed in order), each pair left at its first violation."""
    n_own = own_off.shape[0] - 1
    n_oth = oth_off.shape[0] - 1
    horizon = 0
    for b in range(n_oth):
        horizon = max(horizon, oth_off[b + 1] - oth_off[b])
    own_len = 0
    for a in range(n_own):
        own_len = max(own_len, own_off[a + 1] - own_off[a])
    for delay in range(0, horizon + step, step):
        t_n = max(horizon, delay + own_len)
        ok = True
        for a in range(n_own):
            a0 = own_off[a]
            la = own_off[a + 1] - a0
            for b in range(n_oth):
                b0 = oth_off[b]
                lb = oth_off[b + 1] - b0
                for t in range(t_n):
                    ia = t - delay
                    ia = 0 if ia < 0 else (la - 1 if ia > la - 1 else ia)
                    ib = t if t < lb else lb - 1
                    e0 = own[a0 + ia, 0] - others[b0 + ib, 0]
                    e1 = own[a0 + ia, 1] - others[b0 + ib, 1]
                    e2 = own[a0 + ia, 2] - others[b0 + ib, 2]
                    if not math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) >= min_dist_m:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            return delay
    return -1
