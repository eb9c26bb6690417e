"""Compiled (numba) kernel of :func:`covis.planning.dubins.dubins_lengths`.

The closed forms of ``covis.planning.dubins._lengths_kernel`` (Shkel & Lumelsky), one
pair at a time, arranged to call few transcendental functions:

- no ``atan2`` for the direction of the goal and no ``sin``/``cos`` of the relative
  headings: with ``(cos th, sin th) = (dx, dy) / D``, ``sin(alpha)`` etc. follow from
  ``sin``/``cos`` of the two absolute headings by the angle-difference identities;
- each word's first arc is one ``atan2`` of the tangent direction already rotated by
  ``-alpha`` (complex products instead of sums of ``atan2``); its last arc follows from
  the first because first + last = ``beta - alpha`` modulo 2 pi for CSC words;
- lower bounds: a CSC word is at least its straight part plus ``mod(beta - alpha)``
  (LSL), ``mod(alpha - beta)`` (RSR) or the smaller of the two (LSR, RSL); a CCC word is
  at least its middle arc (>= pi) and at least d. LSL and RSR are evaluated first (their
  totals rarely need an ``atan2``), then every other word whose bound is below the best
  total so far.

Words are tried in the order of :data:`covis.planning.dubins.WORDS` and replaced only by
a strictly shorter one, so ties go to the first word, as with ``numpy.argmin``.
The lengths agree with the numpy kernel to rounding (1e-12 m at rho = 1 m).
Imported lazily (numba takes a few hundred milliseconds to import); compiled on first
import and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_ANGLE_SNAP = 1e-10
_SLACK = 1e-12   # a bound must beat the best by this much to be evaluated


@njit(cache=True, inline="always")
def _mod2pi(x: float) -> float:
    y = x - _TWO_PI * math.floor((x + _ANGLE_SNAP) * _INV_TWO_PI)
    return 0.0 if y < 0.0 else y


@njit(cache=True, inline="always")
def _atan2(y: float, x: float) -> float:
    """atan2 with signed zeros made positive: the direction (-0, -0) of a zero-length
    tangent (coincident configurations) is angle 0, not -pi."""
    return math.atan2(y + 0.0, x + 0.0)


@njit(cache=True, inline="always")
def _later(vx: float, vy: float, ux: float, uy: float) -> int:
    """Is the angle of v in [0, 2 pi) beyond that of the unit vector u? 1 yes, 0 no,
    -1 too close to tell (within 1e-9 rad of each other or of the 0 / 2 pi cut)."""
    scale = max(abs(vx), abs(vy))
    if scale == 0.0 or (vx > 0.0 and abs(vy) <= 1e-9 * scale) or (ux > 0.0 and abs(uy) <= 1e-9):
        return -1
    cross = ux * vy - uy * vx
    if abs(cross) <= 1e-9 * scale:
        return -1
    hv = 0 if vy > 0.0 else 1
    hu = 0 if uy > 0.0 else 1
    if hv != hu:
        return 1 if hv > hu else 0
    return 1 if cross > 0.0 else 0


@njit(cache=True, inline="always")
def _csc(w: int, p_sq: float, d: float, sa: float, ca: float, sb: float, cb: float,
         dab: float, dba: float) -> float:
    """Normalized total length of CSC word ``w`` (0 LSL, 1 RSR, 2 LSR, 3 RSL)."""
    p = math.sqrt(max(p_sq, 0.0))
    # LSL, RSR: the arcs add up to mod(beta - alpha) (LSL) or mod(alpha - beta) (RSR),
    # plus a full turn when the first arc alone is longer: decided without atan2 unless
    # the two angles are too close to tell
    sba = sb * ca - cb * sa   # sin(beta - alpha); cos(beta - alpha) = cab
    if w == 0:     # LSL: tangent direction (d + sa - sb, cb - ca), rotated by -alpha
        x = d + sa - sb
        y = cb - ca
        vx = x * ca + y * sa
        vy = y * ca - x * sa
        later = _later(vx, vy, ca * cb + sa * sb, sba)
        if later >= 0:
            return p + dab + _TWO_PI * later
        t = _mod2pi(_atan2(vy, vx))
        return p + t + _mod2pi(dab - t)
    if w == 1:     # RSR: (d - sa + sb, ca - cb), first arc alpha - tmp
        x = d - sa + sb
        y = ca - cb
        vx = x * ca + y * sa
        vy = -(y * ca - x * sa)
        later = _later(vx, vy, ca * cb + sa * sb, -sba)
        if later >= 0:
            return p + dba + _TWO_PI * later
        t = _mod2pi(_atan2(vy, vx))
        return p + t + _mod2pi(dba - t)
    if w == 2:     # LSR: tmp = atan2(-ca - cb, d + sa + sb) + atan2(2, p)
        x1 = d + sa + sb
        y1 = -ca - cb
        x = x1 * p - 2.0 * y1
        y = 2.0 * x1 + y1 * p
        t = _mod2pi(_atan2(y * ca - x * sa, x * ca + y * sa))
        return p + t + _mod2pi(t - dab)
    # RSL: tmp = atan2(ca + cb, d - sa - sb) - atan2(2, p)
    x1 = d - sa - sb
    y1 = ca + cb
    x = x1 * p + 2.0 * y1
    y = y1 * p - 2.0 * x1
    t = _mod2pi(_atan2(-(y * ca - x * sa), x * ca + y * sa))
    return p + t + _mod2pi(dab + t)


@njit(cache=True, inline="always")
def _ccc_bound(c: float, d: float) -> float:
    acos_max = 0.5 * math.pi - c if c >= 0.0 else 0.5 * math.pi * (1.0 - c)
    return max(d, _TWO_PI - acos_max)


@njit(cache=True, inline="always")
def _bound(p_sq: float, arcs: float) -> float:
    return math.sqrt(max(p_sq, 0.0)) + arcs if p_sq >= -1e-12 else math.inf


@njit(cache=True, nogil=True)
def lengths_kernel(q0: np.ndarray, q1: np.ndarray, rho: float, lengths: np.ndarray,
                   words: np.ndarray) -> None:  # pragma: no cover - compiled
    """Fill ``lengths (n,)`` (metres) and ``words (n,)`` for configuration rows (n, 3).

    ``q0`` and ``q1`` are C-contiguous ``(n, 3)`` or ``(1, 3)`` (one configuration for all).
    """
    s0 = 1 if q0.shape[0] > 1 else 0
    s1 = 1 if q1.shape[0] > 1 else 0
    for k in range(lengths.shape[0]):
        i0 = k * s0
        i1 = k * s1
        dx = q1[i1, 0] - q0[i0, 0]
        dy = q1[i1, 1] - q0[i0, 1]
        dist = math.sqrt(dx * dx + dy * dy)
        if dist > 0.0:
            cth = dx / dist
            sth = dy / dist
        else:
            cth = 1.0
            sth = 0.0
        d = dist / rho
        st0 = math.sin(q0[i0, 2])
        ct0 = math.cos(q0[i0, 2])
        st1 = math.sin(q1[i1, 2])
        ct1 = math.cos(q1[i1, 2])
        # alpha = theta0 - th, beta = theta1 - th
        sa = st0 * cth - ct0 * sth
        ca = ct0 * cth + st0 * sth
        sb = st1 * cth - ct1 * sth
        cb = ct1 * cth + st1 * sth
        dab = _mod2pi(q1[i1, 2] - q0[i0, 2])     # beta - alpha
        dba = _mod2pi(q0[i0, 2] - q1[i1, 2])     # alpha - beta
        cab = ca * cb + sa * sb
        d2 = d * d
        diff = d * (sa - sb)
        ssum = d * (sa + sb)
        p0 = 2.0 + d2 - 2.0 * cab + 2.0 * diff     # LSL
        p1 = 2.0 + d2 - 2.0 * cab - 2.0 * diff     # RSR
        p2 = -2.0 + d2 + 2.0 * cab + 2.0 * ssum    # LSR
        p3 = -2.0 + d2 + 2.0 * cab - 2.0 * ssum    # RSL
        near = min(dab, dba)
        b0 = _bound(p0, dab)
        b1 = _bound(p1, dba)
        b2 = _bound(p2, near)
        b3 = _bound(p3, near)
        # LSL and RSR first (their totals rarely need an atan2), then LSR and RSL
        # while their bounds can win
        best = math.inf
        word = 0
        if b0 < math.inf:
            best = _csc(0, p0, d, sa, ca, sb, cb, dab, dba)
        if b1 - _SLACK < best:
            total = _csc(1, p1, d, sa, ca, sb, cb, dab, dba)
            if total < best:
                best, word = total, 1
        if b2 - _SLACK < best:
            total = _csc(2, p2, d, sa, ca, sb, cb, dab, dba)
            if total < best:
                best, word = total, 2
        if b3 - _SLACK < best:
            total = _csc(3, p3, d, sa, ca, sb, cb, dab, dba)
            if total < best:
                best, word = total, 3
        # RLR, LRL: middle arc 2 pi - acos(c) in [pi, 2 pi]
        # a CCC word is at least d long and at least its middle arc 2 pi - acos(c), with
        # acos(c) <= pi/2 - c (c >= 0) and <= pi/2 (1 - c) (c < 0)
        if best - _SLACK > max(math.pi, d):
            c = (6.0 - d2 + 2.0 * cab + 2.0 * diff) * 0.125
            if abs(c) <= 1.0 + 1e-12 and _ccc_bound(c, d) - _SLACK < best:
                p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
                if p - _SLACK < best:
                    x = d - sa + sb   # phi = atan2(ca - cb, d - sa + sb); t = alpha - phi + p/2
                    y = ca - cb
                    t = _mod2pi(_atan2(-(y * ca - x * sa), x * ca + y * sa) + 0.5 * p)
                    total = p + t + _mod2pi((q0[i0, 2] - q1[i1, 2]) - t + p)
                    if total < best:
                        best = total
                        word = 4
            c = (6.0 - d2 + 2.0 * cab - 2.0 * diff) * 0.125
            if abs(c) <= 1.0 + 1e-12 and _ccc_bound(c, d) - _SLACK < best:
                p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
                if p - _SLACK < best:
                    x = d + sa - sb   # phi = atan2(ca - cb, d + sa - sb); t = -alpha - phi + p/2
                    y = ca - cb
                    t = _mod2pi(0.5 * p - _atan2(y * ca + x * sa, x * ca - y * sa))
                    total = p + t + _mod2pi((q1[i1, 2] - q0[i0, 2]) - t + p)
                    if total < best:
                        best = total
                        word = 5
        lengths[k] = best * rho
        words[k] = word
