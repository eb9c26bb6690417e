"""Line-of-sight and field-of-view geometry against axis-aligned boxes (vectorized).

- ``segments_blocked``: slab test of many segments against many boxes.
- ``points_in_boxes``: point-in-(inflated)-box test.
- ``altitude_table``: for many (x, y) points and a grid of altitudes, which altitudes a
  MAV may take there: inside the altitude limits, outside every inflated box, inside the
  vertical FoV of the tracker's lidar and in line of sight of it. Along the vertical line
  above (x, y), the xy slabs of the LoS test do not depend on the altitude, so the test
  is done per (point, box) once and only the z slab per altitude.
"""

from __future__ import annotations

import numpy as np

from covis.rotations import wrap_angle as _wrap_angle

__all__ = [
    "altitude_table",
    "altitude_table_numpy",
    "bearing_rad",
    "grown_boxes",
    "largest_run",
    "points_in_boxes",
    "segments_blocked",
    "wrap_angle",
]


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)`` as an array (``covis.rotations.wrap_angle``)."""
    return _wrap_angle(np.asarray(a, dtype=np.float64))


def bearing_rad(origin_xy: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
    """Polar angle of ``points_xy`` (n, 2) seen from ``origin_xy`` (2,)."""
    d = np.asarray(points_xy, dtype=np.float64) - np.asarray(origin_xy, dtype=np.float64)
    return np.asarray(np.arctan2(d[..., 1], d[..., 0]))


def _slab(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis entry/exit parameters of the line o + t d through [lo, hi] (broadcast)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    par = d == 0.0
    inside = (o >= lo) & (o <= hi)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
    return tmin, tmax


def segments_blocked(a: np.ndarray, b: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
                     *, per_box: bool = False) -> np.ndarray:
    """Whether each segment ``a[i] -> b[i]`` (n, 3) meets any box (closed slabs).

    Returns ``(n,)`` bool, or ``(n, m)`` with ``per_box=True``.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    lo = np.asarray(box_min, dtype=np.float64).reshape(-1, 3)
    hi = np.asarray(box_max, dtype=np.float64).reshape(-1, 3)
    n, m = a.shape[0], lo.shape[0]
    if m == 0 or n == 0:
        empty = np.zeros((n, m), dtype=bool)
        return empty if per_box else np.asarray(empty.any(axis=1))
    o = a[:, None, :]
    d = (b - a)[:, None, :]
    tmin, tmax = _slab(o, d, lo[None, :, :], hi[None, :, :])
    t_in = np.maximum(tmin.max(axis=2), 0.0)
    t_out = np.minimum(tmax.min(axis=2), 1.0)
    hit = np.asarray(t_in <= t_out)
    return hit if per_box else np.asarray(hit.any(axis=1))


