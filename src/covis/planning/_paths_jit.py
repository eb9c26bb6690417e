"""Compiled (numba) loops of the path preparation: the slope-limited altitude pass of
:func:`covis.planning.paths.altitude_profile`, the braking pass of
:func:`covis.planning.timing.admissible_speed`, the altitude table and tube bounds of
:class:`covis.planning.paths.Tube` and the bisection of
:func:`covis.planning.timing.turn_caps`.

Each is the same sequence of scalar operations as the Python loop it replaces (no
fastmath; ``min``/``max`` written as Python's): the altitude pass gives the same values
bit for bit, the braking pass the same to rounding (the compiler may fuse its
multiply-add); the tests compare both on random inputs. Imported lazily (numba is slow to import);
compiled on first use and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def slope_limited(inner_lo: np.ndarray, inner_hi: np.ndarray, z0: float, g: float) -> np.ndarray:
    """Envelopes of the inner tube whose bounds change by at most ``g`` per sample
    (forward then backward), and the profile from ``z0`` that keeps its altitude as
    long as the envelopes allow, moving at most ``g`` per sample."""
    n = inner_lo.shape[0]
    lo_env = inner_lo.copy()
    hi_env = inner_hi.copy()
    for i in range(1, n):
        a = lo_env[i - 1] - g
        if a > lo_env[i]:
            lo_env[i] = a
        b = hi_env[i - 1] + g
        if b < hi_env[i]:
            hi_env[i] = b
    for i in range(n - 2, -1, -1):
        a = lo_env[i + 1] - g
        if a > lo_env[i]:
            lo_env[i] = a
        b = hi_env[i + 1] + g
        if b < hi_env[i]:
            hi_env[i] = b
    z = np.empty(n)
    z[0] = z0
    cur = z0
    for i in range(1, n):
        up = cur
        if lo_env[i] > up:
            up = lo_env[i]
        c = cur - g
        if c > up:
            up = c
        # min(up, hi_env[i], cur + g) as Python evaluates it
        out = up
        if hi_env[i] < out:
            out = hi_env[i]
        c = cur + g
        if c < out:
            out = c
        cur = out
        z[i] = cur
    return z


@njit(cache=True)
def braking_pass(ds: np.ndarray, v: np.ndarray, decel_m_s2: float) -> None:
    """In place, from the end: ``v[i] = min(v[i], sqrt(v[i + 1]^2 + 2 b ds[i]))``."""
    for i in range(v.shape[0] - 2, -1, -1):
        lim = math.sqrt(v[i + 1] ** 2 + 2.0 * decel_m_s2 * ds[i])
        if v[i] > lim:
            v[i] = lim


@njit(cache=True, inline="always")
def _slab1(o: float, d: float, lo: float, hi: float) -> tuple[float, float]:
    """``covis.planning.visibility._slab`` on one axis."""
    if d == 0.0:
        if o >= lo and o <= hi:
            return -math.inf, math.inf
        return math.inf, -math.inf
    t1 = (lo - o) / d
    t2 = (hi - o) / d
    return (t2 if t2 < t1 else t1), (t2 if t2 > t1 else t1)


@njit(cache=True)
def _in_fov(zk: float, oz: float, horiz: float, half_fov: float) -> bool:
    return abs(math.atan2(zk - oz, horiz)) <= half_fov


@njit(cache=True)
def _fov_range(z: np.ndarray, oz: float, horiz: float, half_fov: float) -> tuple[int, int]:
    """The altitudes ``k0 <= k < k1`` inside the vertical FoV, for ascending ``z``: the
    elevation grows with the altitude, so they are one run, bounded by bisection with
    the test of the reference (``abs(atan2(z - o_z, horiz)) <= half_fov``)."""
    nz = z.shape[0]
    # the first altitude at or above the lower FoV edge (below it the elevation is too low)
    lo, hi = 0, nz
    while lo < hi:
        mid = (lo + hi) // 2
        if z[mid] - oz >= 0.0 or _in_fov(z[mid], oz, horiz, half_fov):
            hi = mid
        else:
            lo = mid + 1
    k0 = lo
    # the first altitude above the upper edge
    lo, hi = k0, nz
    while lo < hi:
        mid = (lo + hi) // 2
        if z[mid] - oz <= 0.0 or _in_fov(z[mid], oz, horiz, half_fov):
            lo = mid + 1
        else:
            hi = mid
    return k0, lo


@njit(cache=True)
def _column(o: np.ndarray, px: float, py: float, z: np.ndarray, ascending: bool,
            clo: np.ndarray, chi: np.ndarray, llo: np.ndarray, lhi: np.ndarray,
            half_fov: float, has_fov: bool, los: bool, in_fp: np.ndarray, cross: np.ndarray,
            ta: np.ndarray, tb: np.ndarray, out: np.ndarray) -> None:
    """The admissible altitudes ``out`` (nz,) of the point (px, py): the xy footprints and
    the xy slabs of the sight lines once (into the scratch arrays ``in_fp``, ``cross``,
    ``ta``, ``tb``, one entry per box), the run of altitudes inside the vertical FoV
    (``_fov_range``, for an ``ascending`` grid; else each altitude tested), then per
    altitude of it the z tests (the same comparisons as the vectorized reference)."""
    m = clo.shape[0]
    nz = z.shape[0]
    for b in range(m):
        in_fp[b] = px >= clo[b, 0] and py >= clo[b, 1] and px <= chi[b, 0] and py <= chi[b, 1]
    dx = px - o[0]
    dy = py - o[1]
    horiz = math.hypot(dx, dy)
    if los:
        for b in range(m):
            xa, xb = _slab1(o[0], dx, llo[b, 0], lhi[b, 0])
            ya, yb = _slab1(o[1], dy, llo[b, 1], lhi[b, 1])
            a = xa if xa > ya else ya
            ta[b] = a if a > 0.0 else 0.0
            c = xb if xb < yb else yb
            tb[b] = c if c < 1.0 else 1.0
            cross[b] = ta[b] <= tb[b]
    k0, k1 = 0, nz
    fov_each = los and has_fov
    if fov_each and ascending:
        k0, k1 = _fov_range(z, o[2], horiz, half_fov)
        fov_each = False
    for k in range(nz):
        out[k] = False
    for k in range(k0, k1):
        zk = z[k]
        ok = True
        for b in range(m):
            if in_fp[b] and zk >= clo[b, 2] and zk <= chi[b, 2]:
                ok = False
                break
        if ok and los:
            if fov_each and not _in_fov(zk, o[2], horiz, half_fov):
                ok = False
            else:
                dz = zk - o[2]
                for b in range(m):
                    if cross[b]:
                        za = o[2] + ta[b] * dz
                        zb = o[2] + tb[b] * dz
                        zmin = zb if zb < za else za
                        zmax = zb if zb > za else za
                        if zmax >= llo[b, 2] and zmin <= lhi[b, 2]:
                            ok = False
                            break
        out[k] = ok


@njit(cache=True)
def _ascending(z: np.ndarray) -> bool:
    for k in range(1, z.shape[0]):
        if not z[k] > z[k - 1]:
            return False
    return True


@njit(cache=True)
def altitude_table_kernel(o: np.ndarray, xy: np.ndarray, z: np.ndarray, clo: np.ndarray,
                          chi: np.ndarray, llo: np.ndarray, lhi: np.ndarray, half_fov: float,
                          has_fov: bool, los: bool, out: np.ndarray) -> None:
    """:func:`covis.planning.visibility.altitude_table` into ``out`` (n, nz), the boxes
    given grown by the clearance (``clo``/``chi``) and by the LoS margin (``llo``/``lhi``)."""
    m = clo.shape[0]
    in_fp = np.empty(m, dtype=np.bool_)
    cross = np.empty(m, dtype=np.bool_)
    ta = np.empty(m)
    tb = np.empty(m)
    ascending = _ascending(z)
    for i in range(xy.shape[0]):
        _column(o, xy[i, 0], xy[i, 1], z, ascending, clo, chi, llo, lhi, half_fov, has_fov,
                los, in_fp, cross, ta, tb, out[i])


@njit(cache=True)
def altitude_bounds_kernel(o: np.ndarray, xy: np.ndarray, z: np.ndarray, clo: np.ndarray,
                           chi: np.ndarray, llo: np.ndarray, lhi: np.ndarray, half_fov: float,
                           has_fov: bool, los: bool, keep_xy: np.ndarray, keep_r: np.ndarray,
                           min_cells: int, lo: np.ndarray, hi: np.ndarray) -> None:
    """:meth:`covis.planning.paths.Tube.bounds` into ``lo``/``hi`` (n,): per point its
    column of :func:`altitude_table_kernel`, none admissible within ``keep_r`` of a
    keep-out centre ``keep_xy``, then the first of the longest runs of admissible
    altitudes (``covis.planning.visibility.largest_run``), NaN where it is shorter than
    ``min_cells``."""
    m = clo.shape[0]
    nz = z.shape[0]
    in_fp = np.empty(m, dtype=np.bool_)
    cross = np.empty(m, dtype=np.bool_)
    ta = np.empty(m)
    tb = np.empty(m)
    col = np.empty(nz, dtype=np.bool_)
    ascending = _ascending(z)
    for i in range(xy.shape[0]):
        px = xy[i, 0]
        py = xy[i, 1]
        lo[i] = math.nan
        hi[i] = math.nan
        kept_out = False
        for c in range(keep_xy.shape[0]):
            if math.hypot(px - keep_xy[c, 0], py - keep_xy[c, 1]) < keep_r[c]:
                kept_out = True
                break
        if kept_out:
            continue
        _column(o, px, py, z, ascending, clo, chi, llo, lhi, half_fov, has_fov, los, in_fp,
                cross, ta, tb, col)
        best_first = -1
        best_len = 0
        k = 0
        while k < nz:
            if col[k]:
                first = k
                while k < nz and col[k]:
                    k += 1
                if k - first > best_len:
                    best_first = first
                    best_len = k - first
            else:
                k += 1
        if best_first >= 0 and best_len >= min_cells:
            lo[i] = z[best_first]
            hi[i] = z[best_first + best_len - 1]


@njit(cache=True)
def _at(s: np.ndarray, xyz: np.ndarray, t0: np.ndarray, t1: np.ndarray, q: float, near: int,
        out: np.ndarray) -> None:
    """The point at arc length ``q`` of the polyline (``np.interp``'s formula per axis),
    continued straight beyond both ends along ``t0``/``t1``; its segment is searched from
    sample ``near`` (the stencil reaches a few samples)."""
    n = s.shape[0]
    if q < s[0]:
        for k in range(3):
            out[k] = xyz[0, k] + (q - s[0]) * t0[k]
        return
    if q > s[n - 1]:
        for k in range(3):
            out[k] = xyz[n - 1, k] + (q - s[n - 1]) * t1[k]
        return
    j = near  # the last sample with s[j] <= q (np.searchsorted(s, q, "right") - 1)
    while j + 1 < n and s[j + 1] <= q:
        j += 1
    while j > 0 and s[j] > q:
        j -= 1
    if j >= n - 1 or s[j] == q:
        for k in range(3):
            out[k] = xyz[j, k]
        return
    for k in range(3):
        slope = (xyz[j + 1, k] - xyz[j, k]) / (s[j + 1] - s[j])
        out[k] = slope * (q - s[j]) + xyz[j, k]


@njit(cache=True)
def _second_difference(s: np.ndarray, xyz: np.ndarray, t0: np.ndarray, t1: np.ndarray,
                       q: float, near: int, p: np.ndarray, h: float, a: np.ndarray,
                       b: np.ndarray) -> float:
    """``|P(q + h) - 2 p + P(q - h)|`` (``q`` near sample ``near``)."""
    _at(s, xyz, t0, t1, q + h, near, a)
    _at(s, xyz, t0, t1, q - h, near, b)
    e0 = a[0] - 2.0 * p[0] + b[0]
    e1 = a[1] - 2.0 * p[1] + b[1]
    e2 = a[2] - 2.0 * p[2] + b[2]
    return math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)


@njit(cache=True)
def turn_caps_kernel(xyz: np.ndarray, s: np.ndarray, t0: np.ndarray, t1: np.ndarray,
                     sel: np.ndarray, levels: np.ndarray, dt_s: float, a_lat_m_s2: float,
                     cap: np.ndarray) -> None:
    """The bisection of :func:`covis.planning.timing.turn_caps` at the points ``sel``,
    one point at a time: ``cap[i]`` is the largest level (index 0 the floor) at which
    the second difference at the point and at both half-way points (to its neighbours)
    stays within ``a_lat dt^2``."""
    n = s.shape[0]
    n_levels = levels.shape[0]
    a = np.empty(3)
    b = np.empty(3)
    p_lo = np.empty(3)
    p_hi = np.empty(3)
    for i in sel:
        m_lo = s[0] if i == 0 else 0.5 * (s[i - 1] + s[i])
        m_hi = s[n - 1] if i == n - 1 else 0.5 * (s[i] + s[i + 1])
        _at(s, xyz, t0, t1, m_lo, i, p_lo)
        _at(s, xyz, t0, t1, m_hi, i, p_hi)
        lo = 0
        hi = n_levels
        while hi - lo > 1:
            mid = (lo + hi) // 2
            h = levels[mid] * dt_s
            fd_c = _second_difference(s, xyz, t0, t1, s[i], i, xyz[i], h, a, b)
            fd_l = _second_difference(s, xyz, t0, t1, m_lo, i, p_lo, h, a, b)
            fd_h = _second_difference(s, xyz, t0, t1, m_hi, i, p_hi, h, a, b)
            acc = max(fd_c, max(fd_l, fd_h)) / (dt_s * dt_s)
            if acc <= a_lat_m_s2:
                lo = mid
            else:
                hi = mid
        cap[i] = levels[lo]


@njit(cache=True)
def fixed_order_kernel(start_xy: np.ndarray, disks: np.ndarray, iterations: int) -> np.ndarray:
    """:func:`covis.planning.paths.fixed_order_configs`: each point moved, in turn, to the
    point of its disk (0.9 of the radius) nearest the segment between its neighbours
    (the start before the first; the last pulled toward the one before it), then the
    headings along the path; the same operations in the same order."""
    n = disks.shape[0]
    px = disks[:, 0].copy()
    py = disks[:, 1].copy()
    for _ in range(iterations):
        for i in range(n):
            ax = start_xy[0] if i == 0 else px[i - 1]
            ay = start_xy[1] if i == 0 else py[i - 1]
            if i + 1 < n:
                abx = px[i + 1] - ax
                aby = py[i + 1] - ay
                den = abx * abx + aby * aby
                t = 0.0
                if den != 0.0:
                    t = ((px[i] - ax) * abx + (py[i] - ay) * aby) / den
                    t = min(max(t, 0.0), 1.0)
                tx = ax + t * abx
                ty = ay + t * aby
            else:
                tx = ax
                ty = ay
            ox = tx - disks[i, 0]
            oy = ty - disks[i, 1]
            dn = math.hypot(ox, oy)
            r = 0.9 * disks[i, 2]
            if dn <= r:
                px[i] = disks[i, 0] + ox
                py[i] = disks[i, 1] + oy
            else:
                f = r / dn
                px[i] = disks[i, 0] + ox * f
                py[i] = disks[i, 1] + oy * f
    out = np.empty((n, 3))
    for i in range(n):
        ax = start_xy[0] if i == 0 else px[i - 1]
        ay = start_xy[1] if i == 0 else py[i - 1]
        if i + 1 < n:
            dx = px[i + 1] - ax
            dy = py[i + 1] - ay
        else:
            dx = px[i] - ax
            dy = py[i] - ay
        out[i, 0] = px[i]
        out[i, 1] = py[i]
        out[i, 2] = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-9 else 0.0
    return out


@njit(cache=True)
def _segment_free(free: np.ndarray, origin: np.ndarray, cell_m: float, px: float, py: float,
                  qx: float, qy: float) -> bool:
    """Whether every point every quarter cell from p to q (``np.linspace``'s fractions)
    falls on a free cell (``FreeGrid.free_at``: the nearest cell centre)."""
    nx, ny = free.shape
    dx = qx - px
    dy = qy - py
    n = max(math.ceil(math.sqrt(dx * dx + dy * dy) / (0.25 * cell_m)), 1)
    step = 1.0 / n
    for k in range(n + 1):
        t = 1.0 if k == n else k * step
        i = int(np.rint((px + t * dx - origin[0]) / cell_m))
        j = int(np.rint((py + t * dy - origin[1]) / cell_m))
        if i < 0 or i >= nx or j < 0 or j >= ny or not free[i, j]:
            return False
    return True


@njit(cache=True)
def pull_kernel(free: np.ndarray, origin: np.ndarray, cell_m: float, pts: np.ndarray) -> np.ndarray:
    """``FreeGrid._pull``: from each kept point, the farthest later point of the chain
    reachable in a straight free segment (the next one if none)."""
    n = pts.shape[0]
    keep = np.empty(n, dtype=np.int64)
    keep[0] = 0
    m = 1
    i = 0
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not _segment_free(free, origin, cell_m, pts[i, 0], pts[i, 1],
                                              pts[j, 0], pts[j, 1]):
            j -= 1
        keep[m] = j
        m += 1
        i = j
    return pts[keep[:m]].copy()
