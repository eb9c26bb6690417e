"""Compiled (numba) loops of the path preparation: the slope-limited altitude pass of
:func:`covis.planning.paths.altitude_profile` and the braking pass of
:func:`covis.planning.timing.admissible_speed`.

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
def altitude_table_kernel(o: np.ndarray, xy: np.ndarray, z: np.ndarray, clo: np.ndarray,
                          chi: np.ndarray, llo: np.ndarray, lhi: np.ndarray, half_fov: float,
                          has_fov: bool, los: bool, out: np.ndarray) -> None:
    """:func:`covis.planning.visibility.altitude_table` into ``out`` (n, nz), the boxes
    given grown by the clearance (``clo``/``chi``) and by the LoS margin (``llo``/``lhi``):
    per point the xy footprints and the xy slabs of the sight lines once, then per
    altitude the z tests (the same comparisons as the vectorized reference)."""
    n = xy.shape[0]
    nz = z.shape[0]
    m = clo.shape[0]
    in_fp = np.empty(m, dtype=np.bool_)
    cross = np.empty(m, dtype=np.bool_)
    ta = np.empty(m)
    tb = np.empty(m)
    for i in range(n):
        px = xy[i, 0]
        py = xy[i, 1]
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
        for k in range(nz):
            zk = z[k]
            ok = True
            for b in range(m):
                if in_fp[b] and zk >= clo[b, 2] and zk <= chi[b, 2]:
                    ok = False
                    break
            if ok and los:
                if has_fov and not abs(math.atan2(zk - o[2], horiz)) <= half_fov:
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
            out[i, k] = ok
