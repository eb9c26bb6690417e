"""Vectorized ray casting against the world: slab test over all boxes at once.

Conventions: a ray starting strictly inside a solid box (or below the ground, or
inside a sphere) hits at distance 0 (the sensor is buried). A ray that starts on a
box face and points away from the box does not hit it. Rays are processed in
chunks so memory stays bounded (about ``chunk * B * 3`` floats per temporary).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from covis.errors import SimulationError
from covis.sim.world import Sphere, World

__all__ = [
    "HIT_BOX",
    "HIT_GROUND",
    "HIT_NONE",
    "HIT_SPHERE",
    "RayHits",
    "raycast",
    "raycast_hits",
    "raycast_hits_numpy",
    "segment_blocked",
]

HIT_NONE = -1
HIT_GROUND = 0
HIT_BOX = 1
HIT_SPHERE = 2

_CHUNK = 16384
_TINY = 1e-12


@dataclass(frozen=True)
class RayHits:
    """Per-ray result: distance (inf = nothing within range), what was hit and which one.

    ``kind`` is one of HIT_NONE, HIT_GROUND, HIT_BOX, HIT_SPHERE; ``index`` is the index
    into ``world.solid_boxes`` or into the spheres given (-1 for none/ground).
    """

    distance_m: np.ndarray
    kind: np.ndarray
    index: np.ndarray


def _check_rays(origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if o.ndim == 1:
        o = np.broadcast_to(o, d.shape if d.ndim == 2 else (1, 3))
    if d.ndim == 1:
        d = np.broadcast_to(d, o.shape)
    if o.shape != d.shape or o.ndim != 2 or o.shape[1] != 3:
        raise SimulationError(f"rays need (n,3) origins and directions, got {o.shape} and {d.shape}")
    return o, d


def _safe_inverse(d: np.ndarray) -> np.ndarray:
    """1/d with zero components replaced by a huge same-signed value (no 0*inf NaNs)."""
    dd = np.where(np.abs(d) < _TINY, np.where(d < 0, -_TINY, _TINY), d)
    return 1.0 / dd


def _slab(
    o: np.ndarray, inv: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit parameters (n, B) of each ray against each box.

    One axis at a time on contiguous (n, B) arrays: reducing over a trailing axis of
    length 3 is several times slower in numpy.
    """
    t_near = t_far = None
    for k in range(3):
        ok = o[:, k : k + 1]
        ik = inv[:, k : k + 1]
        t1 = (lo[None, :, k] - ok) * ik
        t2 = (hi[None, :, k] - ok) * ik
        lo_k = np.minimum(t1, t2)
        hi_k = np.maximum(t1, t2, out=t1)
        if t_near is None or t_far is None:
            t_near, t_far = lo_k, hi_k
        else:
            np.maximum(t_near, lo_k, out=t_near)
            np.minimum(t_far, hi_k, out=t_far)
    assert t_near is not None and t_far is not None
    return t_near, t_far


def _sphere_hits(
    o: np.ndarray, d: np.ndarray, spheres: Sequence[Sphere]
) -> tuple[np.ndarray, np.ndarray]:
    """(n,) nearest sphere distance (inf none) and the sphere index, for unit directions."""
    n = len(o)
    best = np.full(n, np.inf)
    idx = np.full(n, -1, dtype=np.int64)
    for k, s in enumerate(spheres):
        oc = o - s.center_xyz
        b = np.einsum("ij,ij->i", oc, d)
        c = np.einsum("ij,ij->i", oc, oc) - s.radius_m**2
        disc = b * b - c
        root = np.sqrt(np.maximum(disc, 0.0))
        t = np.where(c < 0, 0.0, -b - root)  # inside -> 0
        hit = (disc >= 0) & ((c < 0) | (t >= 0))
        closer = hit & (t < best)
        best = np.where(closer, t, best)
        idx = np.where(closer, k, idx)
    return best, idx


def raycast_hits(
    world: World,
    origins: np.ndarray,
    directions: np.ndarray,
    max_range_m: float,
    extra_spheres: Sequence[Sphere] = (),
    *,
    include_ground: bool = True,
) -> RayHits:
    """Nearest hit of each ray (unit ``directions``) with boxes, ground and spheres.

    Compiled kernel (numba), one ray at a time; the same tests in the same floating-point
    order as :func:`raycast_hits_numpy`, so the hits are identical.
    """
    o, d = _check_rays(origins, directions)
    n = len(o)
    if n > 1 and o.strides[0] == 0:   # a sensor: one origin broadcast to all rays
        o = o[:1]
    o = np.ascontiguousarray(o, dtype=np.float64)
    d = np.ascontiguousarray(d, dtype=np.float64)
    lo, hi = world.box_bounds
    centers = np.array([s.center_xyz for s in extra_spheres], dtype=np.float64).reshape(-1, 3)
    radii_sq = np.array([s.radius_m**2 for s in extra_spheres], dtype=np.float64)
    dist = np.empty(n)
    kind = np.empty(n, dtype=np.int64)
    index = np.empty(n, dtype=np.int64)
    _jit_kernel()(o, d, np.ascontiguousarray(lo, dtype=np.float64).reshape(-1, 3),
                  np.ascontiguousarray(hi, dtype=np.float64).reshape(-1, 3),
                  float(world.ground_z), bool(include_ground), centers, radii_sq,
                  float(max_range_m), dist, kind, index)
    return RayHits(distance_m=dist, kind=kind, index=index)


