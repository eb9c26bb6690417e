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
new state) all fit together inside an angular window ``window_rad``. Braking from an
admissible state keeps the stretches nested, so "everyone brakes" is always
admissible: the joint state never leaves the window (MAVs wait for each other) and
the tracker yaw, set to the middle of the MAVs' bearings, moves no faster than the
fastest bearing. Without a window (baseline) every MAV simply goes.

Tangential and lateral budgets split the acceleration so that
``|a| <= sqrt(a_t^2 + a_lat^2)``: with 0.8 and 0.6 of the limit the total is the limit.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from covis.errors import PlanningError

__all__ = ["JointMotion", "PathProfile", "admissible_speed", "advance_jointly", "turn_caps"]


@dataclass(frozen=True)
class PathProfile:
    """A path ready for timing: arc length, points, admissible speed, tracker bearing."""

    s_m: np.ndarray          # (n,) cumulative 3D arc length, s[0] = 0
    xyz: np.ndarray          # (n, 3)
    speed_m_s: np.ndarray    # (n,) admissible speed V(s) (0 at the end)
    bearing_rad: np.ndarray  # (n,) unwrapped bearing of each point seen from the tracker

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])


@dataclass(frozen=True)
class JointMotion:
    """Arc-length and speed histories of a tracker's MAVs on a common grid."""

    s_m: np.ndarray        # (T, K)
    v_m_s: np.ndarray      # (T, K)
    finished: bool


def turn_caps(xyz: np.ndarray, s_m: np.ndarray, *, dt_s: float, a_lat_m_s2: float,
              v_max_m_s: float, n_levels: int = 80) -> np.ndarray:
    """Speed cap per point: the finite-difference acceleration of the path flown at a
    constant speed ``v``, ``|P(s + v dt) - 2 P(s) + P(s - v dt)| / dt^2``, stays below
    ``a_lat``. On a circle of radius R this is ``v^2 / R``; at a kink of angle theta
    about ``v theta / dt`` (a corner is crossed almost at rest). The stencil is also
    centred half-way between vertices, and the cap is the largest speed level below which
    every level passes.
    """
    n = xyz.shape[0]
    if n < 3:
        return np.full(n, v_max_m_s)
    step = float(np.max(np.diff(s_m)))
    levels = np.geomspace(1e-3, v_max_m_s, n_levels)
    cap = np.full(n, levels[0])
    alive = np.ones(n, dtype=bool)

    t0 = (xyz[1] - xyz[0]) / max(s_m[1] - s_m[0], 1e-12)
    t1 = (xyz[-1] - xyz[-2]) / max(s_m[-1] - s_m[-2], 1e-12)

    def at(q: np.ndarray) -> np.ndarray:
        # straight extensions beyond both ends (the MAV is at rest there anyway)
        out = np.column_stack([np.interp(q, s_m, xyz[:, k]) for k in range(3)])
        before = q < s_m[0]
        after = q > s_m[-1]
        out[before] = xyz[0] + (q[before] - s_m[0])[:, None] * t0
        out[after] = xyz[-1] + (q[after] - s_m[-1])[:, None] * t1
        return out

    mids = np.r_[s_m[0], 0.5 * (s_m[:-1] + s_m[1:]), s_m[-1]]
    for v in levels:  # increasing speeds
        h = v * dt_s
        fd_c = np.linalg.norm(at(s_m + h) - 2.0 * xyz + at(s_m - h), axis=1)
        pm = at(mids)
        fd_m = np.linalg.norm(at(mids + h) - 2.0 * pm + at(mids - h), axis=1)
        # a sample between two vertices: the worse of the vertex and both half-way points
        acc = np.maximum(fd_c, np.maximum(fd_m[:-1], fd_m[1:])) / (dt_s * dt_s)
        alive &= acc <= a_lat_m_s2
        cap = np.where(alive, v, cap)
    return cap


