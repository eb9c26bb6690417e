"""Dubins paths against an independent geometric construction, closed forms and invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.errors import PlanningError
from covis.planning.dubins import WORDS, dubins_lengths, dubins_path, dubins_segments

TWO_PI = 2.0 * math.pi


def _m(a: float) -> float:
    return a % TWO_PI


def _reference(q0: np.ndarray, q1: np.ndarray, rho: float) -> tuple[float, str]:
    """Shortest Dubins path by explicit turning circles and tangent lines (scalar).

    Written independently of the normalized closed forms: every candidate of the six
    words is built from circle centres, tangent headings and circle intersections.
    """
    x0, y0, t0 = (float(v) for v in q0)
    x1, y1, t1 = (float(v) for v in q1)
    left0 = (x0 - rho * math.sin(t0), y0 + rho * math.cos(t0))
    right0 = (x0 + rho * math.sin(t0), y0 - rho * math.cos(t0))
    left1 = (x1 - rho * math.sin(t1), y1 + rho * math.cos(t1))
    right1 = (x1 + rho * math.sin(t1), y1 - rho * math.cos(t1))
    cands: list[tuple[float, str]] = []

    def vec(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float, float]:
        dx, dy = b[0] - a[0], b[1] - a[1]
        return dx, dy, math.hypot(dx, dy)

    # LSL / RSR: outer tangents, heading along the centre line
    dx, dy, dist = vec(left0, left1)
    psi = math.atan2(dy, dx) if dist > 0 else t0
    cands.append((rho * (_m(psi - t0) + _m(t1 - psi)) + dist, "LSL"))
    dx, dy, dist = vec(right0, right1)
    psi = math.atan2(dy, dx) if dist > 0 else t0
    cands.append((rho * (_m(t0 - psi) + _m(psi - t1)) + dist, "RSR"))
    # LSR / RSL: inner tangents, centre line = straight +- 2 rho along the normal
    dx, dy, dist = vec(left0, right1)
    if dist >= 2 * rho:
        straight = math.sqrt(dist * dist - 4 * rho * rho)
        psi = math.atan2(dy, dx) + math.atan2(2 * rho, straight)
        cands.append((rho * (_m(psi - t0) + _m(psi - t1)) + straight, "LSR"))
    dx, dy, dist = vec(right0, left1)
    if dist >= 2 * rho:
        straight = math.sqrt(dist * dist - 4 * rho * rho)
        psi = math.atan2(dy, dx) - math.atan2(2 * rho, straight)
        cands.append((rho * (_m(t0 - psi) + _m(t1 - psi)) + straight, "RSL"))
    # RLR / LRL: middle circle tangent to both, at distance 2 rho from each centre
    for word, ca, cb in (("RLR", right0, right1), ("LRL", left0, left1)):
        dx, dy, dist = vec(ca, cb)
        if dist > 4 * rho or dist == 0.0:
            continue
        h = math.sqrt(max(4 * rho * rho - dist * dist / 4, 0.0))
        mx, my = ca[0] + dx / 2, ca[1] + dy / 2
        for sgn in (1.0, -1.0):
            cm = (mx - sgn * h * dy / dist, my + sgn * h * dx / dist)
            a1 = math.atan2(cm[1] - ca[1], cm[0] - ca[0])
            a2 = math.atan2(cm[1] - cb[1], cm[0] - cb[0])
            if word == "RLR":
                h1, h2 = a1 - math.pi / 2, a2 - math.pi / 2
                arcs = _m(t0 - h1) + _m(h2 - h1) + _m(h2 - t1)
            else:
                h1, h2 = a1 + math.pi / 2, a2 + math.pi / 2
                arcs = _m(h1 - t0) + _m(h1 - h2) + _m(t1 - h2)
            cands.append((rho * arcs, word))
    return min(cands)


def _random_pairs(rng: np.random.Generator, n: int, spread: float) -> tuple[np.ndarray, np.ndarray]:
    q0 = np.c_[rng.uniform(-spread, spread, (n, 2)), rng.uniform(-10, 10, n)]
    q1 = np.c_[rng.uniform(-spread, spread, (n, 2)), rng.uniform(-10, 10, n)]
    return q0, q1


@pytest.mark.parametrize("spread", [0.3, 2.0, 20.0])
def test_lengths_match_geometric_reference(spread: float) -> None:
    rng = np.random.default_rng(7)
    q0, q1 = _random_pairs(rng, 600, spread)
    rho = 0.8
    lengths, words = dubins_lengths(q0, q1, rho)
    for i in range(q0.shape[0]):
        ref_len, _ = _reference(q0[i], q1[i], rho)
        assert lengths[i] == pytest.approx(ref_len, rel=1e-9, abs=1e-9)
    # every word occurs as the shortest somewhere in the close-range set
    if spread == 0.3:
        assert set(words.tolist()) >= {0, 1, 4, 5}


def test_paths_end_at_goal_with_reported_word() -> None:
    rng = np.random.default_rng(3)
    q0, q1 = _random_pairs(rng, 300, 3.0)
    for i in range(q0.shape[0]):
        path = dubins_path(q0[i], q1[i], 0.7)
        end = path.config_at(np.array([path.length]))[0]
        assert np.hypot(*(end[:2] - q1[i, :2])) < 1e-9
        assert abs((end[2] - q1[i, 2] + math.pi) % TWO_PI - math.pi) < 1e-9
        assert path.word in WORDS
        assert np.all(path.segment_lengths >= 0)
        assert path.length == pytest.approx(float(path.segment_lengths.sum()))


def _after_arc(q: np.ndarray, turn: str, angle: float, rho: float) -> np.ndarray:
    """Configuration after turning ``angle`` (rad) left or right on a rho-circle."""
    sgn = 1.0 if turn == "L" else -1.0
    cx = q[0] - sgn * rho * math.sin(q[2])
    cy = q[1] + sgn * rho * math.cos(q[2])
    th = q[2] + sgn * angle
    return np.array([cx + sgn * rho * math.sin(th), cy - sgn * rho * math.cos(th), th])


def test_brute_force_dynamic_programming_over_first_arcs() -> None:
    """Bellman check: no first arc (dense search over L/R and angle) then a shortest
    path beats the reported length, and splitting at the reported first arc is exact."""
    rng = np.random.default_rng(11)
    rho = 1.0
    arcs = np.linspace(0.0, TWO_PI, 721)
    for _ in range(25):
        q0 = np.r_[rng.uniform(-2, 2, 2), rng.uniform(0, TWO_PI)]
        q1 = np.r_[rng.uniform(-3, 3, 2), rng.uniform(0, TWO_PI)]
        best = float(dubins_lengths(q0, q1, rho)[0][0])
        for turn in "LR":
            mids = np.array([_after_arc(q0, turn, a, rho) for a in arcs])
            rest, _ = dubins_lengths(mids, q1, rho)
            assert np.all(arcs * rho + rest >= best - 1e-9)
        path = dubins_path(q0, q1, rho)
        mid = _after_arc(q0, path.word[0], path.segment_lengths[0] / rho, rho)
        rest = float(dubins_lengths(mid, q1, rho)[0][0])
        assert path.segment_lengths[0] + rest == pytest.approx(best, abs=1e-9)


def test_known_values() -> None:
    rho = 1.5
    # straight ahead: the distance
    lengths, words = dubins_lengths(np.array([1.0, 2.0, 0.3]),
                                    np.array([1.0 + 4 * math.cos(0.3), 2.0 + 4 * math.sin(0.3), 0.3]),
                                    rho)
    assert lengths[0] == pytest.approx(4.0, rel=1e-12)
    # half circle to the left
    lengths, _ = dubins_lengths(np.array([0.0, 0.0, 0.0]), np.array([0.0, 2 * rho, math.pi]), rho)
    assert lengths[0] == pytest.approx(math.pi * rho, rel=1e-12)
    # quarter circle to the right
    lengths, _ = dubins_lengths(np.array([0.0, 0.0, 0.0]), np.array([rho, -rho, -math.pi / 2]), rho)
    assert lengths[0] == pytest.approx(math.pi * rho / 2, rel=1e-12)
    # same position, opposite heading: CCC with arcs pi/3, 5 pi/3, pi/3 -> 7 pi/3 rho
    lengths, words = dubins_lengths(np.zeros(3), np.array([0.0, 0.0, math.pi]), rho)
    assert lengths[0] == pytest.approx(7 * math.pi / 3 * rho, rel=1e-12)
    assert WORDS[int(words[0])] in ("RLR", "LRL")
    # coincident configurations (heading given modulo 2 pi)
    lengths, _ = dubins_lengths(np.array([1.0, 1.0, 0.5]), np.array([1.0, 1.0, 0.5 + 4 * math.pi]), rho)
    assert lengths[0] == pytest.approx(0.0, abs=1e-12)
    # sideways by 2 rho, same heading: quarter circle, quarter circle (LR, no straight)
    lengths, _ = dubins_lengths(np.zeros(3), np.array([2 * rho, 2 * rho, 0.0]), rho)
    assert lengths[0] == pytest.approx(math.pi * rho, rel=1e-12)


def test_length_bounds_symmetries_and_wrapping() -> None:
    rng = np.random.default_rng(5)
    q0, q1 = _random_pairs(rng, 2000, 4.0)
    rho = 0.6
    lengths, _ = dubins_lengths(q0, q1, rho)
    euclid = np.hypot(*(q1[:, :2] - q0[:, :2]).T)
    assert np.all(lengths >= euclid - 1e-12)
    # upper bound: turn on a circle to face anywhere then go straight is at most
    # euclid + 2 pi rho + 2 pi rho (arc, straight, arc) -> a loose but real bound
    assert np.all(lengths <= euclid + 4 * math.pi * rho + 1e-9)
    # mirror across the x axis swaps L and R and keeps the length
    mir0, mir1 = q0 * [1, -1, -1], q1 * [1, -1, -1]
    np.testing.assert_allclose(dubins_lengths(mir0, mir1, rho)[0], lengths, rtol=1e-9, atol=1e-9)
    # reversing the motion: q1 reversed -> q0 reversed has the same length
    rev0 = q1 + np.array([0.0, 0.0, math.pi])
    rev1 = q0 + np.array([0.0, 0.0, math.pi])
    np.testing.assert_allclose(dubins_lengths(rev0, rev1, rho)[0], lengths, rtol=1e-9, atol=1e-9)
    # rigid motion invariance and heading wrapping
    c, s = math.cos(0.7), math.sin(0.7)
    rot = np.array([[c, -s], [s, c]])
    r0 = np.c_[q0[:, :2] @ rot.T + [3, -2], q0[:, 2] + 0.7 + TWO_PI]
    r1 = np.c_[q1[:, :2] @ rot.T + [3, -2], q1[:, 2] + 0.7 - 2 * TWO_PI]
    np.testing.assert_allclose(dubins_lengths(r0, r1, rho)[0], lengths, rtol=1e-8, atol=1e-9)
    # scaling: length scales with rho and positions together
    np.testing.assert_allclose(dubins_lengths(q0 * [2, 2, 1], q1 * [2, 2, 1], 2 * rho)[0],
                               2 * lengths, rtol=1e-9, atol=1e-9)


def test_degenerate_inputs() -> None:
    rho = 1.0
    # tiny distances: continuity with the coincident case
    for eps in (1e-14, 1e-10, 1e-7):
        lengths, _ = dubins_lengths(np.zeros(3), np.array([eps, 0.0, 0.0]), rho)
        assert lengths[0] == pytest.approx(eps, abs=1e-9)
    # exactly tangent circles (acos / sqrt argument at the edge of its domain)
    q1s = np.array([[4 * rho, 0.0, math.pi], [2 * rho, 0.0, 0.0], [0.0, 2 * rho, 0.0]])
    lengths, _ = dubins_lengths(np.zeros(3), q1s, rho)
    for q1, length in zip(q1s, lengths, strict=True):
        assert np.isfinite(length)
        assert length == pytest.approx(_reference(np.zeros(3), q1, rho)[0], rel=1e-9, abs=1e-9)
    # broadcasting a single start against many goals
    goals = np.c_[np.linspace(-2, 2, 7), np.zeros(7), np.zeros(7)]
    many, _ = dubins_lengths(np.zeros(3), goals, rho)
    single = [dubins_lengths(np.zeros(3), g, rho)[0][0] for g in goals]
    np.testing.assert_allclose(many, single)
    # segments agree with the lengths kernel
    segs, _ = dubins_segments(np.zeros((7, 3)), goals, rho)
    np.testing.assert_allclose(segs.sum(axis=1), many, atol=1e-12)


@pytest.mark.parametrize("bad_rho", [0.0, -1.0, math.nan, math.inf])
def test_bad_rho_raises(bad_rho: float) -> None:
    with pytest.raises(PlanningError):
        dubins_lengths(np.zeros(3), np.ones(3), bad_rho)


def test_bad_shapes_raise() -> None:
    with pytest.raises(PlanningError):
        dubins_lengths(np.zeros((4, 2)), np.ones((4, 3)), 1.0)
    with pytest.raises(PlanningError):
        dubins_path(np.zeros((2, 3)), np.ones(3), 1.0)


def test_sampling_spacing_curvature_and_ends() -> None:
    rng = np.random.default_rng(9)
    q0, q1 = _random_pairs(rng, 60, 3.0)
    rho, step = 0.5, 0.05
    for i in range(q0.shape[0]):
        path = dubins_path(q0[i], q1[i], rho)
        pts = path.sample(step)
        np.testing.assert_allclose(pts[0, :2], q0[i, :2], atol=1e-12)
        np.testing.assert_allclose(pts[-1, :2], q1[i, :2], atol=1e-9)
        assert pts.shape[0] == math.ceil(path.length / step - 1e-9) + 1 or path.length == 0
        chord = np.hypot(*np.diff(pts[:, :2], axis=0).T)
        dtheta = np.abs((np.diff(pts[:, 2]) + math.pi) % TWO_PI - math.pi)
        inner_chord, inner_dtheta = chord[:-1], dtheta[:-1]  # the last gap may be shorter
        # arc-length spacing: chord between the chord of a rho-circle arc and the step
        assert np.all(inner_chord <= step + 1e-9)
        assert np.all(inner_chord >= 2 * rho * math.sin(step / (2 * rho)) - 1e-9)
        # curvature bound: heading changes at most step / rho per step
        assert np.all(inner_dtheta <= step / rho + 1e-9)
        assert np.all(dtheta <= step / rho + 1e-9)
        # heading of the final sample is the goal heading
        assert abs((pts[-1, 2] - q1[i, 2] + math.pi) % TWO_PI - math.pi) < 1e-9


def test_sampling_straight_line_is_evenly_spaced() -> None:
    path = dubins_path(np.zeros(3), np.array([1.0, 0.0, 0.0]), 2.0)
    pts = path.sample(0.25)
    np.testing.assert_allclose(pts[:, 0], [0, 0.25, 0.5, 0.75, 1.0], atol=1e-12)
    with pytest.raises(PlanningError):
        path.sample(0.0)


def test_batch_sampling_matches_single_paths() -> None:
    from covis.planning.dubins import dubins_sample_many

    rng = np.random.default_rng(21)
    q0, q1 = _random_pairs(rng, 80, 3.0)
    rho = 0.9
    configs, s_m = dubins_sample_many(q0, q1, rho, 13)
    for i in range(q0.shape[0]):
        path = dubins_path(q0[i], q1[i], rho)
        assert s_m[i, -1] == pytest.approx(path.length)
        ref = path.config_at(s_m[i])
        np.testing.assert_allclose(configs[i, :, :2], ref[:, :2], atol=1e-9)
        dth = (configs[i, :, 2] - ref[:, 2] + math.pi) % TWO_PI - math.pi
        np.testing.assert_allclose(dth, 0.0, atol=1e-9)
    np.testing.assert_allclose(configs[:, -1, :2], q1[:, :2], atol=1e-9)


def _hard_pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Random pairs plus the cases where words tie or change: short distances (CCC
    words), coincident points, collinear and antiparallel headings, 0 / 2 pi wraps."""
    q0 = np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(-7, 7, n)]
    q1 = np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(-7, 7, n)]
    k = n // 8
    q1[:k, :2] = q0[:k, :2] + rng.uniform(-0.5, 0.5, (k, 2))          # CCC territory
    q1[k:2 * k] = q0[k:2 * k]                                          # same configuration
    q1[2 * k:3 * k, :2] = q0[2 * k:3 * k, :2]                          # turn on the spot
    q0[3 * k:4 * k, 2] = 0.0                                           # on the x axis,
    q1[3 * k:4 * k, 1] = q0[3 * k:4 * k, 1]                            # heading along it
    q1[3 * k:4 * k, 2] = rng.choice([0.0, np.pi, TWO_PI, -np.pi], k)
    q0[4 * k:5 * k, 2] = np.round(q0[4 * k:5 * k, 2] / (np.pi / 2)) * (np.pi / 2)
    q1[4 * k:5 * k, 2] = np.round(q1[4 * k:5 * k, 2] / (np.pi / 2)) * (np.pi / 2)
    return q0, q1


