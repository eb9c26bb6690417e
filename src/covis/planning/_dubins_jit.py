"""Compiled (numba) kernel of :func:`covis.planning.dubins.dubins_lengths`.

The closed forms of ``covis.planning.dubins._lengths_kernel`` (Shkel & Lumelsky) for all
six words of every pair, written branch-free so that LLVM vectorizes the loop (one pair
per SIMD lane, one thread):

- no ``atan2`` for the direction of the goal and no ``sin``/``cos`` of the relative
  headings: with ``(cos th, sin th) = (dx, dy) / D``, ``sin(alpha)`` etc. follow from
  ``sin``/``cos`` of the two absolute headings by the angle-difference identities;
- LSL and RSR take no ``atan2``: their two arcs sum to ``beta - alpha`` (resp.
  ``alpha - beta``) modulo 2 pi, plus one full turn exactly when the first arc exceeds
  that sum, which a comparison of the (rotated) tangent vector with the direction of
  ``beta - alpha`` decides (:func:`_fold`); LSR and RSL take one ``atan2`` each, of the
  tangent direction already rotated by ``-alpha`` (complex products instead of sums of
  ``atan2``), their last arc following from the first; RLR and LRL reuse the tangent
  vectors of RSR and LSL (an ``atan2`` each, plus one for each middle arc), so the four
  CSC words take two ``atan2`` and the CCC words four more where they are feasible;
- the configurations are copied per block into unit-stride columns and every output
  goes to its own 1-d array: with ``(n, 3)`` rows or 2-d outputs LLVM keeps the main
  loop scalar (about 4x slower);
- ``sin``, ``cos``, ``atan2`` and ``acos`` are inline polynomials (below) instead of
  calls into libm, which the vectorizer cannot widen; word selection and feasibility
  are selects, not branches.

Words are tried in the order of :data:`covis.planning.dubins.WORDS` and replaced only by
a strictly shorter one, so ties go to the first word, as with ``numpy.argmin``.

Accuracy of the inline functions (checked against libm in the tests): ``sin``/``cos``
within 2e-16 for headings of magnitude up to 1e5 rad (Cody-Waite reduction by pi/2 in
three parts, Taylor polynomials through degree 15 / 16 on [-pi/4, pi/4]); ``atan2``
within 4e-16 rad (reduction to |a| <= tan(pi/8), Chebyshev interpolant of degree 9 in
a^2 of (atan(a)/a - 1)/a^2). The lengths agree with the numpy kernel to 1e-12 m at
rho = 1 m (to 1e-10 rad times rho where an LSL or RSR first arc is within the 1e-10 rad
snap of its sum of arcs: :func:`_fold` decides that case by the same tolerance). Imported lazily (numba takes a few hundred milliseconds to import);
compiled on first import and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_ANGLE_SNAP = 1e-10
_PI = math.pi
_HALF_PI = 0.5 * math.pi
_QUARTER_PI = 0.25 * math.pi
_TAN_PI_8 = math.tan(math.pi / 8.0)
_TWO_OVER_PI = 2.0 / math.pi
# pi/2 = _PIO2_1 + _PIO2_2 + _PIO2_3, the first two with 33 significant bits (exact
# products with the quadrant number k for |k| < 2^20)
_PIO2_1 = 1.5707963267341256
_PIO2_2 = 6.077100506303966e-11
_PIO2_3 = 2.0222662487959506e-21
# (atan(a) / a - 1) / a^2 as a polynomial in z = a^2 on [0, tan(pi/8)^2]: Chebyshev
# interpolant of degree 9 (numpy.polynomial.Chebyshev.interpolate), max error of
# atan 1.1e-16 on |a| <= tan(pi/8)
_AT0 = -0.33333333333331516
_AT1 = 0.19999999999802026
_AT2 = -0.14285714274322206
_AT3 = 0.11111110319015749
_AT4 = -0.09090872281504862
_AT5 = 0.07691354281266516
_AT6 = -0.0665223787093906
_AT7 = 0.057497483410760664
_AT8 = -0.04520512595442775
_AT9 = 0.023182787692348546

@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _mod2pi(x: float) -> float:
    y = x - _TWO_PI * math.floor((x + _ANGLE_SNAP) * _INV_TWO_PI)
    return 0.0 if y < 0.0 else y


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x): reduction by pi/2, Taylor polynomials on [-pi/4, pi/4]."""
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    s = r + r * z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0 + z * (
        1.0 / 362880.0 + z * (-1.0 / 39916800.0 + z * (1.0 / 6227020800.0 + z * (
            -1.0 / 1307674368000.0)))))))
    c = 1.0 + z * (-0.5 + z * (1.0 / 24.0 + z * (-1.0 / 720.0 + z * (1.0 / 40320.0 + z * (
        -1.0 / 3628800.0 + z * (1.0 / 479001600.0 + z * (-1.0 / 87178291200.0 + z * (
            1.0 / 20922789888000.0))))))))
    # quadrant k mod 4 as a float (an integer conversion stops the vectorizer)
    q = k - 4.0 * math.floor(k * 0.25)
    odd = q == 1.0 or q == 3.0
    sin_x = c if odd else s
    cos_x = s if odd else c
    sin_x = -sin_x if q >= 2.0 else sin_x
    cos_x = -cos_x if (q == 1.0 or q == 2.0) else cos_x
    return sin_x, cos_x


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _atan2(y: float, x: float) -> float:
    """atan2 with signed zeros taken as positive: the direction (-0, -0) of a
    zero-length tangent (coincident configurations) is angle 0, not -pi."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay           # min(|x|, |y|)
    den = ay if swap else ax           # max(|x|, |y|)
    big = num > _TAN_PI_8 * den        # reduce atan(t) to atan((t - 1) / (t + 1)) + pi/4
    top = num - den if big else num
    bot = num + den if big else den
    a = top / bot if bot > 0.0 else 0.0
    z = a * a
    poly = _AT0 + z * (_AT1 + z * (_AT2 + z * (_AT3 + z * (_AT4 + z * (_AT5 + z * (
        _AT6 + z * (_AT7 + z * (_AT8 + z * _AT9))))))))
    r = a + a * z * poly
    r = r + _QUARTER_PI if big else r
    r = _HALF_PI - r if swap else r
    r = _PI - r if x < 0.0 else r
    return -r if y < 0.0 else r


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _csc_total(p: float, angle: float, arcs: float, sign: float) -> float:
    """p + t + mod(arcs + sign t) with t = mod(angle) the first arc."""
    t: float = _mod2pi(angle)
    total: float = p + t + _mod2pi(arcs + sign * t)
    return total


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _fold(p: float, ux: float, uy: float, arcs: float, c_arcs: float, s_arcs: float
          ) -> float:
    """``p + t + mod(arcs - t)`` with ``t = mod(angle of u)``, without the angle.

    The two arcs sum to ``arcs`` (in [0, 2 pi)) when ``t <= arcs`` and to ``arcs + 2 pi``
    otherwise, so only the comparison of ``t`` with ``arcs`` is needed: by half-planes
    (``t`` below or above pi), then, within a half, by the sign of ``sin(t - arcs)``
    (the cross product of ``(cos arcs, sin arcs)`` with ``u``) where the two are within
    a quarter turn and by ``cos t`` against ``cos arcs`` where they are not. ``|u| = p``
    scales the tolerance: ``t`` counts as above ``arcs`` only by more than the 1e-10 rad
    snap of :func:`_mod2pi`, and a ``t`` within the snap below 2 pi counts as 0, as
    ``_mod2pi`` makes it."""
    tol = _ANGLE_SNAP * p
    u_low = uy > 0.0 or (ux >= 0.0 and uy >= -_ANGLE_SNAP * ux)    # t in [0, pi)
    v_low = arcs < _PI
    dot = c_arcs * ux + s_arcs * uy                                # p cos(t - arcs)
    cross = c_arcs * uy - s_arcs * ux                              # p sin(t - arcs)
    cos_above = ux < p * c_arcs if u_low else ux > p * c_arcs     # same half, far apart
    same = cross > tol if dot > 0.0 else cos_above
    # t just above pi, arcs just below it: above only by more than the snap
    split = not (ux < 0.0 and dot > 0.0 and abs(cross) <= tol)
    above = same if u_low == v_low else (split and v_low)
    total: float = p + arcs + (_TWO_PI if above else 0.0)
    return total


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _csc_vectors(x0: float, y0: float, th0: float, x1: float, y1: float, th1: float,
                 inv_rho: float) -> tuple[float, int, float, float, float, float, float, float]:
    """Shortest CSC word (normalized length, index) and what the CCC words need: the
    tangent vectors of LSL and RSR (rotated into their first arc's frame) and the
    cosines of the RLR and LRL middle arcs."""
    dx = x1 - x0
    dy = y1 - y0
    dist = math.sqrt(dx * dx + dy * dy)
    pos = dist > 0.0
    inv = 1.0 / dist if pos else 0.0
    cth = dx * inv if pos else 1.0
    sth = dy * inv
    d = dist * inv_rho
    st0, ct0 = _sincos(th0)
    st1, ct1 = _sincos(th1)
    # alpha = theta0 - th, beta = theta1 - th
    sa = st0 * cth - ct0 * sth
    ca = ct0 * cth + st0 * sth
    sb = st1 * cth - ct1 * sth
    cb = ct1 * cth + st1 * sth
    dab = _mod2pi(th1 - th0)     # beta - alpha
    dba = _mod2pi(th0 - th1)     # alpha - beta
    cab = ca * cb + sa * sb      # cos(beta - alpha)
    sba = sb * ca - cb * sa      # sin(beta - alpha)
    d2 = d * d
    diff = d * (sa - sb)
    ssum = d * (sa + sb)

    # LSL: tangent direction (d + sa - sb, cb - ca), rotated by -alpha; |u| = p
    p_sq = 2.0 + d2 - 2.0 * cab + 2.0 * diff
    x = d + sa - sb
    y = cb - ca
    lsl_x = x * ca + y * sa
    lsl_y = y * ca - x * sa
    total = _fold(math.sqrt(max(p_sq, 0.0)), lsl_x, lsl_y, dab, cab, sba)
    best = total if p_sq >= -1e-12 else math.inf
    word = 0
    # RSR: (d - sa + sb, ca - cb), first arc alpha - tmp (the vector mirrored)
    p_sq = 2.0 + d2 - 2.0 * cab - 2.0 * diff
    x = d - sa + sb
    y = ca - cb
    rsr_x = x * ca + y * sa
    rsr_y = -(y * ca - x * sa)
    total = _fold(math.sqrt(max(p_sq, 0.0)), rsr_x, rsr_y, dba, cab, -sba)
    better = p_sq >= -1e-12 and total < best
    best = total if better else best
    word = 1 if better else word
    # LSR: tmp = atan2(-ca - cb, d + sa + sb) + atan2(2, p)
    p_sq = -2.0 + d2 + 2.0 * cab + 2.0 * ssum
    p = math.sqrt(max(p_sq, 0.0))
    x1 = d + sa + sb
    y1 = -ca - cb
    x = x1 * p - 2.0 * y1
    y = 2.0 * x1 + y1 * p
    total = _csc_total(p, _atan2(y * ca - x * sa, x * ca + y * sa), -dab, 1.0)
    better = p_sq >= -1e-12 and total < best
    best = total if better else best
    word = 2 if better else word
    # RSL: tmp = atan2(ca + cb, d - sa - sb) - atan2(2, p)
    p_sq = -2.0 + d2 + 2.0 * cab - 2.0 * ssum
    p = math.sqrt(max(p_sq, 0.0))
    x1 = d - sa - sb
    y1 = ca + cb
    x = x1 * p + 2.0 * y1
    y = y1 * p - 2.0 * x1
    total = _csc_total(p, _atan2(-(y * ca - x * sa), x * ca + y * sa), dab, 1.0)
    better = p_sq >= -1e-12 and total < best
    best = total if better else best
    word = 3 if better else word
    c_rlr = (6.0 - d2 + 2.0 * cab + 2.0 * diff) * 0.125
    c_lrl = (6.0 - d2 + 2.0 * cab - 2.0 * diff) * 0.125
    return best, word, lsl_x, lsl_y, rsr_x, rsr_y, c_rlr, c_lrl


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _csc(x0: float, y0: float, th0: float, x1: float, y1: float, th1: float,
         inv_rho: float) -> tuple[float, int, float, float, float, float]:
    """:func:`_csc_vectors` with the tangent angles of LSL and RSR (what :func:`_ccc`
    takes) instead of their vectors: for scalar callers."""
    best, word, lsl_x, lsl_y, rsr_x, rsr_y, c_rlr, c_lrl = _csc_vectors(
        x0, y0, th0, x1, y1, th1, inv_rho)
    return best, word, _atan2(lsl_y, lsl_x), _atan2(rsr_y, rsr_x), c_rlr, c_lrl


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _feasible_ccc(c_rlr: float, c_lrl: float) -> bool:
    return abs(c_rlr) <= 1.0 + 1e-12 or abs(c_lrl) <= 1.0 + 1e-12


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _ccc(best: float, word: int, angle_lsl: float, angle_rsr: float, c_rlr: float,
         c_lrl: float, dth: float) -> tuple[float, int]:
    """The CCC words after the CSC ones (replaced only when strictly shorter);
    ``dth = theta0 - theta1``."""
    # RLR: middle arc p = 2 pi - acos(c) in [pi, 2 pi];
    # phi = atan2(ca - cb, d - sa + sb); t = alpha - phi + p/2, and alpha - phi is the
    # angle of RSR's tangent (the same vector rotated by -alpha)
    c = c_rlr
    cc = min(max(c, -1.0), 1.0)
    p = _TWO_PI - _atan2(math.sqrt((1.0 - cc) * (1.0 + cc)), cc)
    t = _mod2pi(angle_rsr + 0.5 * p)
    total = p + t + _mod2pi(dth - t + p)
    better = abs(c) <= 1.0 + 1e-12 and total < best
    best = total if better else best
    word = 4 if better else word
    # LRL: phi = atan2(ca - cb, d + sa - sb); t = -alpha - phi + p/2, and -(alpha + phi)
    # is the angle of LSL's tangent (the mirror vector, rotated by -alpha), mod 2 pi
    c = c_lrl
    cc = min(max(c, -1.0), 1.0)
    p = _TWO_PI - _atan2(math.sqrt((1.0 - cc) * (1.0 + cc)), cc)
    t = _mod2pi(0.5 * p + angle_lsl)
    total = p + t + _mod2pi(-dth - t + p)
    better = abs(c) <= 1.0 + 1e-12 and total < best
    best = total if better else best
    word = 5 if better else word
    return best, word


_CHUNK = 1024
"""Pairs per block of the two-pass kernel (its scratch arrays stay in the L1/L2 cache)."""


@njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _columns(q: np.ndarray, lo: int, n: int, x: np.ndarray, y: np.ndarray, th: np.ndarray
             ) -> None:  # pragma: no cover - compiled
    """Rows ``lo:lo + n`` of ``q (m, 3)`` (or its one row, repeated) into three columns."""
    if q.shape[0] == 1:
        x[:n] = q[0, 0]
        y[:n] = q[0, 1]
        th[:n] = q[0, 2]
    else:
        for j in range(n):
            x[j] = q[lo + j, 0]
            y[j] = q[lo + j, 1]
            th[j] = q[lo + j, 2]


@njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _csc_block(n: int, x0: np.ndarray, y0: np.ndarray, th0: np.ndarray, x1: np.ndarray,
               y1: np.ndarray, th1: np.ndarray, inv_rho: float, best: np.ndarray,
               word: np.ndarray, u: np.ndarray, c_rlr: np.ndarray, c_lrl: np.ndarray,
               dth: np.ndarray) -> None:  # pragma: no cover - compiled
    """Pass 1 over ``n`` pairs: the CSC words, and the CCC inputs, into the scratch.

    Unit-stride columns in, one array per output: LLVM vectorizes this loop (an
    ``(n, 3)`` row-major input or a 2-d output keeps it scalar, about 4x slower)."""
    u0, u1, u2, u3 = u[0], u[1], u[2], u[3]
    for j in range(n):
        (best[j], word[j], u0[j], u1[j], u2[j], u3[j], c_rlr[j], c_lrl[j]) = _csc_vectors(
            x0[j], y0[j], th0[j], x1[j], y1[j], th1[j], inv_rho)
        dth[j] = th0[j] - th1[j]


@njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def lengths_kernel(q0: np.ndarray, q1: np.ndarray, rho: float, lengths: np.ndarray,
                   words: np.ndarray) -> None:  # pragma: no cover - compiled
    """Fill ``lengths (n,)`` (metres) and ``words (n,)`` for configuration rows (n, 3).

    ``q0`` and ``q1`` are C-contiguous ``(n, 3)`` or ``(1, 3)`` (one configuration for all).
    Per block of pairs: the configurations into unit-stride columns, then two passes, both
    vectorized: the four CSC words of every pair, then the two CCC words only for the
    pairs where one is feasible (a middle-arc cosine within [-1, 1], i.e. the turning
    circles are close enough; about half of random pairs spread over ten turning radii),
    gathered into contiguous scratch arrays.
    """
    inv_rho = 1.0 / rho
    n = lengths.shape[0]
    size = min(n, _CHUNK)
    cols = np.empty((6, size))
    x0, y0, th0, x1, y1, th1 = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    best = np.empty(size)
    word = np.empty(size, dtype=np.int64)
    u = np.empty((4, size))
    u0, u1, u2, u3 = u[0], u[1], u[2], u[3]
    c_rlr = np.empty(size)
    c_lrl = np.empty(size)
    dth = np.empty(size)
    idx = np.empty(size, dtype=np.int64)
    g_best = np.empty(size)
    g_word = np.empty(size, dtype=np.int64)
    g_u = np.empty((4, size))
    g0, g1, g2, g3 = g_u[0], g_u[1], g_u[2], g_u[3]
    g_rlr = np.empty(size)
    g_lrl = np.empty(size)
    g_dth = np.empty(size)
    for lo in range(0, n, _CHUNK):
        m = min(n, lo + _CHUNK) - lo
        _columns(q0, lo, m, x0, y0, th0)
        _columns(q1, lo, m, x1, y1, th1)
        _csc_block(m, x0, y0, th0, x1, y1, th1, inv_rho, best, word, u, c_rlr, c_lrl, dth)
        k = 0
        for j in range(m):  # the pairs with a feasible CCC word
            if _feasible_ccc(c_rlr[j], c_lrl[j]):
                idx[k] = j
                k += 1
        for i in range(k):  # gather
            j = idx[i]
            g_best[i] = best[j]
            g_word[i] = word[j]
            g0[i] = u0[j]
            g1[i] = u1[j]
            g2[i] = u2[j]
            g3[i] = u3[j]
            g_rlr[i] = c_rlr[j]
            g_lrl[i] = c_lrl[j]
            g_dth[i] = dth[j]
        for i in range(k):  # pass 2, contiguous: vectorizes
            g_best[i], g_word[i] = _ccc(g_best[i], g_word[i], _atan2(g1[i], g0[i]),
                                        _atan2(g3[i], g2[i]), g_rlr[i], g_lrl[i], g_dth[i])
        for i in range(k):  # scatter back
            j = idx[i]
            best[j] = g_best[i]
            word[j] = g_word[i]
        for j in range(m):
            lengths[lo + j] = best[j] * rho
            words[lo + j] = word[j]
