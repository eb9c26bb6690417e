"""Exact shortest Dubins paths, vectorized over many configuration pairs.

A configuration is ``(x, y, theta)`` with ``theta`` the heading in radians
(counter-clockwise from +x). A Dubins path is the shortest curve of bounded
curvature ``1 / rho`` joining two configurations; it is one of the six words
LSL, RSR, LSR, RSL, RLR, LRL (L = left turn, R = right turn, S = straight).

The closed forms follow Shkel & Lumelsky, "Classification of the Dubins set"
(Robotics and Autonomous Systems, 2001) in the normalized frame where the start
is at the origin, the goal lies on the +x axis at distance ``d = D / rho``, and
``alpha`` / ``beta`` are the start / goal headings relative to that axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from covis.errors import PlanningError

__all__ = [
    "WORDS",
    "DubinsPath",
    "dubins_lengths",
    "dubins_lengths_numpy",
    "dubins_path",
    "dubins_sample_many",
    "dubins_segments",
]

WORDS: tuple[str, ...] = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")

_TWO_PI = 2.0 * math.pi
# Angles within this of 2*pi are snapped to 0 (rounding of an exact zero turn).
_ANGLE_SNAP = 1e-10
# Chunk size of the vectorized kernel: keeps temporaries in cache.
_CHUNK = 16384


def _check_rho(rho: float) -> float:
    rho = float(rho)
    if not math.isfinite(rho) or rho <= 0.0:
        raise PlanningError(f"turning radius rho must be a positive finite number, got {rho!r}")
    return rho


def _as_configs(q: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise PlanningError(f"{name} must have shape (3,) or (n, 3), got {np.shape(q)}")
    return arr


def _mod2pi(x: np.ndarray) -> np.ndarray:
    """Wrap angles into [0, 2*pi); values within _ANGLE_SNAP of 2*pi become 0."""
    k = np.floor((x + _ANGLE_SNAP) * (1.0 / _TWO_PI))
    y = x - _TWO_PI * k  # in [-snap, 2 pi - snap)
    np.maximum(y, 0.0, out=y)
    return y


def _normalize(q0: np.ndarray, q1: np.ndarray, rho: float) -> tuple[np.ndarray, ...]:
    """Normalized distance d and relative headings alpha, beta (all (n,))."""
    dx = q1[:, 0] - q0[:, 0]
    dy = q1[:, 1] - q0[:, 1]
    d = np.hypot(dx, dy) / rho
    th = np.arctan2(dy, dx)  # atan2(0, 0) = 0: harmless, since d = 0 then
    alpha = _mod2pi(q0[:, 2] - th)
    beta = _mod2pi(q1[:, 2] - th)
    return d, alpha, beta


def _words_kernel(d: np.ndarray, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Normalized segment lengths of all six words: (6, n, 3), inf where infeasible."""
    n = d.shape[0]
    out = np.full((6, n, 3), np.inf)
    sa, sb = np.sin(alpha), np.sin(beta)
    ca, cb = np.cos(alpha), np.cos(beta)
    cab = ca * cb + sa * sb  # cos(alpha - beta)
    d2 = d * d

    # LSL
    p_sq = 2.0 + d2 - 2.0 * cab + 2.0 * d * (sa - sb)
    ok = p_sq >= -1e-12
    tmp = np.arctan2(cb - ca, d + sa - sb)
    out[0, ok, 0] = _mod2pi(tmp - alpha)[ok]
    out[0, ok, 1] = np.sqrt(np.maximum(p_sq, 0.0))[ok]
    out[0, ok, 2] = _mod2pi(beta - tmp)[ok]
    # RSR
    p_sq = 2.0 + d2 - 2.0 * cab + 2.0 * d * (sb - sa)
    ok = p_sq >= -1e-12
    tmp = np.arctan2(ca - cb, d - sa + sb)
    out[1, ok, 0] = _mod2pi(alpha - tmp)[ok]
    out[1, ok, 1] = np.sqrt(np.maximum(p_sq, 0.0))[ok]
    out[1, ok, 2] = _mod2pi(tmp - beta)[ok]
    # LSR
    p_sq = -2.0 + d2 + 2.0 * cab + 2.0 * d * (sa + sb)
    ok = p_sq >= -1e-12
    p = np.sqrt(np.maximum(p_sq, 0.0))
    tmp = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
    out[2, ok, 0] = _mod2pi(tmp - alpha)[ok]
    out[2, ok, 1] = p[ok]
    out[2, ok, 2] = _mod2pi(tmp - beta)[ok]
    # RSL
    p_sq = -2.0 + d2 + 2.0 * cab - 2.0 * d * (sa + sb)
    ok = p_sq >= -1e-12
    p = np.sqrt(np.maximum(p_sq, 0.0))
    tmp = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
    out[3, ok, 0] = _mod2pi(alpha - tmp)[ok]
    out[3, ok, 1] = p[ok]
    out[3, ok, 2] = _mod2pi(beta - tmp)[ok]
    # RLR
    c = (6.0 - d2 + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
    ok = np.abs(c) <= 1.0 + 1e-12
    phi = np.arctan2(ca - cb, d - sa + sb)
    p = _TWO_PI - np.arccos(np.clip(c, -1.0, 1.0))  # middle arc in [pi, 2 pi]
    t = _mod2pi(alpha - phi + 0.5 * p)
    out[4, ok, 0] = t[ok]
    out[4, ok, 1] = p[ok]
    out[4, ok, 2] = _mod2pi(alpha - beta - t + p)[ok]
    # LRL
    c = (6.0 - d2 + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
    ok = np.abs(c) <= 1.0 + 1e-12
    phi = np.arctan2(ca - cb, d + sa - sb)
    p = _TWO_PI - np.arccos(np.clip(c, -1.0, 1.0))  # middle arc in [pi, 2 pi]
    t = _mod2pi(-alpha - phi + 0.5 * p)
    out[5, ok, 0] = t[ok]
    out[5, ok, 1] = p[ok]
    out[5, ok, 2] = _mod2pi(beta - alpha - t + p)[ok]
    return out


def _lengths_kernel(d: np.ndarray, alpha: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, ...]:
    """Total normalized length of the shortest word and its index, (n,) each.

    Same formulas as :func:`_words_kernel`, written for throughput: only sums, in place.
    """
    sa, sb = np.sin(alpha), np.sin(beta)
    ca, cb = np.cos(alpha), np.cos(beta)
    cab = ca * cb
    cab += sa * sb
    d2 = d * d
    base = 2.0 * cab
    base -= d2
    # base = 2 cab - d^2; the CSC discriminants are  +-(2 - base) + 2 d (...)
    dsa = d * sa
    dsb = d * sb
    best = np.empty((6, d.shape[0]))

    # LSL and RSR share 2 + d^2 - 2 cab
    common = 2.0 - base
    diff = dsa - dsb  # d (sa - sb)
    for k, sign in ((0, 1.0), (1, -1.0)):
        p_sq = common + (2.0 * sign) * diff
        if sign > 0:
            tmp = np.arctan2(cb - ca, d + (sa - sb))
            t = _mod2pi(tmp - alpha)
            q = _mod2pi(beta - tmp)
        else:
            tmp = np.arctan2(ca - cb, d - (sa - sb))
            t = _mod2pi(alpha - tmp)
            q = _mod2pi(tmp - beta)
        total = np.sqrt(np.maximum(p_sq, 0.0))
        total += t
        total += q
        total[p_sq < -1e-12] = np.inf
        best[k] = total

    # LSR and RSL share -2 + d^2 + 2 cab
    common = base + 2.0 * d2 - 2.0  # = 2 cab + d^2 - 2
    ssum = dsa + dsb  # d (sa + sb)
    for k, sign in ((2, 1.0), (3, -1.0)):
        p_sq = common + (2.0 * sign) * ssum
        p = np.sqrt(np.maximum(p_sq, 0.0))
        if sign > 0:
            tmp = np.arctan2(-ca - cb, d + (sa + sb)) + np.arctan2(2.0, p)
            t = _mod2pi(tmp - alpha)
            q = _mod2pi(tmp - beta)
        else:
            tmp = np.arctan2(ca + cb, d - (sa + sb)) - np.arctan2(2.0, p)
            t = _mod2pi(alpha - tmp)
            q = _mod2pi(beta - tmp)
        p += t
        p += q
        p[p_sq < -1e-12] = np.inf
        best[k] = p

    # RLR and LRL
    for k, sign in ((4, 1.0), (5, -1.0)):
        c = (6.0 + base + (2.0 * sign) * diff) * 0.125
        bad = np.abs(c) > 1.0 + 1e-12
        np.clip(c, -1.0, 1.0, out=c)
        p = _TWO_PI - np.arccos(c)
        if sign > 0:
            phi = np.arctan2(ca - cb, d - (sa - sb))
            t = _mod2pi(alpha - phi + 0.5 * p)
            q = _mod2pi(alpha - beta - t + p)
        else:
            phi = np.arctan2(ca - cb, d + (sa - sb))
            t = _mod2pi(-alpha - phi + 0.5 * p)
            q = _mod2pi(beta - alpha - t + p)
        p += t
        p += q
        p[bad] = np.inf
        best[k] = p

    word = np.argmin(best, axis=0)
    length = np.take_along_axis(best, word[None, :], axis=0)[0]
    return length, word


def _jit_kernel() -> Any:
    """The compiled kernel (imported on first use: numba is slow to import)."""
    from covis.planning._dubins_jit import lengths_kernel

    return lengths_kernel


def dubins_lengths(q0: np.ndarray, q1: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Shortest Dubins path lengths (metres) and word indices into :data:`WORDS`.

    ``q0`` and ``q1`` are ``(n, 3)`` or ``(3,)`` configurations (broadcast against each
    other); returns ``(lengths (n,), word_index (n,))``. Compiled kernel (numba, one
    thread): the four CSC words of every pair and the two CCC words where one is feasible,
    SIMD-vectorized, with inline polynomial sin/cos/atan2 (within 4e-16 of libm for
    headings up to 1e5 rad); same formulas as :func:`dubins_lengths_numpy`.
    """
    rho = _check_rho(rho)
    a = np.ascontiguousarray(_as_configs(q0, "q0"))
    b = np.ascontiguousarray(_as_configs(q1, "q1"))
    if a.shape[0] != b.shape[0] and 1 not in (a.shape[0], b.shape[0]):
        raise PlanningError(f"q0 and q1 do not broadcast: {a.shape} and {b.shape}")
    n = max(a.shape[0], b.shape[0]) if min(a.shape[0], b.shape[0]) else 0
    lengths = np.empty(n)
    words = np.empty(n, dtype=np.int64)
    _jit_kernel()(a, b, rho, lengths, words)
    return lengths, words


def dubins_lengths_numpy(q0: np.ndarray, q1: np.ndarray, rho: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`dubins_lengths` in vectorized numpy (all six words of every pair, chunked)."""
    rho = _check_rho(rho)
    a = _as_configs(q0, "q0")
    b = _as_configs(q1, "q1")
    a, b = np.broadcast_arrays(a, b)
    n = a.shape[0]
    lengths = np.empty(n)
    words = np.empty(n, dtype=np.int64)
    for lo in range(0, n, _CHUNK):
        hi = min(n, lo + _CHUNK)
        d, alpha, beta = _normalize(a[lo:hi], b[lo:hi], rho)
        length, word = _lengths_kernel(d, alpha, beta)
        lengths[lo:hi] = length * rho
        words[lo:hi] = word
    return lengths, words


def dubins_segments(q0: np.ndarray, q1: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment lengths (metres, ``(n, 3)``) and word index ``(n,)`` of the shortest paths."""
    rho = _check_rho(rho)
    a, b = np.broadcast_arrays(_as_configs(q0, "q0"), _as_configs(q1, "q1"))
    d, alpha, beta = _normalize(a, b, rho)
    segs = _words_kernel(d, alpha, beta)
    totals = segs.sum(axis=2)
    word = np.argmin(totals, axis=0)
    chosen = segs[word, np.arange(a.shape[0])]
    return chosen * rho, word


@dataclass(frozen=True)
class DubinsPath:
    """One shortest Dubins path: its word and the lengths (metres) of its three segments."""

    q0: np.ndarray
    q1: np.ndarray
    rho: float
    word: str
    segment_lengths: np.ndarray
    length: float

    def config_at(self, s_m: np.ndarray) -> np.ndarray:
        """Configurations ``(m, 3)`` at arc lengths ``s_m`` (clipped to ``[0, length]``)."""
        s = np.clip(np.atleast_1d(np.asarray(s_m, dtype=np.float64)), 0.0, self.length)
        out = np.empty((s.shape[0], 3))
        x, y, th = (float(v) for v in self.q0)
        seg_start = 0.0
        for k, (kind, seg_len) in enumerate(zip(self.word, self.segment_lengths, strict=True)):
            seg_len = float(seg_len)
            last = k == 2
            mask = (s >= seg_start) & ((s <= seg_start + seg_len) if last else (s < seg_start + seg_len))
            u = s[mask] - seg_start
            out[mask] = _advance(x, y, th, kind, u, self.rho)
            x, y, th = (float(v) for v in _advance(x, y, th, kind, np.array([seg_len]), self.rho)[0])
            seg_start += seg_len
        return out

    def sample(self, step_m: float) -> np.ndarray:
        """Configurations every ``step_m`` of arc length, both ends included: ``(m, 3)``.

        The last configuration is exactly ``q1`` (heading wrapped to ``[0, 2*pi)``);
        consecutive samples are ``step_m`` apart along the path, except the last gap.
        """
        step = float(step_m)
        if not math.isfinite(step) or step <= 0.0:
            raise PlanningError(f"sampling step must be a positive finite number, got {step_m!r}")
        s = np.arange(0.0, self.length, step)
        if s.size == 0 or self.length - s[-1] > 1e-12 * max(1.0, self.length):
            s = np.append(s, self.length)
        else:
            s[-1] = self.length
        out = self.config_at(s)
        out[0] = self.q0
        out[-1, :2] = self.q1[:2]
        out[-1, 2] = self.q1[2]
        out[:, 2] = np.mod(out[:, 2], _TWO_PI)
        return out


def _advance(x: float, y: float, th: float, kind: str, u: np.ndarray, rho: float) -> np.ndarray:
    """Configurations after moving arc length ``u`` along one segment type from (x, y, th)."""
    out = np.empty((u.shape[0], 3))
    if kind == "S":
        out[:, 0] = x + u * math.cos(th)
        out[:, 1] = y + u * math.sin(th)
        out[:, 2] = th
        return out
    sign = 1.0 if kind == "L" else -1.0
    phi = th + sign * u / rho
    # centre of the turning circle is rho to the left (L) or right (R) of the heading
    cx = x - sign * rho * math.sin(th)
    cy = y + sign * rho * math.cos(th)
    out[:, 0] = cx + sign * rho * np.sin(phi)
    out[:, 1] = cy - sign * rho * np.cos(phi)
    out[:, 2] = phi
    return out


def dubins_path(q0: np.ndarray, q1: np.ndarray, rho: float) -> DubinsPath:
    """The shortest Dubins path from ``q0`` to ``q1`` (each ``(3,)``) for turning radius rho."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    if a.shape != (3,) or b.shape != (3,):
        raise PlanningError(f"q0 and q1 must have shape (3,), got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise PlanningError("configurations must be finite")
    segs, word = dubins_segments(a, b, rho)
    seg = segs[0].copy()
    return DubinsPath(
        q0=a.copy(),
        q1=b.copy(),
        rho=float(rho),
        word=WORDS[int(word[0])],
        segment_lengths=seg,
        length=float(seg.sum()),
    )


# turn direction of each segment of each word: +1 left, -1 right, 0 straight
_TURNS = np.array([[1, 0, 1], [-1, 0, -1], [1, 0, -1], [-1, 0, 1], [-1, 1, -1], [1, -1, 1]],
                  dtype=np.float64)


def dubins_sample_many(q0: np.ndarray, q1: np.ndarray, rho: float,
                       n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Configurations at ``n_samples`` evenly spaced arc lengths along many shortest paths.

    Returns ``(configs (n, n_samples, 3), s_m (n, n_samples))``; the first and last samples
    of each path are its end configurations (headings not wrapped).
    """
    if n_samples < 2:
        raise PlanningError(f"n_samples must be at least 2, got {n_samples}")
    segs, words = dubins_segments(q0, q1, rho)
    a = np.broadcast_arrays(_as_configs(q0, "q0"), _as_configs(q1, "q1"))[0]
    turns = _TURNS[words]  # (n, 3)
    total = segs.sum(axis=1)
    s = total[:, None] * np.linspace(0.0, 1.0, n_samples)[None, :]
    out = np.empty((a.shape[0], n_samples, 3))
    x, y, th = a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy()
    seg_start = np.zeros(a.shape[0])
    for k in range(3):
        seg_len = segs[:, k]
        u = np.clip(s - seg_start[:, None], 0.0, seg_len[:, None])
        sel = s >= seg_start[:, None] if k == 0 else s > seg_start[:, None]
        cfg = _advance_many(x, y, th, turns[:, k], u, rho)
        out[sel] = cfg[sel]
        end = _advance_many(x, y, th, turns[:, k], seg_len[:, None], rho)[:, 0]
        x, y, th = end[:, 0], end[:, 1], end[:, 2]
        seg_start = seg_start + seg_len
    return out, s


def _advance_many(x: np.ndarray, y: np.ndarray, th: np.ndarray, turn: np.ndarray,
                  u: np.ndarray, rho: float) -> np.ndarray:
    """Configurations ``(n, k, 3)`` after arc length ``u (n, k)`` on one segment per path."""
    sg = turn[:, None]
    xs, ys, ts = x[:, None], y[:, None], th[:, None]
    phi = ts + sg * u / rho
    cx = xs - sg * rho * np.sin(ts)
    cy = ys + sg * rho * np.cos(ts)
    out = np.empty((*u.shape, 3))
    straight = sg == 0.0
    out[..., 0] = np.where(straight, xs + u * np.cos(ts), cx + sg * rho * np.sin(phi))
    out[..., 1] = np.where(straight, ys + u * np.sin(ts), cy - sg * rho * np.cos(phi))
    out[..., 2] = phi
    return out