def _jit_kernel() -> Any:
    """The compiled kernel (imported on first use: numba is slow to import)."""
    from covis.sim._raycast_jit import hits_kernel

    return hits_kernel


def raycast_hits_numpy(
    world: World,
    origins: np.ndarray,
    directions: np.ndarray,
    max_range_m: float,
    extra_spheres: Sequence[Sphere] = (),
    *,
    include_ground: bool = True,
) -> RayHits:
    """:func:`raycast_hits` vectorized in numpy: all boxes of a chunk of rays at once."""
    o, d = _check_rays(origins, directions)
    n = len(o)
    dist = np.full(n, np.inf)
    kind = np.full(n, HIT_NONE, dtype=np.int64)
    index = np.full(n, -1, dtype=np.int64)
    lo, hi = world.box_bounds
    shared_origin = n > 0 and bool(np.all(o == o[0]))  # a sensor: one origin for all rays
    for start in range(0, n, _CHUNK):
        sl = slice(start, min(start + _CHUNK, n))
        oc, dc = o[sl], d[sl]
        m = len(oc)
        best = np.full(m, np.inf)
        bkind = np.full(m, HIT_NONE, dtype=np.int64)
        bidx = np.full(m, -1, dtype=np.int64)
        if len(lo):
            t_near, t_far = _slab(oc[:1] if shared_origin else oc, _safe_inverse(dc), lo, hi)
            hit = (t_near <= t_far) & (t_far > 0)
            t_box = np.where(hit, np.maximum(t_near, 0.0, out=t_near), np.inf)
            j = np.argmin(t_box, axis=1)
            tb = t_box[np.arange(m), j]
            better = tb < best
            best = np.where(better, tb, best)
            bkind = np.where(better, HIT_BOX, bkind)
            bidx = np.where(better, j, bidx)
        if include_ground:
            h = oc[:, 2] - world.ground_z
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = np.where(h < 0, 0.0, np.where(dc[:, 2] < 0, h / -dc[:, 2], np.inf))
            better = tg < best
            best = np.where(better, tg, best)
            bkind = np.where(better, HIT_GROUND, bkind)
            bidx = np.where(better, -1, bidx)
        if extra_spheres:
            ts, si = _sphere_hits(np.ascontiguousarray(oc), dc, extra_spheres)
            better = ts < best
            best = np.where(better, ts, best)
            bkind = np.where(better, HIT_SPHERE, bkind)
            bidx = np.where(better, si, bidx)
        far = best > max_range_m
        dist[sl] = np.where(far, np.inf, best)
        kind[sl] = np.where(far, HIT_NONE, bkind)
        index[sl] = np.where(far, -1, bidx)
    return RayHits(distance_m=dist, kind=kind, index=index)


def raycast(
    world: World,
    origins: np.ndarray,
    directions: np.ndarray,
    max_range_m: float,
    extra_spheres: Sequence[Sphere] = (),
) -> np.ndarray:
    """(n,) distance along each unit-direction ray to the first hit; inf = none in range."""
    return raycast_hits(world, origins, directions, max_range_m, extra_spheres).distance_m


def segment_blocked(
    world: World,
    a: np.ndarray,
    b: np.ndarray,
    extra_spheres: Sequence[Sphere] = (),
    *,
    eps_m: float = 1e-9,
) -> np.ndarray:
    """(n,) bool: the open segment a->b passes through a solid box (or sphere).

    The ground plane is not tested (a segment between two points on or above it never
    goes below it). Touching a box face or edge does not block; an endpoint strictly
    inside a box does.
    """
    pa, pb = _check_rays(a, b)
    seg = pb - pa
    length = np.linalg.norm(seg, axis=1)
    n = len(pa)
    blocked = np.zeros(n, dtype=bool)
    lo, hi = world.box_bounds
    for start in range(0, n, _CHUNK):
        sl = slice(start, min(start + _CHUNK, n))
        oc = pa[sl]
        dc = seg[sl]  # parameter t in [0, 1] along the segment
        if len(lo):
            t_near, t_far = _slab(oc, _safe_inverse(dc), lo, hi)
            enter = np.maximum(t_near, 0.0)
            leave = np.minimum(t_far, 1.0)
            scale = np.maximum(length[sl], _TINY)[:, None]
            blocked[sl] |= np.any((leave - enter) * scale > eps_m, axis=1)
    if extra_spheres:
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = seg / np.maximum(length, _TINY)[:, None]
        for s in extra_spheres:
            oc = pa - s.center_xyz
            bq = np.einsum("ij,ij->i", oc, unit)
            c = np.einsum("ij,ij->i", oc, oc) - s.radius_m**2
            disc = bq * bq - c
            root = np.sqrt(np.maximum(disc, 0.0))
            t0, t1 = -bq - root, -bq + root
            overlap = np.minimum(t1, length) - np.maximum(t0, 0.0)
            blocked |= (disc > 0) & (overlap > eps_m)
    return blocked
