"""Yaw offsets of the robots' odometry frames in the common frame, from UWB + VIO motion.

Every robot's VIO reports its pose in its own odometry frame (its start pose, gravity
aligned). The common frame is the origin UGV's odometry frame, so that robot's offset
is zero by definition; every other robot's yaw offset psi is unknown until the robot
moves. With g_k the localizer's planar position of the robot (common frame) and v_k its
planar VIO position at the same epoch, sampled every ``sample_period_s``:

    g_k ~ R(psi) (v_k - omega J w_k) + t + beta l_k,   w_k = sum_{j<=k} (t_j - t_ref) dv_j

with l_k the robot's VIO path length since it started and beta the VIO's translation
drift per metre travelled (a 2-vector: the drift runs along a direction that wanders
only slowly, ``sim.vio``'s model and a real odometry's): without that term the drift
(1% of the distance, 0.3 m over a 30 m flight) reads as a rotation of up to about half a
degree. omega is the VIO's yaw drift rate: the odometry integrates each step dv_j
along its own heading, which has drifted by omega (t_j - t_ref) against the heading at
the newest sample t_ref (J the 90-degree rotation; first order in the drift), so psi is
the offset *now* and follows the drift. The fit is linear in (a, b, beta, c, d) with
R(psi) = [[a, -b], [b, a]] and (c, d) = -omega (a, b) after the weighted centroids are
removed; beta gets a zero-mean prior of 1-sigma ``vio_drift_fraction`` (0: no drift
term, the plain Procrustes fit), (c, d) one of ``vio_yaw_rate_sigma_rad_s`` (0: no
yaw-rate term). It is iteratively reweighted (Huber, ``robust_huber_sigmas`` on each
sample's planar residual): a stretch whose position blocked (NLOS) ranges pull off
counts less. Then

    psi_m = atan2(b, a),  sigma_m^2 = c^2 (a^2 C_bb + b^2 C_aa - 2 a b C_ab) / (a^2 + b^2)^2
            + sigma_f^2

with C the inverse of the fit's normal matrix (the noise across the motion).

Each sample is weighted by the localizer's predicted accuracy of the node then (its
CRLB floored at ``position_sigma_floor_m``: w_k = 1 / sigma_k^2), so a stretch where its
realization is weak (a MAV beyond every other node) counts less; c is the larger of 1
and the fit's weighted RMS residual per axis in units of sigma_k, times
``correlation_inflation`` (the localizer's positions are smoothed over a few epochs, so
neighbouring samples are not independent), and sigma_f the common frame's own
orientation uncertainty (the fit is against it): from the lidar orientation's geometry
once the mission knows it (:meth:`FrameOffsets.set_frame_sigma`), ``frame_sigma_rad``
before. A surveyed launch heading (psi_0, sigma_0), if given, is fused as a prior:

    w = sigma_0^2 / (sigma_0^2 + sigma_m^2),  psi = psi_0 + w wrap(psi_m - psi_0),
    sigma^2 = sigma_0^2 sigma_m^2 / (sigma_0^2 + sigma_m^2) + (r t)^2

The last term is the VIO's yaw drift since its start (rate ``r``, the odometry's
specification): the heading a pose gets is the VIO's yaw plus the offset, and that yaw
has drifted by up to r t at time t (when the odometry integrates its positions with its
own heading, the fit follows part of it; r t bounds both). t counts from
:meth:`FrameOffsets.start` (the mission's first epoch; else the first update), so absolute
stamps (a recording's 1.7e9 s) do not count as drift time. The origin UGV's heading drifts the same way (sigma = r t; its
offset is zero by definition).

The common frame is the origin UGV's *first* odometry frame: it stays where it is when
that robot's odometry restarts (its process started again, :meth:`FrameOffsets.watch`).
From then on the origin's new odometry frame has an offset to the common frame like
any other robot's, unknown until its motion against its UWB positions (which the rest
of the team, whose offsets are known, keeps in the common frame) gives it, by the same
fit, without a prior (the survey was its first start's). Before the common frame is
fixed (the first :meth:`FrameOffsets.update`, once oriented) an origin restart only
moves the frame's definition to its new odometry frame.

A robot's offset is *known* once sigma is below ``known_sigma_rad`` (latched); before
that the mission publishes no pose for it. Only the last ``window_samples`` samples are
kept (the VIO yaw drifts slowly, so the offset is not quite constant).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.localization import VioSample
from covis.rotations import wrap_angle, wxyz_to_yaw

__all__ = ["FrameConfig", "FrameOffset", "FrameOffsets"]


class FrameConfig(BaseModel):
    """Sampling and noise model of the frame-offset fit."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sample_period_s: float = Field(default=0.5, gt=0.0)
    window_samples: int = Field(default=240, ge=3)
    position_sigma_floor_m: float = Field(default=0.05, gt=0.0)
    correlation_inflation: float = Field(default=2.0, ge=1.0)
    frame_sigma_rad: float = Field(default=0.0087, ge=0.0)
    """The common frame's own orientation uncertainty (about 0.5 degrees from the lidar
    orientation), added in quadrature to the motion fit: the fit is against it."""
    min_samples: int = Field(default=4, ge=3)
    vio_drift_fraction: float = Field(default=0.02, ge=0.0)
    """1-sigma prior of the VIO's translation drift per metre travelled, per axis (the
    fit's drift term; generous against the 1% specification). 0: no drift term."""
    vio_yaw_drift_rad_s: float = Field(default=math.radians(0.5) / 60.0, ge=0.0)
    """The odometry's yaw drift rate (specification; 0.5 degrees per minute)."""
    vio_yaw_rate_sigma_rad_s: float = Field(default=0.0, ge=0.0)
    """1-sigma prior of the fit's yaw-rate term (the odometry integrates its positions
    along its drifting heading; e.g. radians(1) / 60, generous against the 0.5 degrees
    per minute specification). 0 (default): no yaw-rate term, a constant offset over the
    window. Off by default: in the closed-loop demo (seeds 0 and 1) the term's extra
    freedom follows the localizer's correlated position errors more than the drift and
    the final heading error grew (1.3 / 1.2 to 1.5 / 1.8 degrees on seed 1); on exact
    positions it tracks the drift (tests/mission/test_mission_frames.py)."""
    robust_iterations: int = Field(default=3, ge=0)
    """Reweighting passes of the fit (0: plain weighted least squares)."""
    robust_huber_sigmas: float = Field(default=3.0, gt=0.0)
    """Huber threshold on a sample's planar residual, in its sigma times the fit's robust
    scale: beyond it the sample's weight falls as 1 / residual."""
    restart_gap_s: float = Field(default=2.0, gt=0.0)
    """A robot whose VIO samples resume after a gap longer than this (s) may have
    restarted its odometry at a new origin (its process killed and started again): its
    samples are dropped and its offset is estimated again from motion, without the
    launch-heading prior (that was its first start's); unknown, so no pose, until then
    (:meth:`FrameOffsets.watch`)."""
    restart_jump_m: float = Field(default=1.0, gt=0.0)
    restart_speed_m_s: float = Field(default=5.0, gt=0.0)
    """A VIO position that moves more than ``restart_jump_m`` plus this speed times the
    time since the robot's previous sample (planar) restarted too (an odometry started
    again at a new origin within ``restart_gap_s``: its reading jumps back to its origin)."""
    restart_yaw_jump_rad: float = Field(default=0.35, gt=0.0)
    restart_yaw_rate_rad_s: float = Field(default=2.0, gt=0.0)
    """Likewise a VIO heading that turns more than ``restart_yaw_jump_rad`` plus this rate
    times the time since the previous sample (a robot restarted where it stood, turned)."""


