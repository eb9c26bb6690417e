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
