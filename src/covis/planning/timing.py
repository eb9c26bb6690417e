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
from dataclasses import dataclass

import numpy as np

from covis.errors import PlanningError

__all__ = ["JointMotion", "PathProfile", "admissible_speed", "advance_jointly", "turn_caps"]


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
    float(np.max(np.diff(s_m)))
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


def admissible_speed(s_m: np.ndarray, caps: np.ndarray, *, decel_m_s2: float,
                     stop_at_end: bool = True) -> np.ndarray:
    """Backward pass: ``V(s) = min(cap(s), sqrt(V(s+)^2 + 2 b ds))``, ``V(end) = 0``
    (or the cap there, without ``stop_at_end``)."""
    v = np.asarray(caps, dtype=np.float64).copy()
    if stop_at_end:
        v[-1] = 0.0
    ds = np.diff(s_m)
    for i in range(v.shape[0] - 2, -1, -1):
        lim = np.sqrt(v[i + 1] ** 2 + 2.0 * decel_m_s2 * ds[i])
        if v[i] > lim:
            v[i] = lim
    return v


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


def advance_jointly(paths: list[PathProfile], *, dt_s: float, accel_m_s2: float,
                    window_rad: float | None, max_steps: int,
                    hold_steps: int = 0) -> JointMotion:
    """Integrate the MAVs of one tracker on a grid of step ``dt_s`` (see module doc).

    ``hold_steps`` leading steps keep every MAV at rest (the tracker turns first).
    Raises ``PlanningError`` if the MAVs cannot finish one at a time from the start
    (no admissible progress) or the step limit is reached.
    """
    k = len(paths)
    a = float(accel_m_s2)
    tracks = [_Track(p) for p in paths]
    lengths = [t.length for t in tracks]
    s = [0.0] * k
    v = [0.0] * k
    hist_s = [list(s) for _ in range(hold_steps + 1)]
    hist_v = [list(v) for _ in range(hold_steps + 1)]
    combos = np.array(list(itertools.product(range(3), repeat=k)), dtype=np.int64)
    rows = np.arange(k)
    ends = np.array([t.end for t in tracks])
    perms = list(itertools.permutations(range(k)))
    if window_rad is not None:
        b0 = np.array([t.start for t in tracks])
        if not _completion_exists(b0, b0, np.array([t.suf_lo[0] for t in tracks]),
                                  np.array([t.suf_hi[0] for t in tracks]), ends, window_rad, perms):
            raise PlanningError("no order in which the MAVs, one at a time, stay inside the FoV window")
    opt_s = np.empty((k, 3))
    opt_v = np.empty((k, 3))
    lo = np.empty((k, 3))
    hi = np.empty((k, 3))
    sl = np.empty((k, 3))
    sh = np.empty((k, 3))
    for _ in range(max_steps):
        done = [s[j] >= lengths[j] and v[j] == 0.0 for j in range(k)]
        if all(done):
            return JointMotion(np.array(hist_s), np.array(hist_v), True)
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
        if window_rad is None:
            choice = np.zeros(k, dtype=np.int64)
        else:
            for j, t in enumerate(tracks):
                for o in range(3):
                    q, w = float(opt_s[j, o]), float(opt_v[j, o])
                    lo[j, o], hi[j, o] = t.stretch(q, q + w * w / (2.0 * a) + w * dt_s)
                    i0 = t.index(q)  # the rest of the path from the new position
                    sl[j, o], sh[j, o] = t.suf_lo[i0], t.suf_hi[i0]
            lo_c = lo[rows, combos]
            hi_c = hi[rows, combos]
            safe = _pairwise_fit(lo_c, hi_c, window_rad)
            remaining = np.maximum(np.asarray(lengths) - np.asarray(s), 0.0) + 1e-3
            score = ((opt_s[rows, combos] - np.asarray(s)) * remaining).sum(axis=1)
            choice = None
            for n_try, c in enumerate(np.argsort(-np.where(safe, score, -np.inf), kind="stable")):
                if not safe[c] or n_try >= _MAX_TRIES:
                    break
                cc = combos[c]
                if _completion_exists(lo_c[c], hi_c[c], sl[rows, cc], sh[rows, cc], ends,
                                      window_rad, perms):
                    choice = cc
                    break
            if choice is None:
                # the order that validated the current state stays valid if its first
                # unfinished MAV goes on and the others brake
                lead = next((j for j in perms[0] if not done[j]), None)
                choice = np.full(k, 2, dtype=np.int64)
                if lead is not None:
                    choice[lead] = 0
        s = opt_s[rows, choice].tolist()
        v = opt_v[rows, choice].tolist()
        hist_s.append(s)
        hist_v.append(v)
    done = [s[j] >= lengths[j] and v[j] == 0.0 for j in range(k)]
    return JointMotion(np.array(hist_s), np.array(hist_v), all(done))
