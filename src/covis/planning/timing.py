"""Time parameterization of MAV paths, alone or jointly under a tracker's FoV.

Each path is a dense 3D polyline with arc length ``s``. Its *admissible speed* ``V(s)``
is the backward (braking) pass over pointwise caps: the maximum speed, the turn
cap (the finite-difference acceleration across one time step, ``v * turning / dt``,
stays below the lateral budget; on a circle this is ``v^2 / R``, at a kink it slows
the MAV almost to a stop), and, for the constrained plan, the bearing-rate cap
(``v |dbeta/ds| <= omega'`` so the tracker's yaw can follow).

``advance_jointly`` integrates all MAVs of one tracker on the output time grid. At
every step each MAV may *go* (accelerate as far as ``V`` allows), *hold* its speed or
*brake*; among the combinations it keeps the one with the most weighted progress
whose *braking stretches* (the path each MAV would cover if it braked fully from the
new state) fit pairwise (any two different MAVs) inside an angular window
``window_rad``, and from which the MAVs could still finish one at a time (the others
waiting), so that no choice leads to a dead end. Braking from an
admissible state keeps the stretches nested, so "everyone brakes" is always
admissible: the joint state never leaves the window (MAVs wait for each other) and
the tracker yaw, set to the middle of the MAVs' bearings, moves no faster than the
fastest bearing. Without a window (baseline) every MAV simply goes.

Tangential and lateral budgets split the acceleration so that
``|a| <= sqrt(a_t^2 + a_lat^2)``: with 0.8 and 0.6 of the limit the total is the limit.
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass

import numpy as np

from covis.errors import PlanningError

__all__ = ["BlockedError", "JointMotion", "Occupancy", "PathProfile", "admissible_speed", "advance_jointly",
           "advance_jointly_python", "turn_caps", "turn_caps_numpy"]


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class PathProfile:
    """A path ready for timing: arc length, points, admissible speed, tracker bearing."""

    s_m: np.ndarray          # (n,) cumulative 3D arc length, s[0] = 0
    xyz: np.ndarray          # (n, 3)
    speed_m_s: np.ndarray    # (n,) admissible speed V(s) (0 at the end)
    bearing_rad: np.ndarray  # (n,) unwrapped bearing of each point seen from the tracker
    free_speed_m_s: np.ndarray  # (n,) V(s) without stopping at the end (corners only)
    decel_m_s2: float           # deceleration used by the backward passes

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class JointMotion:
    """Arc-length and speed histories of a tracker's MAVs on a common grid."""

    s_m: np.ndarray        # (T, K)
    v_m_s: np.ndarray      # (T, K)
    finished: bool


def turn_caps(xyz: np.ndarray, s_m: np.ndarray, *, dt_s: float, a_lat_m_s2: float,
              v_max_m_s: float, n_levels: int = 80) -> np.ndarray:
    """:func:`turn_caps_numpy` with its bisection compiled
    (``covis.planning._paths_jit.turn_caps_kernel``, one point at a time; the tests check
    both give the same caps)."""
    n = xyz.shape[0]
    if n < 3:
        return np.full(n, v_max_m_s)
    from covis.planning._paths_jit import turn_caps_kernel  # lazy: numba is slow to import

    levels, t0, t1, sel = _turn_setup(xyz, s_m, dt_s, v_max_m_s, n_levels)
    cap = np.full(n, float(v_max_m_s))
    if sel.size:
        turn_caps_kernel(np.ascontiguousarray(xyz, dtype=np.float64),
                         np.ascontiguousarray(s_m, dtype=np.float64), t0, t1, sel, levels,
                         float(dt_s), float(a_lat_m_s2), cap)
    return cap


