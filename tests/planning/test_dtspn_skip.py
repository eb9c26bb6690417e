"""DTSPN pass-through legs: the coverage kernel against dense sampling, the skip DP against
brute force, and the tours it makes (lengths re-summed from the Dubins legs)."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from covis.planning.dtspn import DtspnSettings
from covis.planning.dtspn._cover_jit import cover_ok, first_crossings
from covis.planning.dtspn.candidates import _apply_skip_choice
from covis.planning.dtspn.dp import _dp, _dp_skip
from covis.planning.dtspn.instance import tour_legs
from covis.planning.dtspn.problem import _Problem, _State
from covis.planning.dubins import dubins_lengths, dubins_path, dubins_sample_many, dubins_segments

_TURN_OF = {"L": 1.0, "R": -1.0}


def _straight_crosses(a: np.ndarray, b: np.ndarray, rho: float, center: np.ndarray,
                      radius: float) -> bool:
    """Independent truth: sample the straight middle segment of the shortest path every
    0.2 mm (from dubins_segments) and look for a sample inside and an end outside (and
    not both ends of the whole path inside: the kernel then declines)."""
    if max(math.hypot(*(a[:2] - center)), math.hypot(*(b[:2] - center))) <= radius:
        return False
    segs, word = dubins_segments(a, b, rho)
    t, p, _ = segs[0]
    if int(word[0]) >= 4 or p <= 0.0:
        return False
    w = ("LSL", "RSR", "LSR", "RSL")[int(word[0])]
    turn = _TURN_OF[w[0]]
    # end of the first arc: rotate about the turning centre
    th0 = a[2]
    cx, cy = a[0] - turn * rho * math.sin(th0), a[1] + turn * rho * math.cos(th0)
    th1 = th0 + turn * t / rho
    x0, y0 = cx + turn * rho * math.sin(th1), cy - turn * rho * math.cos(th1)
    u = np.linspace(0.0, p, max(2, int(p / 2e-4)))
    d = np.hypot(x0 + u * math.cos(th1) - center[0], y0 + u * math.sin(th1) - center[1])
    return bool(d.min() <= radius and (d[0] > radius or d[-1] > radius))


def test_cover_kernel_matches_sampling() -> None:
    rng = np.random.default_rng(3)
    n = 300
    a = np.c_[rng.uniform(0, 4, (n, 2)), rng.uniform(0, 2 * math.pi, n)]
    b = np.c_[rng.uniform(0, 4, (n, 2)), rng.uniform(0, 2 * math.pi, n)]
    centers = rng.uniform(0, 4, (20, 2))
    radii = rng.uniform(0.2, 0.8, 20)
    disks = np.c_[rng.integers(0, 20, n), np.where(rng.random(n) < 0.5, -1, rng.integers(0, 20, n))]
    ok = np.zeros(n, dtype=bool)
    cover_ok(a, b, 1.0, dubins_lengths(a, b, 1.0)[0], disks, centers, radii, ok)
    truth = np.array([all(_straight_crosses(a[i], b[i], 1.0, centers[k], radii[k])
                          for k in disks[i] if k >= 0) for i in range(n)])
    # sampling at 0.2 mm can only miss grazing contacts: allow those, nothing else
    assert np.sum(ok != truth) <= 2
    assert 10 <= truth.sum() <= n - 10  # both outcomes are exercised


def test_first_crossing_kernel_matches_dense_sampling() -> None:
    """The exact first crossing of a Dubins path (any segment) with a circle against
    samples every ~0.5 mm along the path (the vectorized sampler): the same pairs
    cross (up to grazing contacts), at the same arc length within a sample step, and
    the point lies on the circle and on the path (``DubinsPath.config_at``)."""
    rng = np.random.default_rng(11)
    n, rho = 400, 1.0
    a = np.c_[rng.uniform(0, 4, (n, 2)), rng.uniform(0, 2 * math.pi, n)]
    b = np.c_[rng.uniform(0, 4, (n, 2)), rng.uniform(0, 2 * math.pi, n)]
    centers = rng.uniform(0, 4, (n, 2))
    radii = rng.uniform(0.2, 1.2, n)
    legs = np.arange(n)
    out = np.empty((n, 4))
    first_crossings(a, b, rho, legs, legs, centers, radii, out)
    k = 40000
    smp, s = dubins_sample_many(a, b, rho, k)
    inside = np.hypot(smp[..., 0] - centers[:, None, 0], smp[..., 1] - centers[:, None, 1]) <= radii[:, None]
    change = inside[:, 1:] != inside[:, :-1]
    truth = change.any(axis=1)
    found = np.isfinite(out[:, 0])
    assert np.sum(found != truth) <= 2  # grazing contacts only
    assert 50 <= truth.sum() <= n - 50
    both = np.flatnonzero(found & truth)
    step = s[:, 1] - s[:, 0]
    first = np.argmax(change, axis=1)
    s_true = s[both, first[both]]
    assert np.all(np.abs(out[both, 0] - s_true) <= 2.0 * step[both] + 1e-9)
    assert np.allclose(np.hypot(out[both, 1] - centers[both, 0], out[both, 2] - centers[both, 1]),
                       radii[both], atol=1e-9)
    for i in both[:60]:
        cfg = dubins_path(a[i], b[i], rho).config_at(np.array([out[i, 0]]))[0]
        assert np.allclose(cfg[:2], out[i, 1:3], atol=1e-9)
        assert math.cos(cfg[2] - out[i, 3]) == pytest.approx(1.0, abs=1e-12)


def _skip_problem() -> _Problem:
    # overlapping disks along a line: a straight leg passes through the middle ones
    centers = np.array([[0.0, 0.0], [3.0, 0.4], [6.0, -0.3], [9.0, 0.2], [12.0, 0.0]])
    radii = np.array([0.5, 0.8, 0.8, 0.6, 0.5])
    return _Problem(centers, radii, 1.0, None, False, DtspnSettings(), time.perf_counter)


def test_skip_dp_matches_brute_force() -> None:
    prob = _skip_problem()
    n = prob.centers.shape[0]
    order = np.arange(n)
    rng = np.random.default_rng(0)
    m = 3
    phi = rng.uniform(0, 2 * math.pi, (n, m))
    theta = np.where(rng.random((n, m)) < 0.5, 0.0, rng.uniform(-0.3, 0.3, (n, m)))
    q = prob.configs(order[:, None], phi, theta)
    crosses: dict[tuple[int, int, int, int, int], bool] = {}

    def leg_ok(i: int, ci: int, j: int, cj: int, k: int) -> bool:
        key = (i, ci, j, cj, k)
        if key not in crosses:
            crosses[key] = _straight_crosses(q[i, ci], q[j, cj], 1.0, prob.centers[k],
                                             float(prob.radii[k]))
        return crosses[key]

    best = math.inf
    for pick in itertools.product(range(m), repeat=n):
        for skipped in itertools.chain.from_iterable(itertools.combinations(range(1, n - 1), s)
                                                     for s in range(n - 1)):
            way = [k for k in range(n) if k not in skipped]
            if any(j - i - 1 > 2 for i, j in itertools.pairwise(way)):
                continue  # at most max_skip = 2 regions per leg
            total = 0.0
            for i, j in itertools.pairwise(way):
                qa, qb = q[i, pick[i]], q[j, pick[j]]
                if not all(leg_ok(i, pick[i], j, pick[j], k) for k in range(i + 1, j)):
                    total = math.inf
                    break
                total += float(dubins_lengths(qa, qb, 1.0)[0][0])
            best = min(best, total)
    length, choice = _dp_skip(prob, order, phi, theta, 2)
    assert length == pytest.approx(best, rel=1e-9)
    assert choice[0] >= 0 and choice[-1] >= 0
    plain, _ = _dp(prob, order, phi, theta)
    assert length < plain - 1e-6, "the instance is one where passing through pays"


def test_skip_choice_makes_a_tour_of_the_dp_length() -> None:
    prob = _skip_problem()
    n = prob.centers.shape[0]
    order = np.arange(n)
    # headings along the line: the legs are straight and pass through the middle disks
    phi = np.tile(np.linspace(-0.6, 0.6, 7), (n, 1)) + np.r_[0.0, 0.0, math.pi, 0.0, math.pi][:, None]
    theta = np.zeros((n, 7))
    length, choice = _dp_skip(prob, order, phi, theta, 2)
    assert np.sum(choice < 0) >= 1, "some region is passed through"
    state = _State(order.copy(), np.zeros(n), np.zeros(n), math.inf)
    new = _apply_skip_choice(prob, state, phi, theta, choice, length)
    assert new is not None
    assert sorted(new.order.tolist()) == list(range(n))
    q = prob.configs(new.order, new.phi, new.theta)
    dist = np.hypot(*(q[:, :2] - prob.centers[new.order]).T)
    np.testing.assert_allclose(dist, prob.radii[new.order], rtol=1e-12)
    legs = tour_legs(q, prob.rho, closed=False)
    assert float(legs.sum()) == pytest.approx(length, rel=1e-9)


def test_loop_repair_undoes_a_flipped_heading() -> None:
    """A heading turned by pi makes a loop of about 2 pi rho; the repair's full grid holds
    the original configuration, so the tour comes back to at most its original length."""
    from covis.planning.dtspn.candidates import _repair_loops

    ang = np.arange(6) * (2 * math.pi / 6)
    centers = 6.0 * np.c_[np.cos(ang), np.sin(ang)]
    prob = _Problem(centers, np.full(6, 0.5), 1.0, None, True, DtspnSettings(), time.perf_counter)
    # a tour around the hexagon, visiting each disk at its outer point, heading tangent
    order = np.arange(6)
    phi = ang.copy()
    theta = ang + math.pi / 2
    base = _State(order, phi, theta, 0.0)
    base.length = float(tour_legs(prob.configs(order, phi, theta), 1.0, closed=True).sum())
    flipped = base.copy()
    flipped.theta[2] += math.pi
    flipped.length = float(tour_legs(prob.configs(order, flipped.phi, flipped.theta), 1.0,
                                     closed=True).sum())
    assert flipped.length > base.length + math.pi  # the flip costs a loop
    repaired = _repair_loops(prob, flipped, 3, math.inf)
    q = prob.configs(repaired.order, repaired.phi, repaired.theta)
    assert repaired.length == pytest.approx(float(tour_legs(q, 1.0, closed=True).sum()), rel=1e-12)
    assert repaired.length <= base.length + 1e-9


@pytest.mark.parametrize(("closed", "start"), [(True, None), (False, None),
                                               (True, (0.0, -2.0, 0.5)), (False, (9.0, 3.0, 2.0))])
def test_compiled_dp_matches_the_numpy_reference(closed: bool,
                                                  start: tuple[float, float, float] | None) -> None:
    """The compiled DPs (plain and pass-through) against the numpy implementations they
    replaced, on fixed orders of overlapping disks with random candidates: the same
    optimal length (the choices may differ between equally long ones)."""
    from _dtspn_reference import dp_reference, dp_skip_reference

    rng = np.random.default_rng(7)
    for trial in range(4):
        n = 9 + trial
        centers = np.c_[np.arange(n) * 1.3, rng.uniform(-0.6, 0.6, n)]
        radii = rng.uniform(0.5, 1.0, n)
        st = None if start is None else np.array(start)
        prob = _Problem(centers, radii, 1.0, st, closed, DtspnSettings(), time.perf_counter)
        order = rng.permutation(n) if trial == 3 else np.arange(n)
        m = 30 if trial == 0 else 7  # 30 > 24: the closed DP's rows are a subset
        phi = rng.uniform(0.0, 2.0 * math.pi, (n, m))
        theta = rng.uniform(0.0, 2.0 * math.pi, (n, m))
        ref, _ = dp_reference(prob, order, phi, theta)
        got, choice = _dp(prob, order, phi, theta)
        assert got == pytest.approx(ref, rel=1e-12)
        q = prob.configs(order, phi[np.arange(n), choice], theta[np.arange(n), choice])
        assert float(tour_legs(q, 1.0, closed=closed, start=st).sum()) == pytest.approx(got, rel=1e-12)
        if m > 10:
            continue
        ref_s, _ = dp_skip_reference(prob, order, phi, theta, 2)
        got_s, _ = _dp_skip(prob, order, phi, theta, 2)
        assert got_s == pytest.approx(ref_s, rel=1e-12)