@dataclass(frozen=True)
class FrameOffset:
    """A robot's odometry-frame yaw in the common frame (rad) and its 1-sigma (rad).

    ``yaw_rad`` is None and ``sigma_rad`` infinite while nothing is known; ``source`` is
    ``origin`` (zero by definition), ``prior`` (survey only), ``motion`` or
    ``prior+motion``; ``t_known_s`` the time it became known (None: not yet).
    """

    yaw_rad: float | None
    sigma_rad: float
    known: bool
    source: str
    n_samples: int = 0
    t_known_s: float | None = None
    restarts: int = 0
    """How often the robot's odometry restarted (:meth:`FrameOffsets.watch`): each time
    the offset is estimated anew."""


@dataclass
class _Track:
    v: list[np.ndarray] = field(default_factory=list)
    g: list[np.ndarray] = field(default_factory=list)
    s: list[float] = field(default_factory=list)
    path: list[float] = field(default_factory=list)   # VIO path length at each sample
    moment: list[np.ndarray] = field(default_factory=list)   # sum of t_j dv_j at each sample
    t: list[float] = field(default_factory=list)       # each sample's time
    path_m: float = 0.0
    moment_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    v_prev: np.ndarray | None = None
    t_last: float = -math.inf
    t_known: float | None = None
    restarts: int = 0


