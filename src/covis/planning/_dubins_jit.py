"""Compiled (numba) kernel of :func:`covis.planning.dubins.dubins_lengths`.

The same closed forms, in the same floating-point order, as the numpy kernel
``covis.planning.dubins._lengths_kernel``, one pair at a time, with one shortcut that
cannot change the answer: a word is evaluated only if its lower bound (the straight
segment of a CSC word, pi for the middle arc of a CCC word) is below the best total so
far. Words are tried in the order of :data:`covis.planning.dubins.WORDS` and replaced only
by a strictly shorter one, so ties resolve to the first word as ``numpy.argmin`` does.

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


@njit(cache=True, inline="always")
def _mod2pi(x: float) -> float:
    y = x - _TWO_PI * math.floor((x + _ANGLE_SNAP) * _INV_TWO_PI)
    return 0.0 if y < 0.0 else y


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
        d = math.hypot(dx, dy) / rho
        th = math.atan2(dy, dx)
        alpha = _mod2pi(q0[i0, 2] - th)
        beta = _mod2pi(q1[i1, 2] - th)
        sa = math.sin(alpha)
        sb = math.sin(beta)
        ca = math.cos(alpha)
        cb = math.cos(beta)
        cab = ca * cb + sa * sb
        d2 = d * d
        base = 2.0 * cab - d2
        diff = d * sa - d * sb
        best = math.inf
        word = 0
        # LSL, RSR: 2 + d^2 - 2 cab +- 2 d (sa - sb)
        common = 2.0 - base
        p_sq = common + 2.0 * diff
        if p_sq >= -1e-12:
            p = math.sqrt(max(p_sq, 0.0))
            if p < best:
                tmp = math.atan2(cb - ca, d + (sa - sb))
                total = p + _mod2pi(tmp - alpha) + _mod2pi(beta - tmp)
                if total < best:
                    best, word = total, 0
        p_sq = common + -2.0 * diff
        if p_sq >= -1e-12:
            p = math.sqrt(max(p_sq, 0.0))
            if p < best:
                tmp = math.atan2(ca - cb, d - (sa - sb))
                total = p + _mod2pi(alpha - tmp) + _mod2pi(tmp - beta)
                if total < best:
                    best, word = total, 1
        # LSR, RSL: -2 + d^2 + 2 cab +- 2 d (sa + sb)
        common = base + 2.0 * d2 - 2.0
        ssum = d * sa + d * sb
        p_sq = common + 2.0 * ssum
        if p_sq >= -1e-12:
            p = math.sqrt(max(p_sq, 0.0))
            if p < best:
                tmp = math.atan2(-ca - cb, d + (sa + sb)) + math.atan2(2.0, p)
                total = p + _mod2pi(tmp - alpha) + _mod2pi(tmp - beta)
                if total < best:
                    best, word = total, 2
        p_sq = common + -2.0 * ssum
        if p_sq >= -1e-12:
            p = math.sqrt(max(p_sq, 0.0))
            if p < best:
                tmp = math.atan2(ca + cb, d - (sa + sb)) - math.atan2(2.0, p)
                total = p + _mod2pi(alpha - tmp) + _mod2pi(beta - tmp)
                if total < best:
                    best, word = total, 3
        # RLR, LRL: middle arc 2 pi - acos(c) in [pi, 2 pi]
        if best > math.pi:
            c = (6.0 + base + 2.0 * diff) * 0.125
            if abs(c) <= 1.0 + 1e-12:
                p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
                if p < best:
                    phi = math.atan2(ca - cb, d - (sa - sb))
                    t = _mod2pi(alpha - phi + 0.5 * p)
                    total = p + t + _mod2pi(alpha - beta - t + p)
                    if total < best:
                        best, word = total, 4
            c = (6.0 + base + -2.0 * diff) * 0.125
            if abs(c) <= 1.0 + 1e-12:
                p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
                if p < best:
                    phi = math.atan2(ca - cb, d + (sa - sb))
                    t = _mod2pi(-alpha - phi + 0.5 * p)
                    total = p + t + _mod2pi(beta - alpha - t + p)
                    if total < best:
                        best, word = total, 5
        lengths[k] = best * rho
        words[k] = word
