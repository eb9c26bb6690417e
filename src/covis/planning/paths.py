"""MAV paths in 3D: free space, detours, sub-disks, tours in a fixed order, altitude.

- ``FreeGrid``: cells (x, y) over which a MAV can fly at *some* admissible altitude
  (outside the clearance-inflated boxes; for the constrained plan also inside the
  tracker's vertical FoV and in its line of sight), eroded by one cell and restricted
  to the part reachable from the MAVs' starts. Used for detours (8-connected Dijkstra,
  then string pulling) and to shrink neighbourhoods to their observable part.
- ``fixed_order_configs``: visit configurations for a given order (points pulled
  toward their neighbours inside each disk, headings along the path).
- ``altitude_profile``: a smooth altitude inside the admissible tube along the path:
  a slope-limited pass that keeps the altitude constant as long as the tube allows,
  then two moving averages (kinks would force the MAV to crawl).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_array, csr_array
from scipy.sparse.csgraph import dijkstra

from covis.errors import PlanningError
from covis.planning.dubins import dubins_path
from covis.planning.visibility import altitude_table, grown_boxes, largest_run

__all__ = [
    "FreeGrid",
    "Tube",
    "altitude_profile",
    "build_free_grid",
    "fixed_order_configs",
    "fixed_order_configs_python",
    "leg_xy",
    "resample_polyline",
    "tube_along",
]


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class Tube:
    """How to compute admissible altitudes for one MAV (constrained or not)."""

    lidar_xyz: np.ndarray | None   # None: no LoS / vertical-FoV test (baseline)
    half_fov_v_rad: float | None
    box_min: np.ndarray
    box_max: np.ndarray
    z_grid: np.ndarray
    clearance_m: float
    los_margin_m: float
    min_cells: int = 3
    keepout_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(m, 2) centres of vertical keep-out cylinders (no altitude admissible within
    ``keepout_r_m`` of them: the starts of other trackers' MAVs); they block no sight line."""
    keepout_r_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def table(self, xy: np.ndarray) -> np.ndarray:
        out = altitude_table(
            np.zeros(3) if self.lidar_xyz is None else self.lidar_xyz, xy, self.z_grid,
            self.box_min, self.box_max, half_fov_v_rad=self.half_fov_v_rad,
            clearance_m=self.clearance_m, los_margin_m=self.los_margin_m,
            los=self.lidar_xyz is not None)
        if self.keepout_xy.shape[0]:
            p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
            for c, r in zip(self.keepout_xy, self.keepout_r_m, strict=True):
                out[np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) < r] = False
        return out

    def bounds(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest altitude of the longest admissible run (NaN where none, or
        where it is shorter than ``min_cells``): the compiled
        ``covis.planning._paths_jit.altitude_bounds_kernel``; :meth:`bounds_numpy` (the
        table, then its runs) is its reference (the tests check both give the same)."""
        from covis.planning._paths_jit import altitude_bounds_kernel  # lazy: numba import

        p = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        o, clo, chi, llo, lhi = grown_boxes(
            np.zeros(3) if self.lidar_xyz is None else self.lidar_xyz, self.box_min, self.box_max,
            clearance_m=self.clearance_m, los_margin_m=self.los_margin_m)
        lo = np.empty(p.shape[0])
        hi = np.empty(p.shape[0])
        altitude_bounds_kernel(
            o, p, np.ascontiguousarray(self.z_grid, dtype=np.float64), clo, chi, llo, lhi,
            0.0 if self.half_fov_v_rad is None else float(self.half_fov_v_rad),
            self.half_fov_v_rad is not None, self.lidar_xyz is not None,
            np.ascontiguousarray(self.keepout_xy, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(self.keepout_r_m, dtype=np.float64).reshape(-1),
            int(self.min_cells), lo, hi)
        return lo, hi

    def bounds_numpy(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`bounds` from the table (:meth:`table`) and its runs (the reference)."""
        first, last = largest_run(self.table(xy))
        ok = (first >= 0) & (last - first + 1 >= self.min_cells)
        lo = np.where(ok, self.z_grid[np.maximum(first, 0)], np.nan)
        hi = np.where(ok, self.z_grid[np.maximum(last, 0)], np.nan)
        return lo, hi


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class FreeGrid:
    origin_xy: np.ndarray  # centre of cell (0, 0)
    cell_m: float
    free: np.ndarray       # (nx, ny) bool, reachable and admissible
    clearance_cells: np.ndarray  # Euclidean distance (cells) to the nearest non-free cell

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.rint((np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.origin_xy)
                     / self.cell_m).astype(np.int64)
        return ij[:, 0], ij[:, 1]

    def free_at(self, xy: np.ndarray) -> np.ndarray:
        i, j = self.index(xy)
        nx, ny = self.free.shape
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.zeros(i.shape[0], dtype=bool)
        out[inside] = self.free[i[inside], j[inside]]
        return out

    def centre(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return self.origin_xy + self.cell_m * np.stack([i, j], axis=-1).astype(np.float64)

    @cached_property
    def _cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The free cells' indices and centres (computed once per grid)."""
        fi, fj = np.nonzero(self.free)
        return fi, fj, self.centre(fi, fj)

    @cached_property
    def legs(self) -> dict[tuple[object, ...], tuple[np.ndarray, bool] | str]:
        """The legs built on this grid by :func:`leg_xy` (its arguments as the key; the
        points, or the message of the error it raised): every candidate tour of a tracker
        is built on its grid, and the same leg recurs in many of them."""
        return {}

    @cached_property
    def _graph(self) -> tuple[np.ndarray, csr_array]:
        """Index of each free cell (-1 elsewhere) and the 8-connected graph of the free
        cells without corner cutting (built once per grid, used by every detour)."""
        fi, fj, _ = self._cells
        nx, ny = self.free.shape
        idx = -np.ones((nx, ny), dtype=np.int64)
        idx[fi, fj] = np.arange(fi.size)
        rows, cols, w = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            i2, j2 = fi + di, fj + dj
            ok = (i2 >= 0) & (i2 < nx) & (j2 >= 0) & (j2 < ny)
            ok[ok] &= self.free[i2[ok], j2[ok]]
            if di and dj:  # no corner cutting
                ok[ok] &= self.free[fi[ok] + di, fj[ok]] & self.free[fi[ok], fj[ok] + dj]
            rows.append(idx[fi[ok], fj[ok]])
            cols.append(idx[i2[ok], j2[ok]])
            w.append(np.full(int(ok.sum()), float(np.hypot(di, dj))))
        graph = coo_array((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(fi.size, fi.size)).tocsr()
        return idx, graph

    def nearest_free(self, xy: np.ndarray, max_dist_m: float) -> tuple[int, int] | None:
        fi, fj, c = self._cells
        if fi.size == 0:
            return None
        d = np.hypot(c[:, 0] - xy[0], c[:, 1] - xy[1])
        k = int(np.argmin(d))
        return (int(fi[k]), int(fj[k])) if d[k] <= max_dist_m else None

    def detour(self, a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray | None:
        """Shortest 8-connected path of free cells from a to b, string-pulled: (m, 2)."""
        sa = self.nearest_free(a_xy, 3.0 * self.cell_m)
        sb = self.nearest_free(b_xy, 3.0 * self.cell_m)
        if sa is None or sb is None:
            return None
        fi, fj, _ = self._cells
        idx, graph = self._graph
        src, dst = idx[sa], idx[sb]
        dist, pred = dijkstra(graph, directed=False, indices=int(src), return_predecessors=True)
        if not np.isfinite(dist[dst]):
            return None
        chain = [int(dst)]
        while chain[-1] != src:
            chain.append(int(pred[chain[-1]]))
        chain.reverse()
        cells = self.centre(fi[chain], fj[chain])
        pts = np.vstack([a_xy, cells, b_xy])
        return self._pull(pts)

    def _segment_free(self, p: np.ndarray, q: np.ndarray) -> bool:
        n = max(int(np.ceil(np.linalg.norm(q - p) / (0.25 * self.cell_m))), 1)
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        return bool(np.all(self.free_at(p + t * (q - p))))

    def _pull(self, pts: np.ndarray) -> np.ndarray:
        """The chain ``pts`` string-pulled: the compiled ``covis.planning._paths_jit.
        pull_kernel``; :meth:`pull_python` is its reference (the tests check both agree)."""
        from covis.planning._paths_jit import pull_kernel  # lazy: numba is slow to import

        return pull_kernel(np.ascontiguousarray(self.free),
                           np.ascontiguousarray(self.origin_xy, dtype=np.float64),
                           float(self.cell_m), np.ascontiguousarray(pts, dtype=np.float64))

    def pull_python(self, pts: np.ndarray) -> np.ndarray:
        """:meth:`_pull` as the Python loop over :meth:`_segment_free` (the reference)."""
        out = [pts[0]]
        i = 0
        n = pts.shape[0]
        while i < n - 1:
            j = n - 1
            while j > i + 1 and not self._segment_free(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return np.array(out)


def build_free_grid(tube: Tube, bounds_xy: tuple[float, float, float, float], cell_m: float,
                    starts_xy: np.ndarray) -> FreeGrid:
    """Admissible, eroded cells reachable from any of ``starts_xy`` (k, 2)."""
    x0, y0, x1, y1 = bounds_xy
    nx = int(np.ceil((x1 - x0) / cell_m)) + 1
    ny = int(np.ceil((y1 - y0) / cell_m)) + 1
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    origin = np.array([x0, y0])
    centres = origin + cell_m * np.stack([gi.ravel(), gj.ravel()], axis=1)
    lo, _ = tube.bounds(centres)
    adm = np.isfinite(lo).reshape(nx, ny)
    adm = ndimage.binary_erosion(adm, structure=np.ones((3, 3), dtype=bool), border_value=0)
    labels, _ = ndimage.label(adm, structure=np.ones((3, 3), dtype=int))
    keep = np.zeros(adm.shape, dtype=bool)
    tmp = FreeGrid(origin, cell_m, adm, np.zeros(adm.shape))
    for p in np.asarray(starts_xy, dtype=np.float64).reshape(-1, 2):
        c = tmp.nearest_free(p, 5.0 * cell_m)
        if c is not None:
            keep |= labels == labels[c]
    clear = ndimage.distance_transform_edt(keep) if keep.any() else np.zeros(keep.shape)
    return FreeGrid(origin, cell_m, keep, np.asarray(clear, dtype=np.float64))


def observable_subdisk(grid: FreeGrid, cx: float, cy: float, radius: float,
                       min_radius_m: float) -> tuple[float, float, float] | None:
    """Largest disk inside (cx, cy, radius) made of free, reachable cells (or None)."""
    ii, jj = np.nonzero(grid.free)
    if ii.size == 0:
        return None
    c = grid.centre(ii, jj)
    d = np.hypot(c[:, 0] - cx, c[:, 1] - cy)
    inside = d <= radius
    if not np.any(inside):
        return None
    r_free = (grid.clearance_cells[ii[inside], jj[inside]] - 1.5) * grid.cell_m
    r = np.minimum(r_free, radius - d[inside])
    k = int(np.argmax(r))
    if r[k] < min_radius_m:
        return None
    c0 = int(np.argmin(d[inside]))
    if d[inside][c0] <= 0.75 * grid.cell_m and r_free[c0] >= radius:
        return (cx, cy, radius)  # the centre's cell is free with room for the whole disk
    return (float(c[inside][k, 0]), float(c[inside][k, 1]), float(r[k]))


def fixed_order_configs(start_xy: np.ndarray, disks: np.ndarray, *, iterations: int = 8) -> np.ndarray:
    """Visit configurations (n, 3) for disks (n, 3: x, y, r) visited in the given order:
    the compiled ``covis.planning._paths_jit.fixed_order_kernel``;
    :func:`fixed_order_configs_python` is its reference (the tests check both agree)."""
    from covis.planning._paths_jit import fixed_order_kernel  # lazy: numba is slow to import

    return fixed_order_kernel(np.ascontiguousarray(start_xy, dtype=np.float64).reshape(2),
                              np.ascontiguousarray(disks, dtype=np.float64).reshape(-1, 3),
                              int(iterations))


def fixed_order_configs_python(start_xy: np.ndarray, disks: np.ndarray, *,
                               iterations: int = 8) -> np.ndarray:
    """:func:`fixed_order_configs` as a Python loop (the reference)."""
    n = disks.shape[0]
    p = disks[:, :2].copy()
    r = 0.9 * disks[:, 2]
    for _ in range(iterations):
        for i in range(n):
            prev = start_xy if i == 0 else p[i - 1]
            if i + 1 < n:
                nxt = p[i + 1]
                ab = nxt - prev
                den = float(ab @ ab)
                t = 0.0 if den == 0.0 else float(np.clip((p[i] - prev) @ ab / den, 0.0, 1.0))
                target = prev + t * ab
            else:
                target = prev
            off = target - disks[i, :2]
            dn = float(np.hypot(*off))
            p[i] = disks[i, :2] + (off if dn <= r[i] else off * (r[i] / dn))
    th = np.empty(n)
    for i in range(n):
        prev = start_xy if i == 0 else p[i - 1]
        nxt = p[i + 1] if i + 1 < n else p[i]
        d = nxt - prev if i + 1 < n else p[i] - prev
        th[i] = np.arctan2(d[1], d[0]) if np.hypot(*d) > 1e-9 else 0.0
    return np.column_stack([p, th])


def resample_polyline(pts: np.ndarray, step_m: float) -> np.ndarray:
    """Points every ``step_m`` along a 2D/3D polyline, both ends included."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-12]
    pts = pts[keep]
    s = np.r_[0.0, np.cumsum(seg[seg > 1e-12])]
    if s[-1] == 0.0:
        return pts[:1].copy()
    n = max(int(np.ceil(s[-1] / step_m)), 1)
    q = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(q, s, pts[:, k]) for k in range(pts.shape[1])])


def leg_xy(q0: np.ndarray, q1: np.ndarray, rho: float, step_m: float, grid: FreeGrid,
           tube: Tube, tube_step_m: float, *, detour: bool = False) -> tuple[np.ndarray, bool]:
    """One leg's xy points: the Dubins path if every point has an admissible altitude
    (checked like the final path, every ``tube_step_m``), else (or with ``detour``) a
    grid detour; whether it is the detour. Built once per grid for the same arguments
    (``FreeGrid.legs``; the points are read-only)."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    key = (tube, a.tobytes(), b.tobytes(), float(rho), float(step_m), float(tube_step_m), detour)
    leg = grid.legs.get(key)
    if leg is None:
        try:
            pts, via_grid = _leg_xy(a, b, rho, step_m, grid, tube, tube_step_m, detour=detour)
            pts.setflags(write=False)
            leg = (pts, via_grid)
        except PlanningError as exc:
            leg = str(exc)
        grid.legs[key] = leg
    if isinstance(leg, str):
        raise PlanningError(leg)
    return leg


def _leg_xy(q0: np.ndarray, q1: np.ndarray, rho: float, step_m: float, grid: FreeGrid,
            tube: Tube, tube_step_m: float, *, detour: bool) -> tuple[np.ndarray, bool]:
    if not detour:
        path = dubins_path(q0, q1, rho)
        pts = path.sample(step_m)[:, :2] if path.length > 0 else q0[None, :2].copy()
        if _admissible(pts, tube, tube_step_m):
            return pts, False
    poly = grid.detour(q0[:2], q1[:2])
    if poly is not None:
        pts = resample_polyline(poly, step_m)
        if _admissible(pts, tube, tube_step_m):
            return pts, True
    raise PlanningError(
        f"no admissible path from ({q0[0]:.2f}, {q0[1]:.2f}) to ({q1[0]:.2f}, {q1[1]:.2f})")


def _admissible(pts: np.ndarray, tube: Tube, tube_step_m: float) -> bool:
    if pts.shape[0] == 1:
        return bool(np.isfinite(tube.bounds(pts)[0][0]))
    h = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
    lo, _ = tube_along(tube, pts, h, tube_step_m)
    return bool(np.all(np.isfinite(lo)))


def tube_along(tube: Tube, xy: np.ndarray, h_m: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Admissible altitude bounds at every point, computed every ``step_m`` of path
    and combined conservatively (max of lows, min of highs of the two nearest stations)."""
    n = xy.shape[0]
    st = np.unique(np.r_[np.searchsorted(h_m, np.arange(0.0, h_m[-1], step_m)), n - 1])
    lo_s, hi_s = tube.bounds(xy[st])
    k = np.clip(np.searchsorted(h_m[st], h_m, side="right") - 1, 0, st.size - 1)
    k2 = np.minimum(k + 1, st.size - 1)
    at = h_m == h_m[st][k]
    lo = np.where(at, lo_s[k], np.fmax(lo_s[k], lo_s[k2]))
    hi = np.where(at, hi_s[k], np.fmin(hi_s[k], hi_s[k2]))
    bad = ~np.isfinite(lo_s[k]) | ~np.isfinite(lo_s[k2]) | ~np.isfinite(hi_s[k]) | ~np.isfinite(hi_s[k2])
    lo = np.where(bad & ~at, np.nan, lo)
    return lo, hi


def altitude_profile(h_m: np.ndarray, lo: np.ndarray, hi: np.ndarray, z0: float, *,
                     slope: float = 0.3, window_m: float = 0.6) -> np.ndarray:
    """Smooth altitude in [lo, hi] along the path (uniform spacing ``h_m``), starting at z0.

    The tube is first shrunk by what the smoothing may move the profile (at most a
    quarter of its width). Where the tube narrows abruptly (its floor jumping up over a
    box or out of a LoS shadow), the quarter shrink of the wide part can leave no
    slope-limited way into the narrow part; the tube is then shrunk less (a tenth,
    then not at all) and the profile is kept unsmoothed if smoothing leaves the tube."""
    n = h_m.shape[0]
    if n == 1:
        return np.array([z0])
    for shrink in (0.25, 0.1, 0.0):
        z = _profile(h_m, lo, hi, z0, slope, window_m, shrink)
        if z is not None:
            return z
    raise PlanningError("no altitude profile stays inside the admissible altitudes along the path")


def _profile(h_m: np.ndarray, lo: np.ndarray, hi: np.ndarray, z0: float, slope: float,
             window_m: float, shrink: float) -> np.ndarray | None:
    """One try of ``altitude_profile`` with the tube shrunk by ``shrink`` of its width
    (None if the profile leaves the tube)."""
    from covis.planning._paths_jit import slope_limited  # lazy: numba is slow to import

    ds = float(h_m[1] - h_m[0])
    delta = np.minimum(slope * window_m / 2.0, shrink * (hi - lo))
    inner_lo, inner_hi = lo + delta, hi - delta
    z = slope_limited(np.ascontiguousarray(inner_lo, dtype=np.float64),
                      np.ascontiguousarray(inner_hi, dtype=np.float64), float(z0), slope * ds)
    w = max(round(window_m / 2.0 / ds), 1)
    zs = ndimage.uniform_filter1d(ndimage.uniform_filter1d(z, w, mode="nearest"), w, mode="nearest")
    # start exactly at z0: fade the offset out linearly over one window
    zs = zs + (z0 - zs[0]) * np.clip(1.0 - (h_m - h_m[0]) / window_m, 0.0, 1.0)
    if np.all((zs >= lo - 1e-9) & (zs <= hi + 1e-9)):
        return np.asarray(zs, dtype=np.float64)
    if np.all((z >= lo - 1e-9) & (z <= hi + 1e-9)):
        return z
    return None