class FrameOffsets:
    """Online estimate of every robot's frame offset (see the module docstring)."""

    def __init__(self, robots: Sequence[str], origin: str, *,
                 priors_rad: Mapping[str, float] | None = None,
                 prior_sigma_rad: float = math.radians(5.0),
                 prior_sigmas_rad: Mapping[str, float] | None = None,
                 known_sigma_rad: float = math.radians(3.0),
                 config: FrameConfig | None = None) -> None:
        self.robots = tuple(robots)
        self.origin = origin
        self.priors = dict(priors_rad or {})
        self.prior_sigma = float(prior_sigma_rad)
        self.prior_sigmas = dict(prior_sigmas_rad or {})   # per robot, over prior_sigma
        self.known_sigma = float(known_sigma_rad)
        self.config = config or FrameConfig()
        self._tracks = {r: _Track() for r in self.robots if r != origin}
        self._fixed = False             # the common frame is fixed (the first update)
        self._origin_restarts = 0       # the origin's, before the frame was fixed
        self._cache: dict[str, FrameOffset] = {}
        self._frame_sigma = self.config.frame_sigma_rad
        self._t_now = 0.0
        self._t_start: float | None = None    # the first update's time: drift counts from it
        self._t_vio: dict[str, tuple[float, VioSample]] = {}   # robot -> its last VIO sample

    def start(self, t_s: float) -> None:
        """The time the odometry started (the VIO yaw drift counts from it); the first
        call wins."""
        if self._t_start is None:
            self._t_start = float(t_s)
            self._cache.clear()

    def set_frame_sigma(self, sigma_rad: float) -> None:
        """The common frame's orientation uncertainty (rad), once the orientation is known."""
        self._frame_sigma = float(sigma_rad)
        self._cache.clear()

    def rotate_frame(self, delta_rad: float, pivot_xy: np.ndarray) -> None:
        """The common frame was re-oriented: positions in it move by the rotation of
        ``delta_rad`` about ``pivot_xy`` (the localizer's lidar refinement). The samples
        already taken move with it, so every offset turns by ``delta_rad`` at once
        instead of over the window."""
        c, s = math.cos(delta_rad), math.sin(delta_rad)
        R = np.array([[c, -s], [s, c]])
        p = np.asarray(pivot_xy, dtype=np.float64)[:2]
        for tr in self._tracks.values():
            tr.g = [R @ (g - p) + p for g in tr.g]
        self._cache.clear()

    def watch(self, t_s: float, vio: Mapping[str, VioSample]) -> tuple[str, ...]:
        """Every epoch (oriented or not): the robots whose VIO samples resume after more
        than ``restart_gap_s`` without any, or jump further or turn faster than a robot
        moves (``restart_*``), are taken to have restarted their odometry at a new
        origin (:meth:`restart`; the origin UGV too); returns them."""
        restarted = []
        for r in self.robots:
            s = vio.get(r)
            if s is None:
                continue
            seen = self._t_vio.get(r)
            if seen is not None and self._restarted(t_s - seen[0], seen[1], s):
                self.restart(r)
                restarted.append(r)
            self._t_vio[r] = (float(t_s), s)
        return tuple(restarted)

    def _restarted(self, dt: float, prev: VioSample, now: VioSample) -> bool:
        cfg = self.config
        if dt > cfg.restart_gap_s:
            return True
        step = np.asarray(now.position_xyz, dtype=np.float64)[:2] - np.asarray(
            prev.position_xyz, dtype=np.float64)[:2]
        if float(np.hypot(*step)) > cfg.restart_jump_m + cfg.restart_speed_m_s * dt:
            return True
        turn = wrap_angle(wxyz_to_yaw(np.asarray(now.orientation_wxyz, dtype=np.float64))
                          - wxyz_to_yaw(np.asarray(prev.orientation_wxyz, dtype=np.float64)))
        return abs(float(turn)) > cfg.restart_yaw_jump_rad + cfg.restart_yaw_rate_rad_s * dt

    def restart(self, robot: str) -> None:
        """``robot``'s odometry restarted at a new origin: forget its samples (they are
        in the old frame) and its launch-heading prior; its offset is unknown until its
        motion gives it again. The origin UGV's new odometry frame is no longer the
        common frame (that stays its first one): its offset is estimated from here on as
        any robot's."""
        old = self._tracks.get(robot)
        if old is None and not self._fixed:     # the origin, before the frame is fixed
            self._origin_restarts += 1
            self._cache.pop(robot, None)
            return
        self._tracks[robot] = _Track(
            restarts=(old.restarts if old is not None else self._origin_restarts) + 1)
        self.priors.pop(robot, None)
        self._cache.pop(robot, None)

    def update(self, t_s: float, positions_xy: Mapping[str, np.ndarray],
               vio: Mapping[str, VioSample], crlb_m: Mapping[str, float] | None) -> None:
        """Add a sample per robot (``positions_xy`` in the common frame: call only once
        the realization is oriented)."""
        cfg = self.config
        self.start(t_s)
        self._fixed = True
        if t_s > self._t_now:
            self._t_now = float(t_s)
            self._cache.clear()
        for r, tr in self._tracks.items():
            g, s = positions_xy.get(r), vio.get(r)
            if s is not None:   # the VIO path length, from every epoch's VIO position
                v_now = np.asarray(s.position_xyz, dtype=np.float64)[:2]
                if tr.v_prev is not None:
                    tr.path_m += float(np.linalg.norm(v_now - tr.v_prev))
                    tr.moment_xy = tr.moment_xy + self._drift_time_s() * (v_now - tr.v_prev)
                tr.v_prev = v_now.copy()
            if g is None or s is None or t_s - tr.t_last < cfg.sample_period_s - 1e-9:
                continue
            c = (crlb_m or {}).get(r)
            sig = max(cfg.position_sigma_floor_m,
                      float(c) if c is not None and math.isfinite(c) else 0.0)
            tr.v.append(np.asarray(s.position_xyz, dtype=np.float64)[:2].copy())
            tr.g.append(np.asarray(g, dtype=np.float64)[:2].copy())
            tr.s.append(sig)
            tr.path.append(tr.path_m)
            tr.moment.append(tr.moment_xy.copy())
            tr.t.append(self._drift_time_s())
            for lst in (tr.v, tr.g, tr.s, tr.path, tr.moment, tr.t):
                del lst[:-cfg.window_samples]
            tr.t_last = t_s
            self._cache.pop(r, None)
            est = self.offset(r)
            if est.known and tr.t_known is None:
                tr.t_known = t_s
                self._cache.pop(r, None)

    def offset(self, robot: str) -> FrameOffset:
        """The current estimate for ``robot``."""
        rate = self.config.vio_yaw_drift_rad_s
        if robot == self.origin and robot not in self._tracks:   # the frame's definition
            return FrameOffset(0.0, rate * self._drift_time_s(), True, "origin", 0, 0.0,
                               self._origin_restarts)
        hit = self._cache.get(robot)
        if hit is not None:
            return hit
        tr = self._tracks[robot]
        prior = self.priors.get(robot)
        psi, var, src = (None, math.inf, "none") if prior is None else (
            float(prior), self.prior_sigmas.get(robot, self.prior_sigma)**2, "prior")
        fit = _fit(tr, self.config)
        if fit is not None:
            psi_m, var_m = fit
            var_m += self._frame_sigma**2
            if psi is None:
                psi, var, src = psi_m, var_m, "motion"
            else:
                w = var / (var + var_m)
                psi = float(wrap_angle(psi + w * float(wrap_angle(psi_m - psi))))
                var, src = var * var_m / (var + var_m), "prior+motion"
        sigma = math.sqrt(var + (rate * self._drift_time_s())**2)
        known = tr.t_known is not None or sigma <= self.known_sigma
        out = FrameOffset(psi, sigma, known and psi is not None, src, len(tr.v), tr.t_known,
                          tr.restarts)
        self._cache[robot] = out
        return out

    def _drift_time_s(self) -> float:
        """Time since the first update (0 before it)."""
        return 0.0 if self._t_start is None else max(self._t_now - self._t_start, 0.0)

    def offsets(self) -> dict[str, FrameOffset]:
        return {r: self.offset(r) for r in self.robots}


