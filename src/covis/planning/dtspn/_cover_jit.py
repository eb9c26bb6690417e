"""Compiled (numba) kernel: shortest Dubins paths that pass through given disks.

For each configuration pair ``(a, b)`` the shortest Dubins path (all six words, the
closed forms of ``covis.planning.dubins`` after Shkel & Lumelsky, ties to the first
word of ``covis.planning.dubins.WORDS``) and whether its straight middle segment
crosses the boundary circle of every disk listed for that pair: the segment comes
within the radius of the centre (nearest point by projection) and one of its ends
lies outside the disk. Only the straight segment counts: a visit put on the circle
there splits the path into two shortest paths of the same total length, robustly
(a point on one of the arcs would share that arc's turning circle with the end of
the path, where the closed forms are ill-conditioned: a rounding error of the point
can turn the zero-length straight piece into a full loop). Imported lazily, compiled
on first use and cached.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi
_SNAP = 1e-10
# turn of each segment of each word (+1 left, -1 right, 0 straight), order of WORDS
_TURNS = np.array([[1, 0, 1], [-1, 0, -1], [1, 0, -1], [-1, 0, 1], [-1, 1, -1], [1, -1, 1]],
                  dtype=np.float64)


@njit(cache=True)
def _mod2pi(x: float) -> float:
    y = x - _TWO_PI * math.floor((x + _SNAP) / _TWO_PI)
    return max(y, 0.0)


@njit(cache=True)
def _shortest_word(d: float, alpha: float, beta: float) -> tuple[int, float, float, float]:
    """Index and normalized segment lengths (t, p, q) of the shortest word."""
    sa, sb = math.sin(alpha), math.sin(beta)
    ca, cb = math.cos(alpha), math.cos(beta)
    cab = ca * cb + sa * sb
    d2 = d * d
    best, bw, bt, bp, bq = math.inf, -1, 0.0, 0.0, 0.0
    # LSL
    p_sq = 2.0 + d2 - 2.0 * cab + 2.0 * d * (sa - sb)
    if p_sq >= -1e-12:
        tmp = math.atan2(cb - ca, d + sa - sb)
        t, p, q = _mod2pi(tmp - alpha), math.sqrt(max(p_sq, 0.0)), _mod2pi(beta - tmp)
        if t + p + q < best:
            best, bw, bt, bp, bq = t + p + q, 0, t, p, q
    # RSR
    p_sq = 2.0 + d2 - 2.0 * cab + 2.0 * d * (sb - sa)
    if p_sq >= -1e-12:
        tmp = math.atan2(ca - cb, d - sa + sb)
        t, p, q = _mod2pi(alpha - tmp), math.sqrt(max(p_sq, 0.0)), _mod2pi(tmp - beta)
        if t + p + q < best:
            best, bw, bt, bp, bq = t + p + q, 1, t, p, q
    # LSR
    p_sq = -2.0 + d2 + 2.0 * cab + 2.0 * d * (sa + sb)
    if p_sq >= -1e-12:
        p = math.sqrt(max(p_sq, 0.0))
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        t, q = _mod2pi(tmp - alpha), _mod2pi(tmp - beta)
        if t + p + q < best:
            best, bw, bt, bp, bq = t + p + q, 2, t, p, q
    # RSL
    p_sq = -2.0 + d2 + 2.0 * cab - 2.0 * d * (sa + sb)
    if p_sq >= -1e-12:
        p = math.sqrt(max(p_sq, 0.0))
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        t, q = _mod2pi(alpha - tmp), _mod2pi(beta - tmp)
        if t + p + q < best:
            best, bw, bt, bp, bq = t + p + q, 3, t, p, q
    # RLR
    c = (6.0 - d2 + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
    if abs(c) <= 1.0 + 1e-12:
        phi = math.atan2(ca - cb, d - sa + sb)
        p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
        t = _mod2pi(alpha - phi + 0.5 * p)
        q = _mod2pi(alpha - beta - t + p)
        if t + p + q < best:
            best, bw, bt, bp, bq = t + p + q, 4, t, p, q
    # LRL
    c = (6.0 - d2 + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
    if abs(c) <= 1.0 + 1e-12:
        phi = math.atan2(ca - cb, d + sa - sb)
        p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
        t = _mod2pi(-alpha - phi + 0.5 * p)
        q = _mod2pi(beta - alpha - t + p)
        if t + p + q < best:
            best, bw, bt, bp, bq = t + p + q, 5, t, p, q
    return bw, bt, bp, bq


@njit(cache=True)
def _segment_distance(x: float, y: float, th: float, turn: float, u: float, rho: float,
                      px: float, py: float) -> tuple[float, float, float, float]:
    """Distance from (px, py) to one segment of length ``u`` from (x, y, th); and the
    configuration at the segment's end."""
    if turn == 0.0:
        c, s = math.cos(th), math.sin(th)
        t = min(max((px - x) * c + (py - y) * s, 0.0), u)
        dist = math.hypot(px - (x + t * c), py - (y + t * s))
        return dist, x + u * c, y + u * s, th
    ox = x - turn * rho * math.sin(th)
    oy = y + turn * rho * math.cos(th)
    psi0 = math.atan2(y - oy, x - ox)
    sweep = u / rho
    psi1 = psi0 + turn * sweep
    ex, ey = ox + rho * math.cos(psi1), oy + rho * math.sin(psi1)
    rel = _mod2pi(turn * (math.atan2(py - oy, px - ox) - psi0))
    if rel <= sweep:
        dist = abs(math.hypot(px - ox, py - oy) - rho)
    else:
        dist = min(math.hypot(px - x, py - y), math.hypot(px - ex, py - ey))
    return dist, ex, ey, th + turn * sweep


