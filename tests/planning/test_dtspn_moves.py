"""DTSPN move evaluation by prefix and suffix tables against brute force: every choice of
candidates enumerated, every insertion and reversal evaluated by enumeration, lengths
summed from the vectorized Dubins kernel (not the compiled scalar one the tables use)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from covis.planning.dtspn import DtspnSettings
from covis.planning.dtspn.instance import tour_legs
from covis.planning.dtspn.moves import _layers, _try_or_opt_tables, _try_two_opt_tables
from covis.planning.dtspn.problem import _length, _Problem, _State
from covis.planning.dubins import dubins_lengths

# (fixed start, closed): a closed tour without a start is cyclic (one DP row per
# candidate of the first layer); the others have one row
CASES = [(False, True), (True, True), (True, False), (False, False)]
START = np.array([0.5, -0.5, 0.3])


def _instance(seed: int, n: int, start: bool, closed: bool) -> tuple[_Problem, _State]:
    rng = np.random.default_rng(seed)
    centers = rng.uniform(0.0, 6.0, (n, 2))
    radii = rng.uniform(0.3, 0.9, n)
    settings = DtspnSettings(move_grid=2, move_window=0.4, oropt_grid=2, oropt_slots=0)
    prob = _Problem(centers, radii, 1.0, START if start else None, closed, settings)
    state = _State(rng.permutation(n), rng.uniform(0, 2 * math.pi, n),
                   rng.uniform(0, 2 * math.pi, n), 0.0)
    state.length = _length(prob, state.order, state.phi, state.theta)
    return prob, state


def _brute(prob: _Problem, order: np.ndarray, phis: list[np.ndarray],
           thetas: list[np.ndarray]) -> float:
    """Shortest tour over every combination of the candidates per position (all the
    combinations' legs in one vectorized Dubins call)."""
    combos = np.array(list(itertools.product(*(range(p.shape[0]) for p in phis))))
    ph = np.stack([p[combos[:, k]] for k, p in enumerate(phis)], axis=1)
    th = np.stack([t[combos[:, k]] for k, t in enumerate(thetas)], axis=1)
    q = prob.configs(order[None, :], ph, th)  # (C, n, 3)
    if prob.start is not None:
        q = np.concatenate([np.broadcast_to(prob.start, (q.shape[0], 1, 3)), q], axis=1)
    a, b = q[:, :-1], q[:, 1:]
    if prob.closed:
        a = np.concatenate([a, q[:, -1:]], axis=1)
        b = np.concatenate([b, q[:, :1]], axis=1)
    legs = dubins_lengths(a.reshape(-1, 3), b.reshape(-1, 3), prob.rho)[0]
    return float(legs.reshape(q.shape[0], -1).sum(axis=1).min())


def _moved_grid(state: _State, pos: int) -> tuple[np.ndarray, np.ndarray]:
    """The moved region's candidates of ``_try_or_opt_tables`` with ``oropt_grid=2``."""
    g = 2
    gp = np.r_[0.0, np.repeat(np.arange(g) * (2 * math.pi / g), g)[1:]]
    gt = np.r_[0.0, np.tile(np.arange(g) * (2 * math.pi / g), g)[1:]]
    return state.phi[pos] + gp, state.theta[pos] + gt


@pytest.mark.parametrize(("start", "closed"), CASES)
def test_or_opt_scan_matches_brute_force(start: bool, closed: bool) -> None:
    from covis.planning.dtspn import _moves_jit

    n = 5
    prob, state = _instance(11, n, start, closed)
    lay = _layers(prob, state)
    m = lay.phi.shape[1]
    assert m == 5  # the current configuration plus a 2 x 2 window
    for pos in range(n):
        region = int(state.order[pos])
        ph, th = _moved_grid(state, pos)
        cand = prob.configs(np.full(ph.shape[0], region), ph, th)
        best, k = _moves_jit.oropt_scan(lay.q, lay.cnt, lay.arcs, pos + lay.off, cand, 0.0, 0.0,
                                        lay.cyclic, not start and not closed, not closed, 0,
                                        math.inf, prob.rho)
        # truth: every insertion of the region into the order without it
        rest = [k2 for k2 in range(n) if k2 != pos]
        truth = math.inf
        for at in range(n):
            if closed and not start and at == 0:
                continue  # the same cyclic tour as at = n - 1
            seq = [*rest[:at], pos, *rest[at:]]
            order = state.order[seq]
            phis = [ph if s == pos else lay.phi[s] for s in seq]
            thetas = [th if s == pos else lay.theta[s] for s in seq]
            truth = min(truth, _brute(prob, order, phis, thetas))
        assert best == pytest.approx(truth, rel=1e-9, abs=1e-9)
        # with a bound at the truth nothing shorter exists; just above, the same answer
        none, k_none = _moves_jit.oropt_scan(lay.q, lay.cnt, lay.arcs, pos + lay.off, cand,
                                             0.0, 0.0, lay.cyclic, not start and not closed,
                                             not closed, 0, truth - 1e-9, prob.rho)
        assert none == math.inf and k_none == -2
        again, k_again = _moves_jit.oropt_scan(lay.q, lay.cnt, lay.arcs, pos + lay.off, cand,
                                               0.0, 0.0, lay.cyclic, not start and not closed,
                                               not closed, 0, truth + 1e-6, prob.rho)
        assert again == pytest.approx(truth, rel=1e-9, abs=1e-9) and k_again == k


@pytest.mark.parametrize(("start", "closed"), CASES)
def test_two_opt_scan_matches_brute_force(start: bool, closed: bool) -> None:
    from covis.planning.dtspn import _moves_jit

    n = 5
    prob, state = _instance(5, n, start, closed)
    lay = _layers(prob, state)
    qf = lay.q.copy()
    qf[..., 2] = np.mod(qf[..., 2] + math.pi, 2 * math.pi)
    lo, hi = (1, n - 1) if lay.cyclic else (lay.off, lay.off + n - 1)
    best, _, _ = _moves_jit.two_opt_scan(lay.q, qf, lay.cnt, lay.arcs, lo, hi, lay.cyclic,
                                         math.inf, prob.rho)
    truth = math.inf
    # every reversal, including those holding position 0 of a cyclic tour
    for i in range(n):
        for j in range(i, n):
            seq = list(range(i)) + list(range(j, i - 1, -1)) + list(range(j + 1, n))
            flip = [i <= s <= j for s in seq]
            phis = [lay.phi[s] for s in seq]
            thetas = [lay.theta[s] + (math.pi if f else 0.0) for s, f in zip(seq, flip, strict=True)]
            truth = min(truth, _brute(prob, state.order[seq], phis, thetas))
    assert best == pytest.approx(truth, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(("start", "closed"), CASES)
def test_table_moves_return_shorter_valid_states(start: bool, closed: bool) -> None:
    n = 7
    prob, state = _instance(2, n, start, closed)
    for move in ("or", "two"):
        new = (_try_or_opt_tables(prob, state, np.random.default_rng(0), math.inf) if move == "or"
               else _try_two_opt_tables(prob, state, math.inf))
        assert new is not None  # a random tour has improving moves
        assert sorted(new.order.tolist()) == list(range(n))
        q = prob.configs(new.order, new.phi, new.theta)
        length = float(tour_legs(q, prob.rho, closed=closed, start=prob.start).sum())
        assert length == pytest.approx(new.length, rel=1e-12)
        assert length < state.length - 1e-9



def _crossed_somewhere(prob: _Problem, state: _State) -> bool:
    """Whether some region's disk is entered and left by a leg that does not end at its
    own visit, or by the shortcut that replaces its two legs, with a positive gain
    (dense sampling of every such leg, 2000 points)."""
    from covis.planning.dubins import dubins_sample_many

    n = state.order.shape[0]
    q = prob.configs(state.order, state.phi, state.theta)
    seq = q if prob.start is None else np.vstack([prob.start[None, :], q])
    a, b = seq[:-1], seq[1:]
    if prob.closed:
        a, b = np.vstack([a, seq[-1:]]), np.vstack([b, seq[:1]])
    legs = dubins_lengths(a, b, prob.rho)[0]
    off = 1 if prob.start is not None else 0
    cyclic = prob.closed and prob.start is None
    for p in range(n):
        inc = (p - 1) % n if cyclic else p - 1 + off
        out = p + off
        if inc < 0 or out >= legs.shape[0]:
            continue
        short = dubins_lengths(a[inc], b[out], prob.rho)[0][0]
        if legs[inc] + legs[out] - short <= 1e-9:
            continue
        others = [k for k in range(legs.shape[0]) if k not in (inc, out)]
        qa = np.vstack([a[others], a[inc][None]])
        qb = np.vstack([b[others], b[out][None]])
        smp, _ = dubins_sample_many(qa, qb, prob.rho, 2000)
        r = int(state.order[p])
        inside = np.hypot(smp[..., 0] - prob.centers[r, 0],
                          smp[..., 1] - prob.centers[r, 1]) <= prob.radii[r]
        if np.any(inside.any(axis=1) & ~inside.all(axis=1)):
            return True
    return False


@pytest.mark.parametrize(("start", "closed"), CASES)
def test_cover_move_matches_dense_sampling(start: bool, closed: bool) -> None:
    """Large overlapping disks: where dense sampling finds a disk that another leg
    crosses, the move drops that visit; its tour visits every region once, inside its
    disk, and is shorter (lengths from the vectorized kernel)."""
    from covis.planning.dtspn.moves import _try_cover

    found = 0
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        n = 7
        centers = rng.uniform(0.0, 5.0, (n, 2))
        radii = rng.uniform(0.6, 1.4, n)
        prob = _Problem(centers, radii, 1.0, START if start else None, closed, DtspnSettings())
        state = _State(rng.permutation(n), rng.uniform(0, 2 * math.pi, n),
                       rng.uniform(0, 2 * math.pi, n), 0.0)
        state.length = _length(prob, state.order, state.phi, state.theta)
        new = _try_cover(prob, state)
        if _crossed_somewhere(prob, state):
            assert new is not None
        if new is None:
            continue
        found += 1
        assert sorted(new.order.tolist()) == list(range(n))
        q = prob.configs(new.order, new.phi, new.theta)
        assert np.all(np.hypot(*(q[:, :2] - centers[new.order]).T) <= radii[new.order] + 1e-9)
        length = float(tour_legs(q, 1.0, closed=closed, start=prob.start).sum())
        assert length == pytest.approx(new.length, abs=1e-9)
        assert length < state.length - 1e-9
    assert found >= 3


def test_block_kick_moves_one_block_and_finds_the_misplaced_one() -> None:
    """Centres on a line visited 0..9 except that the block (6, 7) sits between 2 and 3:
    every kick is the tour with one block of consecutive visits moved (either way round,
    headings of a reversed block flipped by pi), and some kick puts 6, 7 back between 5
    and 8 (the sorted line, a detour of zero, which no other slot has)."""
    from covis.planning.dtspn.moves import _block_kick

    n = 10
    centers = np.c_[np.arange(n, dtype=float) * 2.0, np.zeros(n)]
    prob = _Problem(centers, np.full(n, 0.5), 1.0, None, True, DtspnSettings())
    order = np.array([0, 1, 2, 6, 7, 3, 4, 5, 8, 9])
    theta = np.arange(n) * 0.1
    state = _State(order, np.zeros(n), theta, 0.0)
    back = 0
    for seed in range(60):
        new, _ = _block_kick(prob, state, np.random.default_rng(seed))
        assert sorted(new.order.tolist()) == list(range(n))
        heading = dict(zip(order.tolist(), theta.tolist(), strict=True))
        flipped = [r for r, t in zip(new.order.tolist(), new.theta.tolist(), strict=True)
                   if not math.isclose(t, heading[r])]
        for r in flipped:  # reversed block: flipped by pi
            assert math.isclose((new.theta[new.order.tolist().index(r)] - heading[r]) % (2 * math.pi),
                                math.pi)
        # one block moved: the cyclic successor pairs differ from the old ones in <= 3 places
        old_pairs = {frozenset(p) for p in zip(order, np.roll(order, -1), strict=True)}
        new_pairs = {frozenset(p) for p in zip(new.order, np.roll(new.order, -1), strict=True)}
        assert len(new_pairs - old_pairs) <= 3
        k = int(np.flatnonzero(new.order == 0)[0])
        rolled = np.roll(new.order, -k)
        back += rolled.tolist() in (list(range(n)), [0, *range(n - 1, 0, -1)])
    assert back > 0