_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))   # median of a unit 2D residual's norm


def _fit(tr: _Track, cfg: FrameConfig) -> tuple[float, float] | None:
    """(psi_m, sigma_m^2) of the planar fit with the VIO drift and yaw-rate terms (see
    the module docstring), None with too few samples or no motion."""
    if len(tr.v) < cfg.min_samples:
        return None
    V, G = np.array(tr.v), np.array(tr.g)
    # each sample weighted by its position's predicted accuracy (1 / sigma_k^2)
    w = 1.0 / np.square(np.asarray(tr.s, dtype=np.float64))
    w_sum = float(w.sum())

    def centred(X: np.ndarray) -> np.ndarray:
        return np.asarray(X - (w[:, None] * X).sum(axis=0) / w_sum)

    Vc, Gc = centred(V), centred(G)
    if float(np.sum(Vc**2)) < 1e-9:
        return None
    drift = cfg.vio_drift_fraction > 0.0
    spin = cfg.vio_yaw_rate_sigma_rad_s > 0.0
    n = len(tr.v)
    cols = 2 + (2 if drift else 0) + (2 if spin else 0)
    # rows (x then y of each sample): g'_x = a v'_x - b v'_y + beta_x l' + c z'_x - d z'_y
    #                                  g'_y = b v'_x + a v'_y + beta_y l' + d z'_x + c z'_y
    A = np.zeros((2 * n, cols))
    A[0::2, 0], A[0::2, 1] = Vc[:, 0], -Vc[:, 1]
    A[1::2, 0], A[1::2, 1] = Vc[:, 1], Vc[:, 0]
    prior = np.zeros(cols)
    k = 2
    if drift:
        L = np.asarray(tr.path, dtype=np.float64)
        Lc = L - float(np.sum(w * L)) / w_sum
        A[0::2, k], A[1::2, k + 1] = Lc, Lc
        prior[k:k + 2] = 1.0 / cfg.vio_drift_fraction**2
        k += 2
    if spin:
        # the yaw-rate term: z_k = J sum_j (t_j - t_ref) dv_j, t_ref the newest sample
        # (so psi is the offset now); the yaw-rate omega enters as (c, d) = -omega (a, b)
        Wm = np.array(tr.moment) - tr.t[-1] * V
        Z = centred(np.column_stack([-Wm[:, 1], Wm[:, 0]]))
        A[0::2, k], A[0::2, k + 1] = Z[:, 0], -Z[:, 1]
        A[1::2, k], A[1::2, k + 1] = Z[:, 1], Z[:, 0]
        prior[k:k + 2] = 1.0 / cfg.vio_yaw_rate_sigma_rad_s**2
    y = Gc.reshape(-1)
    # Iteratively reweighted (Huber on each sample's planar residual in units of its
    # sigma, over the fit's robust scale): a stretch whose position is pulled off by
    # blocked (NLOS) ranges counts less instead of bending the offset.
    w_robust = np.ones(n)
    for it in range(1 + cfg.robust_iterations):
        W = np.repeat(w * w_robust, 2)
        H = A.T @ (W[:, None] * A) + np.diag(prior)   # the drift terms' zero-mean priors
        try:
            C = np.linalg.inv(H)
        except np.linalg.LinAlgError:
            return None
        x = C @ (A.T @ (W * y))
        if it == cfg.robust_iterations:
            break
        r = np.hypot(*(y - A @ x).reshape(-1, 2).T) * np.sqrt(w)   # in sigmas
        scale = max(1.0, float(np.median(r)) / _RAYLEIGH_MEDIAN)
        w_robust = np.minimum(1.0, cfg.robust_huber_sigmas * scale / np.maximum(r, 1e-12))
    a, b = float(x[0]), float(x[1])
    r2 = a * a + b * b
    if r2 < 1e-18:
        return None
    psi = math.atan2(b, a)
    res = y - A @ x
    dof = max(2 * n - 3 - (cols - 2), 1)
    # the residuals in units of their predicted sigma: > 1 means the sigmas are too small
    chi_axis = math.sqrt(float(np.sum(W * res**2)) / dof)
    scale = max(1.0, chi_axis) * cfg.correlation_inflation
    var_psi = (a * a * C[1, 1] + b * b * C[0, 0] - 2.0 * a * b * C[0, 1]) / r2**2
    return psi, scale**2 * float(var_psi)