@pytest.mark.parametrize("rho", [0.3, 1.0, 2.5])
def test_compiled_kernel_matches_numpy_kernel(rho: float) -> None:
    from covis.planning.dubins import _normalize, _words_kernel, dubins_lengths_numpy

    q0, q1 = _hard_pairs(np.random.default_rng(7), 40_000)
    got, got_w = dubins_lengths(q0, q1, rho)
    ref, ref_w = dubins_lengths_numpy(q0, q1, rho)
    apart = np.hypot(q1[:, 0] - q0[:, 0], q1[:, 1] - q0[:, 1]) > 0
    np.testing.assert_allclose(got[apart], ref[apart], rtol=0, atol=1e-10)
    # a different word only where two words have the same length (a tie)
    d, alpha, beta = _normalize(q0, q1, rho)
    totals = _words_kernel(d, alpha, beta).sum(axis=2) * rho          # (6, n)
    k = np.flatnonzero(apart & (got_w != ref_w))
    np.testing.assert_allclose(totals[got_w[k], k], got[k], rtol=0, atol=1e-9)
    # coincident positions: the numpy kernel's atan2(0, 0) can add a full turn; the
    # compiled kernel must match the independent construction
    for j in np.flatnonzero(~apart)[::7]:
        assert got[j] == pytest.approx(_reference(q0[j], q1[j], rho)[0], abs=1e-9)
    assert np.all(got <= ref + 1e-10)


