"""Step 1: starting orders (Euclidean TSPN local search, TSPs solved by LKH)."""

from __future__ import annotations

import numpy as np

from covis.planning.dtspn.problem import _TWO_PI, _Problem
from covis.planning.dubins import dubins_lengths
from covis.planning.gtsp import solve_atsp, solve_gtsp


def _initial_orders(prob: _Problem, time_budget_s: float,
                    rng: np.random.Generator) -> list[np.ndarray]:
    """Candidate visiting orders.

    * the Euclidean TSP with neighbourhoods: on closed tours without a fixed start the
      shortest distinct local optima of an iterated local search (:func:`_etspn_ils`,
      ``etspn_kicks`` > 0), else LKH on boundary points (generalized TSP); right when
      the turning radius is small against the distances;
    * the Euclidean TSP of the centres;
    * for small instances, the generalized TSP over sampled Dubins configurations.
    """
    n = prob.centers.shape[0]
    if n <= 3:
        return [np.arange(n)]
    orders: list[np.ndarray] = []
    seen: set[tuple[int, ...]] = set()
    if prob.settings.merged_order and prob.closed and prob.start is None:
        # overlapping disks merged into disks inside their intersections: the Euclidean
        # TSP of those knows that one point can touch several disks
        merged = _merged_order(prob, rng, 0.1 * time_budget_s)
        if merged is not None:
            seen.add(_canonical(merged))
            orders.append(merged)
    # Euclidean TSP with neighbourhoods over boundary points: several LKH runs (seeds),
    # each order improved by alternation; distinct orders are kept (a Dubins tour of
    # an order is judged only after the DP: the Euclidean length ranks them poorly)
    k = prob.settings.etspn_samples if prob.settings.etspn_order else 0
    free = prob.closed and prob.start is None
    if k and free and prob.settings.etspn_kicks > 0:
        # iterated local search of the Euclidean TSPN itself (compiled, no time limit:
        # the same orders on any machine); its shortest distinct local optima
        restarts = max(1, prob.settings.etspn_restarts)
        pools = [_etspn_ils(prob, max(1, prob.settings.etspn_kicks // restarts), rng,
                            first=k == 0) for k in range(restarts)]
        want = max(1, prob.settings.etspn_starts)
        for rank in range(max(len(p) for p in pools)):  # the best of each run in turn
            for pool in pools:
                if rank < len(pool) and len(orders) < want and _canonical(pool[rank]) not in seen:
                    seen.add(_canonical(pool[rank]))
                    orders.append(pool[rank])
        k = 0
    if k:
        ang = np.arange(k) * (_TWO_PI / k)
        pts = (prob.centers[:, None, :] + prob.radii[:, None, None]
               * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]).reshape(-1, 2)
        regions = np.repeat(np.arange(n), k)
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        # several seeds and the alternation (which shortens the closed Euclidean tour)
        # only for closed tours without a fixed start: open paths from a fixed start
        # (the planner's calls) were longer with them
        count = max(1, prob.settings.etspn_starts) if free else 1
        rounds = prob.settings.etspn_rounds if free else 0
        share = (0.25 if rounds else 0.5) * time_budget_s / count
        for _ in range(count):
            seed = int(rng.integers(1, 2**31 - 1))
            tour = solve_gtsp(d, regions, seed=seed, time_limit_s=share)
            order = np.asarray(regions[np.asarray(tour)], dtype=np.int64)
            if rounds:
                order = _etspn_alternate(prob, order, rounds, rng, share / rounds)
            key = _canonical(order)
            if key not in seen:
                seen.add(key)
                orders.append(order)
    if prob.settings.centre_order or not orders:
        # Euclidean TSP of the centres
        d = np.hypot(*(prob.centers[:, None, :] - prob.centers[None, :, :]).transpose(2, 0, 1))
        seed = int(rng.integers(1, 2**31 - 1))
        orders.append(np.asarray(solve_atsp(d, seed=seed, time_limit_s=0.25 * time_budget_s)))
    n_phi, n_theta = prob.settings.gtsp_grid
    nodes = n * n_phi * n_theta
    if nodes <= prob.settings.gtsp_max_nodes:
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