def _turn_setup(xyz: np.ndarray, s_m: np.ndarray, dt_s: float, v_max_m_s: float,
                n_levels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The speed levels, the directions of the straight extensions beyond both ends and
    the points whose stencil reaches a bent vertex (``turn_caps_numpy``)."""
    n = xyz.shape[0]
    levels = np.geomspace(1e-3, v_max_m_s, n_levels)
    t0 = (xyz[1] - xyz[0]) / max(s_m[1] - s_m[0], 1e-12)
    t1 = (xyz[-1] - xyz[-2]) / max(s_m[-1] - s_m[-2], 1e-12)
    # bent vertices (second difference above rounding), dilated by the stencil's reach
    bend = np.zeros(n, dtype=bool)
    bend[1:-1] = np.linalg.norm(xyz[2:] - 2.0 * xyz[1:-1] + xyz[:-2], axis=1) > 1e-10
    reach = float(levels[-1]) * dt_s
    lo_i = np.searchsorted(s_m, s_m - reach - 1e-9, side="left") - 1
    hi_i = np.searchsorted(s_m, s_m + reach + 1e-9, side="right") + 1
    cum = np.r_[0, np.cumsum(bend)]
    sel = np.flatnonzero(cum[np.clip(hi_i + 1, 0, n)] - cum[np.clip(lo_i, 0, n)] > 0)
    return levels, t0, t1, sel


def turn_caps_numpy(xyz: np.ndarray, s_m: np.ndarray, *, dt_s: float, a_lat_m_s2: float,
                    v_max_m_s: float, n_levels: int = 80) -> np.ndarray:
    """Speed cap per point: the finite-difference acceleration of the path flown at a
    constant speed ``v``, ``|P(s + v dt) - 2 P(s) + P(s - v dt)| / dt^2``, stays below
    ``a_lat``. On a circle of radius R this is ``v^2 / R``; at a kink of angle theta
    about ``v theta / dt`` (a corner is crossed almost at rest). The stencil is also
    centred half-way between vertices, and the cap is the largest speed level that passes
    (found by bisection: the difference grows with the speed for steps ``v dt`` far
    below the turning radius; the plan's own check catches any exception).

    The stencil reaches at most ``v_max dt`` either side: a point whose vertices within
    that reach (and one more) are collinear sees a zero difference at every level and
    keeps ``v_max``; the levels are evaluated only at the other points.
    """
    n = xyz.shape[0]
    if n < 3:
        return np.full(n, v_max_m_s)
    levels, t0, t1, sel = _turn_setup(xyz, s_m, dt_s, v_max_m_s, n_levels)

    def at(q: np.ndarray) -> np.ndarray:
        # straight extensions beyond both ends (the MAV is at rest there anyway)
        out = np.column_stack([np.interp(q, s_m, xyz[:, k]) for k in range(3)])
        before = q < s_m[0]
        after = q > s_m[-1]
        out[before] = xyz[0] + (q[before] - s_m[0])[:, None] * t0
        out[after] = xyz[-1] + (q[after] - s_m[-1])[:, None] * t1
        return out

    cap = np.full(n, float(v_max_m_s))
    if sel.size == 0:
        return cap
    s_sel = s_m[sel]
    mids = np.r_[s_m[0], 0.5 * (s_m[:-1] + s_m[1:]), s_m[-1]]
    m_lo, m_hi = mids[sel], mids[sel + 1]      # the half-way points either side
    p_sel, p_lo, p_hi = xyz[sel], at(m_lo), at(m_hi)
    # bisection on the level index (the difference grows with v for steps far below
    # the turning radius); level 0 is the floor, as if it passed
    lo = np.zeros(sel.size, dtype=np.int64)
    hi = np.full(sel.size, n_levels, dtype=np.int64)
    while True:
        act = np.flatnonzero(hi - lo > 1)
        if act.size == 0:
            break
        mid = (lo[act] + hi[act]) // 2
        h = levels[mid] * dt_s
        sa, la, ha = s_sel[act], m_lo[act], m_hi[act]
        fd_c = np.linalg.norm(at(sa + h) - 2.0 * p_sel[act] + at(sa - h), axis=1)
        fd_l = np.linalg.norm(at(la + h) - 2.0 * p_lo[act] + at(la - h), axis=1)
        fd_h = np.linalg.norm(at(ha + h) - 2.0 * p_hi[act] + at(ha - h), axis=1)
        # a sample between two vertices: the worse of the vertex and both half-way points
        acc = np.maximum(fd_c, np.maximum(fd_l, fd_h)) / (dt_s * dt_s)
        ok = acc <= a_lat_m_s2
        lo[act] = np.where(ok, mid, lo[act])
        hi[act] = np.where(ok, hi[act], mid)
    cap_sel = levels[lo]
    cap[sel] = cap_sel
    return cap


def admissible_speed(s_m: np.ndarray, caps: np.ndarray, *, decel_m_s2: float,
                     stop_at_end: bool = True) -> np.ndarray:
    """Backward pass: ``V(s) = min(cap(s), sqrt(V(s+)^2 + 2 b ds))``, ``V(end) = 0``
    (or the cap there, without ``stop_at_end``)."""
    v = np.asarray(caps, dtype=np.float64).copy()
    if stop_at_end:
        v[-1] = 0.0
    from covis.planning._paths_jit import braking_pass  # lazy: numba is slow to import

    braking_pass(np.ascontiguousarray(np.diff(s_m), dtype=np.float64), v, float(decel_m_s2))
    return v


_SEP_STRIDE = 10   # path samples (1 cm apart) between separation test points
_SEP_SLACK_M = 0.06  # half the test-point spacing (with room): the margin it needs
_STUCK_STEPS = 200   # steps at rest with nothing admissible before giving up (10 s at 0.05 s)


class BlockedError(PlanningError):
    """The joint timing came to a standstill; ``finished`` lists the MAVs that had
    arrived and stand in the way of the others (a parking leg may free them);
    ``positions`` (K, 3) is where every MAV stood."""

    def __init__(self, message: str, *, finished: tuple[int, ...], positions: np.ndarray) -> None:
        super().__init__(message)
        self.finished = finished
        self.positions = positions


class Occupancy:
    """Where other, already timed MAVs will still come: per cell of a grid, the last time
    step at which one of them is within ``radius_m`` (plus the cell's half diagonal) of
    the cell's centre (a large number where one hovers at the end of its plan).

    A point whose cell's last step is before step ``i`` is farther than ``radius_m``
    (horizontally, hence in 3D) from every one of them at every step from ``i`` on.
    """

    _FOREVER = 1 << 40

    def __init__(self, bounds_xy: tuple[float, float, float, float], radius_m: float,
                 cell_m: float = 0.15) -> None:
        x0, y0, x1, y1 = bounds_xy
        self.origin = np.array([x0, y0], dtype=np.float64)
        self.cell = float(cell_m)
        self.shape = (int(np.ceil((x1 - x0) / cell_m)) + 1, int(np.ceil((y1 - y0) / cell_m)) + 1)
        self.last = np.full(self.shape, -1, dtype=np.int64)
        self.radius = float(radius_m)

    def add(self, xyz: np.ndarray) -> None:
        """A trajectory sampled on the plan's time grid (row k = step k; it hovers at the
        last row afterwards)."""
        xy = np.asarray(xyz, dtype=np.float64)[:, :2]
        step = float(np.max(np.hypot(*np.diff(xy, axis=0).T))) if xy.shape[0] > 1 else 0.0
        reach = self.radius + 0.5 * step + self.cell * math.sqrt(0.5)
        r = int(np.ceil(reach / self.cell))
        di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        ij = np.rint((xy - self.origin) / self.cell).astype(np.int64)
        frac = (xy - self.origin) / self.cell - ij  # offset of each point from its cell centre
        k = np.arange(xy.shape[0], dtype=np.int64)
        k[-1] = self._FOREVER
        for a, b in zip(di.ravel(), dj.ravel(), strict=True):
            d = np.hypot(a - frac[:, 0], b - frac[:, 1]) * self.cell
            near = d <= reach
            ii, jj = ij[near, 0] + a, ij[near, 1] + b
            ok = (ii >= 0) & (ii < self.shape[0]) & (jj >= 0) & (jj < self.shape[1])
            np.maximum.at(self.last, (ii[ok], jj[ok]), k[near][ok])

    @property
    def release(self) -> int:
        """The last step at which a cell is freed (cells held for ever excluded)."""
        finite = self.last[self.last < self._FOREVER]
        return int(finite.max()) if finite.size else -1

    def last_at(self, xy: np.ndarray) -> np.ndarray:
        """Last step index at the cells of the points (-1 outside the grid)."""
        ij = np.rint((np.asarray(xy)[:, :2] - self.origin) / self.cell).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < self.shape[1])
        out = np.full(ij.shape[0], -1, dtype=np.int64)
        out[ok] = self.last[ij[ok, 0], ij[ok, 1]]
        return out

    def free_from(self, xy: np.ndarray, step: int) -> bool:
        """Whether every point is clear of the others from time step ``step`` on."""
        ij = np.rint((np.asarray(xy)[:, :2] - self.origin) / self.cell).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < self.shape[1])
        return bool(np.all(self.last[ij[ok, 0], ij[ok, 1]] < step))


def _min_distance(a: np.ndarray, b: np.ndarray) -> float:
    d = a[:, None, :] - b[None, :, :]
    return float(np.sqrt(np.min(np.einsum("ijk,ijk->ij", d, d))))


_MAX_TRIES = 4     # combinations checked per step before the always-valid fallback
_TERMINAL_M = 0.3  # within this distance of the end a braking MAV stops exactly there


def _step(s: float, v: float, acc: float, dt: float, length: float) -> tuple[float, float]:
    """Constant acceleration for one step (stopping, not reversing, if the speed hits 0)."""
    v_new = v + acc * dt
    if v_new < 0.0:
        s_new = s + (v * v / (-2.0 * acc) if acc < 0.0 else 0.0)
        v_new = 0.0
    else:
        s_new = s + 0.5 * (v + v_new) * dt
    if s_new >= length - 1e-12:
        return length, 0.0
    return s_new, v_new


def _completion_exists(wait_lo: np.ndarray, wait_hi: np.ndarray, sweep_lo: np.ndarray,
                       sweep_hi: np.ndarray, ends: np.ndarray, window: float,
                       perms: list[tuple[int, ...]]) -> bool:
    """Whether the MAVs can finish one at a time inside the window.

    MAV j, while waiting, is somewhere in the bearings ``[wait_lo[j], wait_hi[j]]`` (its
    braking stretch: wherever it stops); flying the rest of its path it covers
    ``[sweep_lo[j], sweep_hi[j]]``; once done it sits at ``ends[j]``. A phase is
    admissible when every pair of *different* MAVs fits in the window (a MAV's own
    range never has to). Braking shrinks every interval, so a state that passes keeps
    passing while everyone brakes. ``perms`` is tried in order and the one that worked
    moves to the front.
    """
    wl, wh = wait_lo.tolist(), wait_hi.tolist()
    sl, sh, en = sweep_lo.tolist(), sweep_hi.tolist(), ends.tolist()
    k = len(en)
    for n_p, perm in enumerate(perms):
        lo_w, hi_w = list(wl), list(wh)
        ok = True
        for j in perm:
            # pairs among the waiting/finished MAVs, and the flying one against each
            for q in range(k):
                if q == j:
                    continue
                if sh[j] - lo_w[q] > window or hi_w[q] - sl[j] > window:
                    ok = False
                    break
                for r in range(q + 1, k):
                    if r != j and (hi_w[q] - lo_w[r] > window or hi_w[r] - lo_w[q] > window):
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
            lo_w[j] = hi_w[j] = en[j]
        if ok:
            if n_p:
                perms.insert(0, perms.pop(n_p))
            return True
    return False


def _pairwise_fit(lo: np.ndarray, hi: np.ndarray, window: float) -> np.ndarray:
    """Per row of ``(C, K)`` intervals: every pair of different MAVs fits in the window."""
    k = lo.shape[1]
    if k < 2:
        return np.ones(lo.shape[0], dtype=bool)
    diff = hi[:, :, None] - lo[:, None, :]          # (C, K, K): hi_j - lo_q
    diff[:, np.arange(k), np.arange(k)] = -np.inf
    return np.asarray(diff.max(axis=(1, 2)) <= window)


class _Track:
    """Plain-Python view of one path for the per-step loop (bisect, block min/max)."""

    block = 8

    def __init__(self, p: PathProfile) -> None:
        self.s: list[float] = p.s_m.tolist()
        self.v: list[float] = p.speed_m_s.tolist()
        self.vf: list[float] = p.free_speed_m_s.tolist()
        self.decel = p.decel_m_s2
        self.length = float(p.s_m[-1])
        b = p.bearing_rad
        n_blk = -(-b.shape[0] // self.block)
        pad = np.full(n_blk * self.block, np.nan)
        pad[:b.shape[0]] = b
        blocks = pad.reshape(n_blk, self.block)
        self.bmin: list[float] = np.nanmin(blocks, axis=1).tolist()
        self.bmax: list[float] = np.nanmax(blocks, axis=1).tolist()
        self.suf_lo: list[float] = np.minimum.accumulate(b[::-1])[::-1].tolist()
        self.suf_hi: list[float] = np.maximum.accumulate(b[::-1])[::-1].tolist()
        self.start = float(b[0])
        self.end = float(b[-1])
        self.xyz = p.xyz
        self.occ: np.ndarray | None = None  # per point: last step another tracker's MAV is near

    def points(self, q0: float, q1: float) -> np.ndarray:
        """Path points over [q0, q1] every ``_SEP_STRIDE`` samples, both ends included."""
        i0 = self.index(q0)
        i1 = self.index_up(q1)
        return np.concatenate([self.xyz[i0:i1:_SEP_STRIDE], self.xyz[i1:i1 + 1]])

    def index_up(self, q: float) -> int:
        return min(bisect.bisect_left(self.s, q), len(self.s) - 1)

    def speed(self, q: float) -> float:
        return 0.0 if q >= self.length else self._interp(self.v, q)

    def speed_free(self, q: float) -> float:
        return self.vf[-1] if q >= self.length else self._interp(self.vf, q)

    def _interp(self, vals: list[float], q: float) -> float:
        i = bisect.bisect_right(self.s, q) - 1
        if i < 0:
            return vals[0]
        s0, s1 = self.s[i], self.s[i + 1]
        w = (q - s0) / (s1 - s0) if s1 > s0 else 0.0
        return vals[i] + w * (vals[i + 1] - vals[i])

    def index(self, q: float) -> int:
        return max(bisect.bisect_right(self.s, q) - 1, 0)

    def stretch(self, q0: float, q1: float) -> tuple[float, float]:
        """Bearing bounds over [q0, q1] (whole blocks: conservative)."""
        i0 = self.index(q0)
        i1 = min(bisect.bisect_left(self.s, q1), len(self.s) - 1)
        b0, b1 = i0 // self.block, i1 // self.block + 1
        return min(self.bmin[b0:b1]), max(self.bmax[b0:b1])


def _prologue(paths: list[PathProfile], window_rad: float | None, hold_steps: int,
              sweep_sign: int, separation_m: float | None, occupancy: Occupancy | None
              ) -> tuple[list[_Track], list[float], np.ndarray, np.ndarray,
                         list[tuple[int, ...]], float, float | None]:
    """The per-MAV views and the start tests shared by both step loops (raises
    ``PlanningError`` when the MAVs cannot start)."""
    k = len(paths)
    tracks = [_Track(p) for p in paths]
    if occupancy is not None:
        for tr in tracks:
            tr.occ = occupancy.last_at(tr.xyz)
    lengths = [t.length for t in tracks]
    combos = np.array(list(itertools.product(range(3), repeat=k)), dtype=np.int64)
    rows = np.arange(k)
    ends = np.array([t.end for t in tracks])
    perms = list(itertools.permutations(range(k)))
    sig = float(sweep_sign)
    sep = None if separation_m is None else float(separation_m) + _SEP_SLACK_M
    if window_rad is not None and not sweep_sign:
        b0 = np.array([t.start for t in tracks])
        if not _completion_exists(b0, b0, np.array([t.suf_lo[0] for t in tracks]),
                                  np.array([t.suf_hi[0] for t in tracks]), ends, window_rad, perms):
            raise PlanningError("no order in which the MAVs, one at a time, stay inside the FoV window")
    if window_rad is not None and sweep_sign and k > 1:
        b0 = sig * np.array([t.start for t in tracks])
        ahead = np.array([sig * (t.suf_lo[0] if sig > 0 else t.suf_hi[0]) for t in tracks])
        gap = b0[:, None] - ahead[None, :]
        gap[rows, rows] = -np.inf
        if float(gap.max()) > window_rad:
            raise PlanningError("the MAVs' sweeps do not start within the FoV window of each other "
                                f"({float(gap.max()):.3f} > {window_rad:.3f} rad)")
    if sep is not None:
        p0 = [t.xyz[0] for t in tracks]
        for j in range(k):
            for q in range(j + 1, k):
                if float(np.linalg.norm(p0[j] - p0[q])) < sep:
                    raise PlanningError(f"two MAVs start closer than {separation_m:g} m (+ margin)")
        if occupancy is not None and not all(
                occupancy.free_from(t.xyz[:1], hold_steps) for t in tracks):
            raise PlanningError("a MAV starts where a MAV of another tracker will come")
    return tracks, lengths, combos, ends, perms, sig, sep


def advance_jointly(paths: list[PathProfile], *, dt_s: float, accel_m_s2: float,
                    window_rad: float | None, max_steps: int,
                    hold_steps: int = 0, sweep_sign: int = 0,
                    separation_m: float | None = None,
                    occupancy: Occupancy | None = None,
                    priority: list[int] | None = None,
                    bearing_order: list[int] | None = None,
                    order_gap_rad: float = 0.0) -> JointMotion:
    """Integrate the MAVs of one tracker on a grid of step ``dt_s`` (see module doc and
    :func:`advance_jointly_python`, the reference of the same rules). The step loop is
    the compiled kernel of ``covis.planning._timing_jit`` (numba, one thread)."""
    from covis.planning import _timing_jit as jit

    k = len(paths)
    tracks, lengths, combos, ends, perms, sig, sep = _prologue(
        paths, window_rad, hold_steps, sweep_sign, separation_m, occupancy)
    n_pts = np.array([p.s_m.shape[0] for p in paths], dtype=np.int64)
    off = np.r_[0, np.cumsum(n_pts)].astype(np.int64)
    n_blk = np.array([len(t.bmin) for t in tracks], dtype=np.int64)
    boff = np.r_[0, np.cumsum(n_blk)].astype(np.int64)

    def cat(vals: list[np.ndarray], dtype: type = np.float64) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate(vals), dtype=dtype)

    occ = (cat([t.occ for t in tracks if t.occ is not None], np.int64) if occupancy is not None
           else np.zeros(int(off[-1]), dtype=np.int64))
    a = float(accel_m_s2)
    step_top = np.array([max(float(np.max(p.speed_m_s)), 1e-9) * dt_s * (1.0 + 1e-9) + 1e-12
                         for p in paths])
    n_rows = hold_steps + 1 + max_steps
    hist_s = np.empty((n_rows, k))
    hist_v = np.empty((n_rows, k))
    status, used = jit.advance_kernel(
        cat([p.s_m for p in paths]), cat([p.speed_m_s for p in paths]),
        cat([p.free_speed_m_s for p in paths]), cat([np.asarray(t.suf_lo) for t in tracks]),
        cat([np.asarray(t.suf_hi) for t in tracks]),
        np.ascontiguousarray(np.vstack([p.xyz for p in paths]), dtype=np.float64), occ,
        off, cat([np.asarray(t.bmin) for t in tracks]), cat([np.asarray(t.bmax) for t in tracks]),
        boff, np.array([p.decel_m_s2 for p in paths], dtype=np.float64),
        np.array(lengths, dtype=np.float64), step_top, np.asarray(ends, dtype=np.float64),
        np.asarray(priority if priority is not None else [0] * k, dtype=np.int64),
        priority is not None and sep is not None,
        np.asarray(bearing_order if bearing_order is not None else [0] * k, dtype=np.int64),
        float(order_gap_rad) if bearing_order is not None else 0.0, combos,
        np.array(perms, dtype=np.int64).reshape(len(perms), k), float(dt_s), a,
        float(window_rad) if window_rad is not None else 0.0, window_rad is not None, sig,
        float(sep) if sep is not None else 0.0, sep is not None, occupancy is not None,
        occupancy.release if occupancy is not None else -1, int(hold_steps), int(max_steps),
        hist_s, hist_v)
    s_hist, v_hist = hist_s[:used], hist_v[:used]
    s, v = s_hist[-1], v_hist[-1]
    done = [bool(s[j] >= lengths[j] and v[j] == 0.0) for j in range(k)]
    if status == jit.STEP_LIMIT:
        raise PlanningError("step limit reached before every MAV arrived")
    if status == jit.BLOCKED:
        pos = np.array([tracks[q].xyz[tracks[q].index(float(s[q]))] for q in range(k)])
        blockers = tuple(j for j in range(k) if done[j] and any(
            not done[q] and float(np.linalg.norm(tracks[j].xyz[-1] - pos[q])) < sep + 2.0
            for q in range(k))) if sep is not None else ()
        raise BlockedError("the MAVs block each other (no admissible motion; "
                           f"{sum(done)} of {k} arrived)", finished=blockers, positions=pos)
    return JointMotion(s_hist.copy(), v_hist.copy(), status == jit.FINISHED or all(done))


def advance_jointly_python(paths: list[PathProfile], *, dt_s: float, accel_m_s2: float,
                           window_rad: float | None, max_steps: int,
                           hold_steps: int = 0, sweep_sign: int = 0,
                           separation_m: float | None = None,
                           occupancy: Occupancy | None = None,
                           priority: list[int] | None = None,
                           bearing_order: list[int] | None = None,
                           order_gap_rad: float = 0.0) -> JointMotion:
    """Integrate the MAVs of one tracker on a grid of step ``dt_s`` (see module doc):
    the pure-Python step loop, the reference of the compiled :func:`advance_jointly`.

    ``hold_steps`` leading steps keep every MAV at rest (the tracker turns first).

    ``sweep_sign`` (+1 counter-clockwise, -1 clockwise; 0: off) replaces the "finish one
    at a time" look-ahead by the sweep invariant: every MAV's braking stretch stays
    within the window of every *other* MAV's lowest bearing still ahead on its path
    (in the sweep direction). Braking keeps it, so the MAVs never leave the window;
    with paths ordered by bearing the laggard can always move.

    ``separation_m``: the stretch each MAV may cover (from where it is, through this
    step, to rest if it brakes next) stays that far from every other MAV's; with
    ``occupancy`` also from the already timed MAVs of other trackers, now and later.

    ``priority`` (a rank per MAV, 0 first; with ``separation_m``): a MAV never lets its
    stretch come within the separation of the next ``_YIELD_AHEAD_M`` of path of a MAV
    ranked before it (unless it starts there), so that a waiting MAV never stops
    in the way of one ranked before it.

    ``bearing_order`` (a rank per MAV, 0 leading; with ``sweep_sign`` and
    ``order_gap_rad`` > 0): the MAVs keep that order in bearing, ``order_gap_rad`` apart:
    the furthest bearing (in the sweep direction) of each unfinished MAV's braking
    stretch stays ``order_gap_rad`` behind the lowest bearing still ahead on the path of
    the nearest unfinished MAV ranked before it, or no further than its previous
    stretch's (a MAV starting out of order waits until the one ahead has moved on; a
    finished MAV leaves the order). MAVs in one order, that far apart in bearing, never
    cross each other's way beyond a few metres from the tracker, and braking keeps the
    order, so "everyone brakes" stays admissible.

    Raises ``PlanningError`` if the MAVs cannot start (no admissible progress), block
    each other, or the step limit is reached.
    """
    k = len(paths)
    a = float(accel_m_s2)
    tracks, lengths, combos, ends, perms, sig, sep = _prologue(
        paths, window_rad, hold_steps, sweep_sign, separation_m, occupancy)
    rows = np.arange(k)
    s = [0.0] * k
    v = [0.0] * k
    hist_s = [list(s) for _ in range(hold_steps + 1)]
    hist_v = [list(v) for _ in range(hold_steps + 1)]
    opt_s = np.empty((k, 3))
    opt_v = np.empty((k, 3))
    lo = np.empty((k, 3))
    hi = np.empty((k, 3))
    sl = np.empty((k, 3))
    sh = np.empty((k, 3))
    reach = np.empty((k, 3))
    stuck = 0
    ordered = bool(order_gap_rad > 0.0 and bearing_order is not None and sweep_sign
                   and window_rad is not None and k > 1)
    # the stretch at rest at the start: the first bearing block
    top_prev = [t.bmax[0] if sig > 0 else -t.bmin[0] for t in tracks]
    # no MAV moves more than its top admissible speed times dt per step: a MAV that
    # cannot reach its end within the steps left means the step limit will be reached
    step_top = [max(float(np.max(p.speed_m_s)), 1e-9) * dt_s * (1.0 + 1e-9) + 1e-12
                for p in paths]
    for it in range(max_steps):
        step_index = len(hist_s) - 1
        done = [s[j] >= lengths[j] and v[j] == 0.0 for j in range(k)]
        if all(done):
            return JointMotion(np.array(hist_s), np.array(hist_v), True)
        left = max_steps - it - 1  # steps that can still be taken before the last check
        if any((lengths[j] - s[j]) > left * step_top[j] for j in range(k) if not done[j]):
            raise PlanningError("step limit reached before every MAV arrived")
        for j, t in enumerate(tracks):
            if done[j]:
                opt_s[j] = lengths[j]
                opt_v[j] = 0.0
                continue
            look = s[j] + v[j] * dt_s + 0.5 * a * dt_s * dt_s
            vt = min(t.speed(look), t.speed(s[j]))  # still at s during this step
            a_go = min(max((vt - v[j]) / dt_s, -a), a)
            rem = lengths[j] - s[j]
            if rem < _TERMINAL_M:
                if v[j] == 0.0 and rem <= 0.5 * a * dt_s * dt_s:
                    a_go = 2.0 * rem / (dt_s * dt_s)  # the last sliver in one step (|a| <= a/2)
                elif v[j] > 0.0 and v[j] * v[j] >= 0.9 * 2.0 * t.decel * rem:
                    # on the braking curve: stop exactly at the end (constant deceleration),
                    # or slow down more where the caps ask for it (a corner before the end)
                    vf = min(t.speed_free(look), t.speed_free(s[j]))
                    a_free = min(max((vf - v[j]) / dt_s, -a), a)
                    a_go = max(-a, min(a_free, -v[j] * v[j] / (2.0 * rem)))
            for o, acc in enumerate((a_go, min(0.0, a_go), -a)):
                opt_s[j, o], opt_v[j, o] = _step(s[j], v[j], acc, dt_s, lengths[j])
            if v[j] == 0.0 and rem <= 0.5 * a * dt_s * dt_s:
                opt_s[j, 0], opt_v[j, 0] = lengths[j], 0.0
        for j in range(k):
            for o in range(3):
                w = float(opt_v[j, o])
                reach[j, o] = min(float(opt_s[j, o]) + w * w / (2.0 * a) + w * dt_s, lengths[j])
        if window_rad is None and sep is None:
            choice = np.zeros(k, dtype=np.int64)
        else:
            safe = np.ones(combos.shape[0], dtype=bool)
            if window_rad is not None:
                for j, t in enumerate(tracks):
                    for o in range(3):
                        s_new = float(opt_s[j, o])
                        lo[j, o], hi[j, o] = t.stretch(s_new, float(reach[j, o]))
                        i0 = t.index(s_new)  # the rest of the path from the new position
                        sl[j, o], sh[j, o] = t.suf_lo[i0], t.suf_hi[i0]
                lo_c = lo[rows, combos]
                hi_c = hi[rows, combos]
                if sweep_sign:
                    top = hi_c if sig > 0 else -lo_c          # furthest bearing reachable
                    ahead = sl[rows, combos] if sig > 0 else -sh[rows, combos]
                    gap = top[:, :, None] - ahead[:, None, :]  # (C, K, K)
                    gap[:, rows, rows] = -np.inf
                    safe &= gap.max(axis=(1, 2)) <= window_rad if k > 1 else True
                    if ordered:
                        assert bearing_order is not None
                        tops = hi if sig > 0 else -lo
                        aheads = sl if sig > 0 else -sh
                        for j, q in enumerate(_predecessors(bearing_order, done)):
                            if q >= 0:
                                safe &= tops[j, combos[:, j]] <= np.maximum(
                                    aheads[q, combos[:, q]] - order_gap_rad, top_prev[j])
                else:
                    safe &= _pairwise_fit(lo_c, hi_c, window_rad)
            if sep is not None:
                safe &= _separation_ok(tracks, s, opt_s, reach, combos, sep, occupancy,
                                       step_index)
                if priority is not None:
                    safe &= _yield_ok(tracks, s, reach, combos, sep, priority, done)
            remaining = np.maximum(np.asarray(lengths) - np.asarray(s), 0.0) + 1e-3
            score = ((opt_s[rows, combos] - np.asarray(s)) * remaining).sum(axis=1)
            choice = None
            for n_try, c in enumerate(np.argsort(-np.where(safe, score, -np.inf), kind="stable")):
                if not safe[c] or n_try >= _MAX_TRIES:
                    break
                cc = combos[c]
                if sweep_sign or window_rad is None or _completion_exists(
                        lo_c[c], hi_c[c], sl[rows, cc], sh[rows, cc], ends, window_rad, perms):
                    choice = cc
                    break
            if choice is None:
                # the order that validated the current state stays valid if its first
                # unfinished MAV goes on and the others brake (if that keeps them apart)
                choice = np.full(k, 2, dtype=np.int64)
                lead = next((j for j in perms[0] if not done[j]), None)
                if lead is not None and not sweep_sign and window_rad is not None:
                    trial = choice.copy()
                    trial[lead] = 0
                    idx = int(np.flatnonzero(np.all(combos == trial, axis=1))[0])
                    if sep is None or safe[idx] or _separation_ok(
                            tracks, s, opt_s, reach, trial[None, :], sep, occupancy,
                            step_index)[0]:
                        choice = trial
        if ordered:
            assert choice is not None
            top_prev = [float(hi[j, int(choice[j])]) if sig > 0 else -float(lo[j, int(choice[j])])
                        for j in range(k)]
        new_s = opt_s[rows, choice].tolist()
        new_v = opt_v[rows, choice].tolist()
        if new_s == s and not any(new_v):
            stuck += 1
            # waiting for another tracker's MAV to pass is fine until it has passed for good
            patience = 2 if occupancy is None else max(_STUCK_STEPS, occupancy.release - step_index + 20)
            if stuck > patience:
                blockers = tuple(j for j in range(k) if done[j] and any(
                    not done[q] and float(np.linalg.norm(tracks[j].xyz[-1]
                                                         - tracks[q].xyz[tracks[q].index(s[q])]))
                    < sep + 2.0 for q in range(k))) if sep is not None else ()
                raise BlockedError("the MAVs block each other (no admissible motion; "
                                   f"{sum(done)} of {k} arrived)",
                                   finished=blockers,
                                   positions=np.array([tracks[q].xyz[tracks[q].index(s[q])]
                                                       for q in range(k)]))
        else:
            stuck = 0
        s, v = new_s, new_v
        hist_s.append(s)
        hist_v.append(v)
    done = [s[j] >= lengths[j] and v[j] == 0.0 for j in range(k)]
    return JointMotion(np.array(hist_s), np.array(hist_v), all(done))


def _predecessors(order: list[int], done: list[bool]) -> list[int]:
    """Per MAV: the nearest unfinished MAV ranked before it in ``order`` (-1: none, or
    the MAV itself is finished)."""
    k = len(order)
    out = []
    for j in range(k):
        ahead = [q for q in range(k) if q != j and not done[q] and order[q] < order[j]]
        out.append(-1 if done[j] or not ahead else max(ahead, key=lambda q: order[q]))
    return out


_YIELD_TOL_M = 0.015  # a sample or so of path: the 'comes no closer' test's slack
_YIELD_AHEAD_M = 15.0 # path ahead of a MAV that the MAVs ranked after it keep clear of


def _yield_ok(tracks: list[_Track], s: list[float], reach: np.ndarray, combos: np.ndarray,
              sep: float, priority: list[int], done: list[bool]) -> np.ndarray:
    """Per combination: every MAV's stretch keeps ``sep`` from the next ``_YIELD_AHEAD_M``
    of path of every unfinished MAV ranked before it (a MAV that close at its start is free
    to move: it can only get out of the way)."""
    k = len(tracks)
    ok = np.ones(combos.shape[0], dtype=bool)
    for q in range(k):
        if done[q]:
            continue
        ahead = tracks[q].points(s[q], min(s[q] + _YIELD_AHEAD_M, tracks[q].length))
        centre = ahead.mean(axis=0)
        radius = float(np.sqrt(np.max(np.einsum("ij,ij->i", ahead - centre, ahead - centre))))
        for j in range(k):
            if priority[j] <= priority[q]:
                continue
            here = tracks[j].xyz[tracks[j].index(s[j])]
            if float(np.linalg.norm(here - centre)) - radius - (float(reach[j].max()) - s[j]) > sep:
                continue  # the whole stretch is out of reach of that path (ball test)
            d_here = _min_distance(here[None, :], ahead)
            if d_here < sep:
                # already that close (from the start, or the other's path ahead came to
                # it): free to move as long as it comes no closer (out of the way)
                fit = np.array([_min_distance(tracks[j].xyz[tracks[j].index_up(float(reach[j, o]))][None, :],
                                              ahead) >= d_here - _YIELD_TOL_M for o in range(3)])
            else:
                fit = np.array([_min_distance(tracks[j].points(s[j], float(reach[j, o])), ahead) >= sep
                                for o in range(3)])
            if not fit.all():
                ok &= fit[combos[:, j]]
    return ok


def _separation_ok(tracks: list[_Track], s: list[float], opt_s: np.ndarray, reach: np.ndarray,
                   combos: np.ndarray, sep: float, occupancy: Occupancy | None,
                   step_index: int) -> np.ndarray:
    """Per combination: the stretches [s, reach] of every pair of MAVs stay ``sep`` apart
    and clear of the other trackers' MAVs from this step on. The stretches of one MAV's
    options are nested ("go" reaches farthest), so the widest pair decides first."""
    k = len(tracks)
    ok = np.ones(combos.shape[0], dtype=bool)
    pts: dict[tuple[int, int], np.ndarray] = {}

    def stretch(j: int, o: int) -> np.ndarray:
        if (j, o) not in pts:
            pts[(j, o)] = tracks[j].points(s[j], float(reach[j, o]))
        return pts[(j, o)]

    if occupancy is not None:
        for j, tr in enumerate(tracks):
            assert tr.occ is not None
            i0 = tr.index(s[j])
            free = np.array([int(tr.occ[i0:tr.index_up(float(reach[j, o])) + 1].max()) < step_index
                             for o in range(3)])
            if not free.all():
                ok &= free[combos[:, j]]
    for j in range(k):
        for q in range(j + 1, k):
            # quick test: far apart even at full reach
            gap = float(np.linalg.norm(tracks[j].xyz[tracks[j].index(s[j])]
                                       - tracks[q].xyz[tracks[q].index(s[q])]))
            span = (float(reach[j].max()) - s[j]) + (float(reach[q].max()) - s[q])
            if gap - span > sep + 0.05:
                continue
            if _min_distance(stretch(j, 0), stretch(q, 0)) >= sep:
                continue  # the widest stretches fit: every option does
            fit = np.array([[_min_distance(stretch(j, o), stretch(q, r)) >= sep
                             for r in range(3)] for o in range(3)])
            ok &= fit[combos[:, j], combos[:, q]]
    return ok