@njit(cache=True)
def _straight(ax: float, ay: float, ath: float, bx: float, by: float, bth: float,
              rho: float) -> tuple[bool, float, float, float, float, float]:
    """The straight middle segment of the shortest path from a to b: (exists, arc length
    before it, start x, start y, heading, length); no segment for a CCC word."""
    w, t, p, _ = _word_of(ax, ay, ath, bx, by, bth, rho)
    if w >= 4 or p <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    _, x0, y0, h0 = _segment_distance(ax, ay, ath, _TURNS[w, 0], t * rho, rho, ax, ay)
    return True, t * rho, x0, y0, h0, p * rho


@njit(cache=True)
def _word_of(ax: float, ay: float, ath: float, bx: float, by: float, bth: float,
             rho: float) -> tuple[int, float, float, float]:
    """Shortest word from a to b and its segment lengths (t, p, q) in units of rho."""
    dx, dy = bx - ax, by - ay
    th = math.atan2(dy, dx)
    return _shortest_word(math.hypot(dx, dy) / rho, _mod2pi(ath - th), _mod2pi(bth - th))


@njit(cache=True)
def covers_word(ax: float, ay: float, ath: float, bx: float, by: float, word: int, t: float,
                p: float, rho: float, length: float, disks: np.ndarray, centers: np.ndarray,
                radii: np.ndarray) -> bool:
    """:func:`covers` for a path whose shortest word and first two segment lengths
    (units of rho) are known."""
    if not ends_allow(ax, ay, bx, by, length, disks, centers, radii):
        return False
    if word >= 4 or p <= 0.0:
        return False  # no straight middle segment
    _, x0, y0, h0 = _segment_distance(ax, ay, ath, _TURNS[word, 0], t * rho, rho, ax, ay)
    seg = p * rho
    return segment_crosses(x0, y0, math.cos(h0), math.sin(h0), seg, disks, centers, radii)