def _etspn_ils(prob: _Problem, kicks: int, rng: np.random.Generator,
               first: bool = True) -> list[np.ndarray]:
    """Distinct local optima of the closed Euclidean TSPN, shortest first.

    From the identity order (``first``; else a random one), a local search (:func:`._etspn_jit.etspn_local_search`:
    visit points for the order, 2-opt, moves of one region with its point re-placed),
    then ``kicks`` times a double bridge of the best tour so far followed by the same
    local search, accepted when shorter. Every local optimum reached is kept once
    (:func:`_canonical`).
    """
    from covis.planning.dtspn._etspn_jit import etspn_local_search  # lazy: numba

    n = prob.centers.shape[0]
    centers = np.ascontiguousarray(prob.centers, dtype=np.float64)
    radii = np.ascontiguousarray(prob.radii, dtype=np.float64)
    ang = np.arange(24) * (_TWO_PI / 24)
    ring = np.ascontiguousarray(np.stack([np.cos(ang), np.sin(ang)], axis=-1))
    order = np.arange(n, dtype=np.int64) if first else rng.permutation(n).astype(np.int64)
    pts = centers[order].copy()
    best_len = etspn_local_search(centers, radii, order, pts, ring, 4, 50)
    best = (order.copy(), pts.copy())
    pool: dict[tuple[int, ...], tuple[float, np.ndarray]] = {_canonical(order): (best_len, order.copy())}
    for _ in range(kicks):
        a, b, c = np.sort(rng.choice(np.arange(1, n), size=3, replace=False))
        perm = np.r_[np.arange(a), np.arange(b, c), np.arange(a, b), np.arange(c, n)]
        order = best[0][perm].copy()
        pts = best[1][perm].copy()
        length = etspn_local_search(centers, radii, order, pts, ring, 4, 50)
        key = _canonical(order)
        if key not in pool or length < pool[key][0]:
            pool[key] = (length, order.copy())
        if length < best_len - 1e-9:
            best_len, best = length, (order.copy(), pts.copy())
    return [o for _, o in sorted(pool.values(), key=lambda t: t[0])]


def _merge_disks(centers: np.ndarray, radii: np.ndarray,
                 levels: int = 3) -> tuple[np.ndarray, np.ndarray, list[list[int]]]:
    """Greedy merging of overlapping disks into disks inside their intersections.

    Two disks at distance ``d`` with ``d < r_a + r_b`` contain the disk of radius
    ``(r_a + r_b - d) / 2`` centred in their lens, on the line between the centres
    (when ``d >= |r_a - r_b|``; else the smaller disk lies inside the larger one and
    replaces the pair). Pairs are matched greedily, largest inscribed radius first, and
    the merged disks merged again up to ``levels`` times. Returns the centres, radii and
    member regions of the merged set: a point in merged disk ``k`` touches every disk
    of ``members[k]``.
    """
    c = centers.copy()
    r = radii.copy()
    members: list[list[int]] = [[i] for i in range(c.shape[0])]
    for _ in range(levels):
        m = c.shape[0]
        if m < 2:
            break
        i, j = np.triu_indices(m, k=1)
        d = np.hypot(*(c[j] - c[i]).T)
        inner = 0.5 * (r[i] + r[j] - d)
        ok = inner > 0.0
        if not ok.any():
            break
        used = np.zeros(m, dtype=bool)
        new_c: list[np.ndarray] = []
        new_r: list[float] = []
        new_m: list[list[int]] = []
        for k in np.flatnonzero(ok)[np.argsort(-inner[ok], kind="stable")]:
            a, b = int(i[k]), int(j[k])
            if used[a] or used[b]:
                continue
            used[a] = used[b] = True
            if d[k] <= abs(r[a] - r[b]):  # one disk inside the other: the smaller one
                small = a if r[a] <= r[b] else b
                new_c.append(c[small])
                new_r.append(float(r[small]))
            else:  # the lens' inscribed disk, on the segment between the centres
                u = (c[b] - c[a]) / d[k]
                new_c.append(c[a] + (r[a] - inner[k]) * u)
                new_r.append(float(inner[k]))
            new_m.append(members[a] + members[b])
        for rest in np.flatnonzero(~used).tolist():
            new_c.append(c[rest])
            new_r.append(float(r[rest]))
            new_m.append(members[rest])
        c, r, members = np.array(new_c), np.array(new_r), new_m
    return c, r, members