def admissible_speed(s_m: np.ndarray, caps: np.ndarray, *, decel_m_s2: float) -> np.ndarray:
    """Backward pass: ``V(s) = min(cap(s), sqrt(V(s+)^2 + 2 b ds))`` with ``V(end) = 0``."""
    v = np.asarray(caps, dtype=np.float64).copy()
    v[-1] = 0.0
    ds = np.diff(s_m)
    for i in range(v.shape[0] - 2, -1, -1):
        lim = np.sqrt(v[i + 1] ** 2 + 2.0 * decel_m_s2 * ds[i])
        if v[i] > lim:
            v[i] = lim
    return v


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

    MAV j, while waiting, occupies the bearings ``[wait_lo[j], wait_hi[j]]`` (its braking
    stretch: wherever it stops); flying the rest of its path it covers
    ``[sweep_lo[j], sweep_hi[j]]``; once done it sits at ``ends[j]``. Braking shrinks
    both intervals, so a state that passes keeps passing while everyone brakes.
    """
    k = ends.shape[0]
    for perm in perms:
        lo_w = wait_lo.astype(np.float64).copy()
        hi_w = wait_hi.astype(np.float64).copy()
        ok = True
        for j in perm:
            others = np.arange(k) != j
            lo_j = min(float(sweep_lo[j]), float(lo_w[others].min(initial=np.inf)))
            hi_j = max(float(sweep_hi[j]), float(hi_w[others].max(initial=-np.inf)))
            if hi_j - lo_j > window:
                ok = False
                break
            lo_w[j] = hi_w[j] = ends[j]
        if ok:
            return True
    return False


def advance_jointly(paths: list[PathProfile], *, dt_s: float, accel_m_s2: float,
                    window_rad: float | None, max_steps: int,
                    hold_steps: int = 0) -> JointMotion:
    """Integrate the MAVs of one tracker on a grid of step ``dt_s`` (see module doc).

    ``hold_steps`` leading steps keep every MAV at rest (the tracker turns first).
    Raises ``PlanningError`` if the MAVs block each other for good (no admissible
    progress) or the step limit is reached.
    """
    k = len(paths)
    a = float(accel_m_s2)
    lengths = np.array([p.length_m for p in paths])
    s = np.zeros(k)
    v = np.zeros(k)
    hist_s = [s.copy() for _ in range(hold_steps + 1)]
    hist_v = [v.copy() for _ in range(hold_steps + 1)]
    combos = np.array(list(itertools.product(range(3), repeat=k)), dtype=np.int64)
    rows = np.arange(k)
    stuck = 0
    # suffix bearing bounds: what is left to fly from each path point on
    suf_lo = [np.minimum.accumulate(p.bearing_rad[::-1])[::-1] for p in paths]
    suf_hi = [np.maximum.accumulate(p.bearing_rad[::-1])[::-1] for p in paths]
    ends = np.array([p.bearing_rad[-1] for p in paths])
    bear = [p.bearing_rad for p in paths]
    perms = list(itertools.permutations(range(k)))
    if window_rad is not None and not _completion_exists(
            np.array([b[0] for b in bear]), np.array([b[0] for b in bear]),
            np.array([x[0] for x in suf_lo]), np.array([x[0] for x in suf_hi]), ends,
            window_rad, perms):
        raise PlanningError("no order in which the MAVs, one at a time, stay inside the FoV window")
    for _ in range(max_steps):
        done = (s >= lengths) & (v == 0.0)
        if np.all(done):
            return JointMotion(np.array(hist_s), np.array(hist_v), True)
        opt_s = np.empty((k, 3))
        opt_v = np.empty((k, 3))
        for j, p in enumerate(paths):
            if done[j]:
                opt_s[j] = lengths[j]
                opt_v[j] = 0.0
                continue
            look = s[j] + v[j] * dt_s + 0.5 * a * dt_s * dt_s
            vt = float(np.interp(look, p.s_m, p.speed_m_s)) if look < lengths[j] else 0.0
            vt = min(vt, float(np.interp(s[j], p.s_m, p.speed_m_s)))  # still at s this step
            a_go = float(np.clip((vt - v[j]) / dt_s, -a, a))
            rem = lengths[j] - s[j]
            if a_go < 0.0 and v[j] > 0.0 and rem < _TERMINAL_M:
                a_go = -min(a, v[j] * v[j] / (2.0 * rem))  # stop exactly at the end
            for o, acc in enumerate((a_go, min(0.0, a_go), -a)):
                opt_s[j, o], opt_v[j, o] = _step(s[j], v[j], acc, dt_s, lengths[j])
        if window_rad is None:
            choice = np.zeros(k, dtype=np.int64)
        else:
            lo = np.empty((k, 3))
            hi = np.empty((k, 3))
            stop_idx = np.empty((k, 3), dtype=np.int64)
            for j, p in enumerate(paths):
                for o in range(3):
                    stop = opt_s[j, o] + opt_v[j, o] ** 2 / (2.0 * a) + opt_v[j, o] * dt_s
                    i0 = max(int(np.searchsorted(p.s_m, opt_s[j, o], side="right")) - 1, 0)
                    i1 = int(np.searchsorted(p.s_m, stop, side="left")) + 1
                    seg = p.bearing_rad[i0:i1]
                    lo[j, o] = seg.min()
                    hi[j, o] = seg.max()
                    stop_idx[j, o] = i0  # the rest of the path from the new position
            lo_c = lo[rows, combos]
            hi_c = hi[rows, combos]
            safe = hi_c.max(axis=1) - lo_c.min(axis=1) <= window_rad
            remaining = np.maximum(lengths - s, 0.0) + 1e-3
            score = ((opt_s[rows, combos] - s) * remaining).sum(axis=1)
            choice = None
            for c in np.argsort(-np.where(safe, score, -np.inf), kind="stable"):
                if not safe[c]:
                    break
                idx = stop_idx[rows, combos[c]]
                if _completion_exists(lo_c[c], hi_c[c], np.array([suf_lo[j][idx[j]] for j in rows]),
                                      np.array([suf_hi[j][idx[j]] for j in rows]), ends,
                                      window_rad, perms):
                    choice = combos[c]
                    break
            if choice is None:
                raise PlanningError("MAVs of one tracker cannot all finish inside the FoV window "
                                    "from their positions (no admissible ordering)")
        s_next = opt_s[rows, choice]
        v_next = opt_v[rows, choice]
        if np.all(s_next == s) and np.all(v_next == 0.0) and np.all(v == 0.0):
            stuck += 1
            if stuck > 2:
                raise PlanningError("MAVs of one tracker block each other: no admissible progress")
        else:
            stuck = 0
        s, v = s_next, v_next
        hist_s.append(s.copy())
        hist_v.append(v.copy())
    done = (s >= lengths) & (v == 0.0)
    return JointMotion(np.array(hist_s), np.array(hist_v), bool(np.all(done)))