@njit(cache=True)
def ends_allow(ax: float, ay: float, bx: float, by: float, length: float, disks: np.ndarray,
               centers: np.ndarray, radii: np.ndarray) -> bool:
    """Necessary condition for a path of ``length`` from a to b to cross the boundary
    circle of every disk in ``disks`` (negative entries ignored): the disk lies within
    the ellipse the path can reach, and not both ends are inside it."""
    for k in range(disks.shape[0]):
        j = disks[k]
        if j < 0:
            continue
        cx, cy, r = centers[j, 0], centers[j, 1], radii[j]
        da = math.hypot(cx - ax, cy - ay)
        db = math.hypot(cx - bx, cy - by)
        if da + db > length + 2.0 * r or (da <= r and db <= r):
            return False
    return True


@njit(cache=True)
def segment_crosses(x0: float, y0: float, ux: float, uy: float, seg: float, disks: np.ndarray,
                    centers: np.ndarray, radii: np.ndarray) -> bool:
    """Whether the segment from (x0, y0) along the unit vector (ux, uy), ``seg`` long,
    comes within the radius of every disk's centre with one of its ends outside the
    disk (negative entries of ``disks`` ignored)."""
    for k in range(disks.shape[0]):
        j = disks[k]
        if j < 0:
            continue
        cx, cy, r = centers[j, 0], centers[j, 1], radii[j]
        u = min(max((cx - x0) * ux + (cy - y0) * uy, 0.0), seg)
        near = math.hypot(cx - (x0 + u * ux), cy - (y0 + u * uy))
        d0 = math.hypot(cx - x0, cy - y0)
        d1 = math.hypot(cx - (x0 + seg * ux), cy - (y0 + seg * uy))
        if near > r or (d0 <= r and d1 <= r):
            return False
    return True


@njit(cache=True)
def covers(ax: float, ay: float, ath: float, bx: float, by: float, bth: float, rho: float,
           length: float, disks: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> bool:
    """Whether the shortest Dubins path from a to b (``length`` metres) crosses the
    boundary of every disk ``disks`` (indices into ``centers`` / ``radii``, ``-1``: none)
    on its straight middle segment."""
    w, t, p, _ = _word_of(ax, ay, ath, bx, by, bth, rho)
    return covers_word(ax, ay, ath, bx, by, w, t, p, rho, length, disks, centers, radii)


@njit(cache=True)
def crossing(ax: float, ay: float, ath: float, bx: float, by: float, bth: float, rho: float,
             cx: float, cy: float, r: float) -> tuple[bool, float, float, float, float]:
    """Where the straight middle segment of the shortest path from a to b meets the
    circle (centre (cx, cy), radius r): (found, arc length from a, x, y, heading); the
    entry if the segment starts outside the circle, else the exit."""
    has, s0, x0, y0, th, seg = _straight(ax, ay, ath, bx, by, bth, rho)
    if not has:
        return False, 0.0, 0.0, 0.0, 0.0
    c, s = math.cos(th), math.sin(th)
    fx, fy = x0 - cx, y0 - cy
    half_b = fx * c + fy * s
    disc = half_b * half_b - (fx * fx + fy * fy - r * r)
    if disc < 0.0:
        return False, 0.0, 0.0, 0.0, 0.0
    root = math.sqrt(disc)
    u = -half_b - root if fx * fx + fy * fy > r * r else -half_b + root
    if not 0.0 <= u <= seg:
        return False, 0.0, 0.0, 0.0, 0.0
    return True, s0 + u, x0 + u * c, y0 + u * s, th


@njit(cache=True)
def cover_ok(a: np.ndarray, b: np.ndarray, rho: float, lengths: np.ndarray, disks: np.ndarray,
             centers: np.ndarray, radii: np.ndarray, ok: np.ndarray) -> None:
    """Whether the shortest Dubins path of each pair crosses all of its disks.

    ``a``, ``b``: ``(N, 3)``; ``lengths (N,)`` their shortest Dubins lengths (metres,
    from ``dubins_lengths``: a cheap first test, every point of the path is within
    ``length`` of the sum of its distances to both ends); ``disks``: ``(N, S)``
    indices into ``centers`` / ``radii`` (``-1``: none). Fills ``ok (N,)``.
    """
    for i in range(a.shape[0]):
        ok[i] = covers(a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2], rho, lengths[i],
                       disks[i], centers, radii)