def _merged_order(prob: _Problem, rng: np.random.Generator,
                  time_limit_s: float) -> np.ndarray | None:
    """Order of the Euclidean TSPN of the merged disks (:func:`_merge_disks`), each
    merged disk expanded into its members; None if no two disks overlap."""
    c, r, members = _merge_disks(prob.centers, prob.radii)
    m = c.shape[0]
    if m == prob.centers.shape[0]:
        return None
    if m <= 3:
        return np.array([g for grp in members for g in grp], dtype=np.int64)
    k = max(1, prob.settings.etspn_samples)
    ang = np.arange(k) * (_TWO_PI / k)
    pts = (c[:, None, :] + r[:, None, None]
           * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]).reshape(-1, 2)
    regions = np.repeat(np.arange(m), k)
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    seed = int(rng.integers(1, 2**31 - 1))
    tour = solve_gtsp(d, regions, seed=seed, time_limit_s=0.5 * time_limit_s)
    order = np.asarray(regions[np.asarray(tour)], dtype=np.int64)
    rounds = prob.settings.etspn_rounds
    if rounds:
        order = _etspn_alternate_disks(c, r, order, rounds, rng, 0.5 * time_limit_s / rounds)
    return np.array([g for grp in order for g in members[int(grp)]], dtype=np.int64)


def _canonical(order: np.ndarray) -> tuple[int, ...]:
    """The cyclic order as a tuple, the same for its rotations and its reversal."""
    k = int(np.argmin(order))
    fwd = np.roll(order, -k)
    bwd = np.roll(order[::-1], -(order.shape[0] - 1 - k))
    return tuple(int(v) for v in min(fwd.tolist(), bwd.tolist()))


def _etspn_points(centers: np.ndarray, radii: np.ndarray, order: np.ndarray, *,
                  closed: bool = True, sweeps: int = 12,
                  samples: int = 24) -> tuple[np.ndarray, float]:
    """Visit points of the Euclidean TSP with neighbourhoods for a fixed order.

    Block coordinate descent: every other point moves at once to the best place in
    its disk given its two neighbours (on the chord between them where the chord
    meets the disk, else the best of ``samples`` boundary points); ``sweeps`` passes.
    Returns the points ``(n, 2)`` in ``order`` and the length of the tour (or path)
    through them: an upper bound of that order's Euclidean optimum, a cheap score of
    the order (a Dubins tour through large disks runs close to it).
    """
    from covis.planning.dtspn._etspn_jit import etspn_points  # lazy: numba is slow to import

    cc = np.ascontiguousarray(centers[order], dtype=np.float64)
    rr = np.ascontiguousarray(radii[order], dtype=np.float64)
    n = order.shape[0]
    p = cc.copy()
    if n < 2:
        return p, 0.0
    ang = np.arange(samples) * (_TWO_PI / samples)
    ring = np.ascontiguousarray(np.stack([np.cos(ang), np.sin(ang)], axis=-1))
    etspn_points(cc, rr, closed and n > 2, sweeps, ring, p)
    seg = np.hypot(*np.diff(p, axis=0).T)
    length = float(seg.sum())
    if closed:
        length += float(np.hypot(*(p[0] - p[-1])))
    return p, length


def _etspn_alternate(prob: _Problem, order: np.ndarray, rounds: int,
                     rng: np.random.Generator, time_limit_s: float) -> np.ndarray:
    """Improve a Euclidean-TSPN order: best points for the order, then the TSP of those
    points (LKH), while the Euclidean length drops (at most ``rounds`` TSPs)."""
    return _etspn_alternate_disks(prob.centers, prob.radii, order, rounds, rng, time_limit_s)


def _etspn_alternate_disks(centers: np.ndarray, radii: np.ndarray, order: np.ndarray,
                           rounds: int, rng: np.random.Generator,
                           time_limit_s: float) -> np.ndarray:
    """:func:`_etspn_alternate` for any set of disks."""
    n = order.shape[0]
    if n <= 3:
        return order
    pts, best = _etspn_points(centers, radii, order)
    for _ in range(rounds):
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        seed = int(rng.integers(1, 2**31 - 1))
        tour = np.asarray(solve_atsp(d, seed=seed, time_limit_s=time_limit_s), dtype=np.int64)
        cand = order[tour]
        cand_pts, length = _etspn_points(centers, radii, cand)
        if length >= best - 1e-9:
            break
        order, pts, best = cand, cand_pts, length
    return order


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