def test_compiled_kernel_broadcasts_one_configuration() -> None:
    rng = np.random.default_rng(3)
    q = np.c_[rng.uniform(-5, 5, (50, 2)), rng.uniform(0, TWO_PI, 50)]
    s = np.array([0.5, -1.0, 2.0])
    from_s, _ = dubins_lengths(s, q, 1.2)
    to_s, _ = dubins_lengths(q, s, 1.2)
    for k in range(len(q)):
        assert from_s[k] == pytest.approx(_reference(s, q[k], 1.2)[0], abs=1e-9)
        assert to_s[k] == pytest.approx(_reference(q[k], s, 1.2)[0], abs=1e-9)
    with pytest.raises(PlanningError):
        dubins_lengths(q[:3], q[:4], 1.0)


def test_compiled_kernel_broadcasts_over_several_blocks() -> None:
    from covis.planning.dubins import dubins_lengths_numpy

    rng = np.random.default_rng(11)
    q = np.c_[rng.uniform(-6, 6, (2500, 2)), rng.uniform(0, TWO_PI, 2500)]  # > 2 blocks
    s = np.array([0.3, -0.2, 1.0])
    for a, b in ((s, q), (q, s)):
        got, _ = dubins_lengths(a, b, 1.0)
        ref, _ = dubins_lengths_numpy(a, b, 1.0)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