@njit(cache=True)
def _piece_crossing(x: float, y: float, th: float, turn: float, u: float, rho: float,
                    cx: float, cy: float, r: float) -> float:
    """Arc length along one segment (from (x, y, th), ``turn``, ``u`` metres long) of its
    first transversal crossing of the circle (centre (cx, cy), radius r); inf if none
    (a tangent contact is not a crossing)."""
    if u <= 0.0:
        return math.inf
    if turn == 0.0:
        c, s = math.cos(th), math.sin(th)
        fx, fy = x - cx, y - cy
        half_b = fx * c + fy * s
        disc = half_b * half_b - (fx * fx + fy * fy - r * r)
        if disc <= 0.0:
            return math.inf
        root = math.sqrt(disc)
        for t in (-half_b - root, -half_b + root):
            if 0.0 <= t <= u:
                return t
        return math.inf
    ox = x - turn * rho * math.sin(th)
    oy = y + turn * rho * math.cos(th)
    dx, dy = cx - ox, cy - oy
    d = math.hypot(dx, dy)
    if d >= rho + r or d <= abs(rho - r):
        return math.inf
    # the two intersections of the turning circle with the disk's circle, at angles
    # base +- ang seen from the turning centre
    cos_ang = (rho * rho - r * r + d * d) / (2.0 * d * rho)
    ang = math.acos(min(1.0, max(-1.0, cos_ang)))
    base = math.atan2(dy, dx)
    psi0 = math.atan2(y - oy, x - ox)
    best = math.inf
    for psi in (base - ang, base + ang):
        s_arc = _mod2pi(turn * (psi - psi0)) * rho
        if s_arc <= u and s_arc < best:
            best = s_arc
    return best


@njit(cache=True)
def _advance(x: float, y: float, th: float, turn: float, u: float,
             rho: float) -> tuple[float, float, float]:
    """The configuration ``u`` metres along a segment from (x, y, th)."""
    if turn == 0.0:
        return x + u * math.cos(th), y + u * math.sin(th), th
    ox = x - turn * rho * math.sin(th)
    oy = y + turn * rho * math.cos(th)
    psi = math.atan2(y - oy, x - ox) + turn * u / rho
    return ox + rho * math.cos(psi), oy + rho * math.sin(psi), th + turn * u / rho


@njit(cache=True)
def first_crossings(a: np.ndarray, b: np.ndarray, rho: float, pair_leg: np.ndarray,
                    pair_disk: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                    out: np.ndarray) -> None:
    """Where the shortest Dubins path of leg ``pair_leg[k]`` (from ``a`` to ``b`` rows)
    first crosses the boundary circle of disk ``pair_disk[k]``, exactly (every segment,
    arcs and straight, in closed form): ``out[k] = (arc length from a, x, y, heading)``,
    arc length inf if the path does not cross it (``out (P, 4)``)."""
    last = -1
    w = 0
    seg = np.zeros(3)
    for k in range(pair_leg.shape[0]):
        leg = pair_leg[k]
        if leg != last:
            w, t, p, q = _word_of(a[leg, 0], a[leg, 1], a[leg, 2], b[leg, 0], b[leg, 1],
                                  b[leg, 2], rho)
            seg[0], seg[1], seg[2] = t * rho, p * rho, q * rho
            last = leg
        j = pair_disk[k]
        cx, cy, r = centers[j, 0], centers[j, 1], radii[j]
        x, y, th = a[leg, 0], a[leg, 1], a[leg, 2]
        s0 = 0.0
        out[k, 0] = math.inf
        for piece in range(3):
            turn = _TURNS[w, piece]
            sc = _piece_crossing(x, y, th, turn, seg[piece], rho, cx, cy, r)
            if sc < math.inf:
                px, py, pth = _advance(x, y, th, turn, sc, rho)
                out[k, 0], out[k, 1], out[k, 2], out[k, 3] = s0 + sc, px, py, pth
                break
            x, y, th = _advance(x, y, th, turn, seg[piece], rho)
            s0 += seg[piece]