def points_in_boxes(p: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
                    margin_m: float = 0.0) -> np.ndarray:
    """Whether each point (n, 3) is inside any box inflated by ``margin_m``: (n,) bool."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    lo = np.asarray(box_min, dtype=np.float64).reshape(-1, 3) - margin_m
    hi = np.asarray(box_max, dtype=np.float64).reshape(-1, 3) + margin_m
    if lo.shape[0] == 0:
        return np.zeros(p.shape[0], dtype=bool)
    inside = np.all((p[:, None, :] >= lo[None]) & (p[:, None, :] <= hi[None]), axis=2)
    return np.asarray(np.any(inside, axis=1))


def altitude_table(lidar_xyz: np.ndarray, xy: np.ndarray, z_grid: np.ndarray,
                   box_min: np.ndarray, box_max: np.ndarray, *, half_fov_v_rad: float | None,
                   clearance_m: float, los_margin_m: float, los: bool = True) -> np.ndarray:
    """Admissible altitudes: ``(n, nz)`` bool for points ``xy`` (n, 2) and ``z_grid`` (nz,).

    An altitude is admissible when the point is outside every box inflated by
    ``clearance_m``; and, with ``los``, when its elevation from the lidar is within
    ``half_fov_v_rad`` (None: no vertical-FoV test) and the segment from the lidar is
    clear of every box inflated by ``los_margin_m``. The compiled loop of
    ``covis.planning._paths_jit``; :func:`altitude_table_numpy` is its vectorized
    reference (the tests check both give the same table).
    """
    from covis.planning._paths_jit import altitude_table_kernel  # lazy: numba is slow to import

    xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    z = np.ascontiguousarray(np.asarray(z_grid, dtype=np.float64).reshape(-1))
    o, clo, chi, llo, lhi = grown_boxes(lidar_xyz, box_min, box_max, clearance_m=clearance_m,
                                        los_margin_m=los_margin_m)
    out = np.empty((xy.shape[0], z.shape[0]), dtype=bool)
    altitude_table_kernel(o, xy, z, clo, chi, llo, lhi,
                          0.0 if half_fov_v_rad is None else float(half_fov_v_rad),
                          half_fov_v_rad is not None, bool(los), out)
    return out


def grown_boxes(lidar_xyz: np.ndarray, box_min: np.ndarray, box_max: np.ndarray, *,
                clearance_m: float, los_margin_m: float) -> tuple[np.ndarray, ...]:
    """The compiled altitude kernels' arguments: the lidar (3,) and the boxes (m, 3)
    grown by the clearance (min, max) and by the LoS margin (min, max), contiguous."""
    lo = np.asarray(box_min, dtype=np.float64).reshape(-1, 3)
    hi = np.asarray(box_max, dtype=np.float64).reshape(-1, 3)

    def c(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    return (c(np.asarray(lidar_xyz, dtype=np.float64).reshape(3)), c(lo - clearance_m),
            c(hi + clearance_m), c(lo - los_margin_m), c(hi + los_margin_m))


def altitude_table_numpy(lidar_xyz: np.ndarray, xy: np.ndarray, z_grid: np.ndarray,
                         box_min: np.ndarray, box_max: np.ndarray, *,
                         half_fov_v_rad: float | None, clearance_m: float, los_margin_m: float,
                         los: bool = True, chunk: int = 2048) -> np.ndarray:
    """:func:`altitude_table`, vectorized over chunks of points (the reference)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    z = np.asarray(z_grid, dtype=np.float64).reshape(-1)
    lo = np.asarray(box_min, dtype=np.float64).reshape(-1, 3)
    hi = np.asarray(box_max, dtype=np.float64).reshape(-1, 3)
    o = np.asarray(lidar_xyz, dtype=np.float64).reshape(3)
    out = np.empty((xy.shape[0], z.shape[0]), dtype=bool)
    for s in range(0, xy.shape[0], chunk):
        pts = xy[s:s + chunk]
        ok = np.ones((pts.shape[0], z.shape[0]), dtype=bool)
        if lo.shape[0]:
            # clearance: inside an inflated box footprint and its inflated z range
            clo, chi = lo - clearance_m, hi + clearance_m
            in_fp = np.all((pts[:, None, :] >= clo[None, :, :2]) & (pts[:, None, :] <= chi[None, :, :2]),
                           axis=2)  # (n, m)
            in_z = (z[None, :] >= clo[:, 2:3]) & (z[None, :] <= chi[:, 2:3])  # (m, nz)
            ok &= ~np.any(in_fp[:, :, None] & in_z[None, :, :], axis=1)
        if los:
            dxy = pts - o[:2]
            if half_fov_v_rad is not None:
                horiz = np.hypot(dxy[:, 0], dxy[:, 1])
                elev = np.arctan2(z[None, :] - o[2], horiz[:, None])
                ok &= np.abs(elev) <= half_fov_v_rad
            if lo.shape[0]:
                llo, lhi = lo - los_margin_m, hi + los_margin_m
                tmin, tmax = _slab(o[None, None, :2], dxy[:, None, :], llo[None, :, :2], lhi[None, :, :2])
                ta = np.maximum(tmin.max(axis=2), 0.0)  # (n, m)
                tb = np.minimum(tmax.min(axis=2), 1.0)
                cross = ta <= tb
                # height along the segment at ta and tb for every altitude: o_z + t (z - o_z)
                dz = z[None, None, :] - o[2]
                za = o[2] + ta[:, :, None] * dz
                zb = o[2] + tb[:, :, None] * dz
                zmin = np.minimum(za, zb)
                zmax = np.maximum(za, zb)
                blocked = (cross[:, :, None] & (zmax >= llo[None, :, 2:3])
                           & (zmin <= lhi[None, :, 2:3]))
                ok &= ~np.any(blocked, axis=1)
        out[s:s + chunk] = ok
    return out


def largest_run(table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index bounds ``(first, last)`` of the longest run of True per row (-1 where none)."""
    n, nz = table.shape
    first = np.full(n, -1, dtype=np.int64)
    last = np.full(n, -1, dtype=np.int64)
    if nz == 0 or n == 0:
        return first, last
    padded = np.zeros((n, nz + 2), dtype=np.int8)
    padded[:, 1:-1] = table
    diff = np.diff(padded, axis=1)
    sr, sc = np.nonzero(diff == 1)   # row-major: starts and ends pair up in order
    _, ec = np.nonzero(diff == -1)
    if sr.size == 0:
        return first, last
    length = ec - sc
    order = np.lexsort((-length, sr))
    rows, pick = np.unique(sr[order], return_index=True)
    first[rows] = sc[order][pick]
    last[rows] = ec[order][pick] - 1
    return first, last
