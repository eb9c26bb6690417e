"""VIO-aided pose tracking on top of the collaborative localizer's epochs.

The localizer gives, every epoch, each robot's position in the common frame from the
UWB realization (accurate on average, noisy and jumpy epoch to epoch, worst far from
the other nodes) and its orientation from VIO. VIO displacements are precise over
short spans and drift slowly (about 1% of the distance). A per-robot Kalman filter
(constant position driven by the VIO displacement, per axis) fuses the two:

    predict:  p <- p + R_common_odom @ (vio_t - vio_{t-1}),  P <- P + q(|d|)
    update:   innovation y = p_uwb - p, gated at ``gate_sigma`` sigmas, K = P / (P + r)

with q(d) = (drift_fraction * d)^2 + floor^2 and r from the localizer's own predicted
accuracy (the per-node CRLB, floored). R_common_odom (the yaw of the robot's odometry
frame in the common frame) is read off the localizer's pose output itself: the pose
orientation is the VIO orientation rotated into the common frame.

The horizontal update is two-dimensional: given the epoch's ranges, the measurement
covariance takes the shape of the robot's own range geometry (the Fisher information
sum u u^T / sigma^2 of its ranges to the other nodes' estimates, u the horizontal unit
vector): the CRLB variance along the best-constrained direction, inflated by the
geometry's variance ratio (at most ``max_anisotropy``) along the worst. A robot whose
ranges all point one way (beyond every other node) is then held by its VIO across its
realization's slow tangential errors instead of following them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict

from covis.graph import RangeMeasurement
from covis.localization import LocalizationResult, LocalizerState, Pose, VioSample
from covis.mission.geometry import quat_wxyz_to_R

__all__ = ["FusionConfig", "VioPoseTracker"]


class FusionConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    drift_fraction: float = 0.02
    """VIO displacement error per metre travelled (1 sigma), generous vs the 1% spec."""
    floor_m: float = 0.002
    meas_sigma_floor_m: float = 0.10
    meas_sigma_z_m: float = 0.05
    gate_sigma: float = 4.0
    init_sigma_m: float = 0.3
    relock_epochs: int = 10
    """After this many consecutive gated epochs the filter re-opens to the measurement."""
    relock_epochs_z: int = 60
    relock_distance_z_m: float = 3.0
    max_anisotropy: float = 100.0
    """Largest ratio of the measurement variance along the worst-constrained horizontal
    direction to the best (1: isotropic, the range geometry ignored)."""
    range_sigma_m: float = 0.1
    """Sigma of a range without its own (the shape's weights; only ratios matter)."""
    """The height re-opens only after ``relock_epochs_z`` gated epochs *and* this much
    travel: a range finder over an unmapped obstacle gives wrong heights for as long as
    the MAV stays there, while VIO keeps the height (its drift grows with distance)."""


@dataclass
class _Track:
    p: np.ndarray  # (3,) common frame
    P: np.ndarray  # (3,) per-axis variance (P[2]: the height's; xy in P_xy)
    P_xy: np.ndarray  # (2, 2) horizontal covariance
    vio_prev: np.ndarray
    n_gated: np.ndarray | None = None  # consecutive gated epochs per axis
    gated_travel_m: float = 0.0  # distance travelled while the height is gated


class VioPoseTracker:
    """Fuse the localizer's per-epoch positions with VIO displacements (per robot)."""

    def __init__(self, robots: tuple[str, ...], config: FusionConfig | None = None) -> None:
        self.robots = robots
        self.config = config or FusionConfig()
        self._tracks: dict[str, _Track] = {}
        self.rejected = 0

    def _shape(self, robot: str, loc: LocalizationResult,
               ranges: Sequence[RangeMeasurement]) -> np.ndarray:
        """Unit-minor-eigenvalue 2x2 shape of the robot's horizontal measurement
        covariance from its ranges' geometry (identity without two directions)."""
        cfg = self.config
        me = loc.positions_xy.get(robot)
        if me is None or cfg.max_anisotropy <= 1.0:
            return np.eye(2)
        J = np.zeros((2, 2))
        for m in ranges:
            other = m.b if m.a == robot else m.a if m.b == robot else None
            q = None if other is None else loc.positions_xy.get(other)
            if q is None:
                continue
            d = np.asarray(q, dtype=np.float64)[:2] - np.asarray(me, dtype=np.float64)[:2]
            n = float(np.hypot(d[0], d[1]))
            if n < 1e-6:
                continue
            u = d / n
            sigma = m.sigma_m if m.sigma_m is not None else cfg.range_sigma_m
            J += np.outer(u, u) / sigma**2
        w, V = np.linalg.eigh(J)
        if w[1] <= 0.0:
            return np.eye(2)
        ratio = cfg.max_anisotropy if w[0] <= w[1] / cfg.max_anisotropy else w[1] / w[0]
        # variance 1 along the best-constrained eigenvector (w[1]), ratio along the other
        return np.asarray(V @ np.diag([ratio, 1.0]) @ V.T)

    def step(self, loc: LocalizationResult, vio: Mapping[str, VioSample],
             ranges: Sequence[RangeMeasurement] = ()) -> dict[str, Pose]:
        """Fused poses for the robots that have a pose in ``loc`` (others untouched);
        ``ranges`` (the epoch's, as the localizer got them) shape the horizontal noise."""
        cfg = self.config
        out: dict[str, Pose] = dict(loc.poses)
        holding = loc.state is LocalizerState.DEGRADED
        for r in self.robots:
            pose = loc.poses.get(r)
            sample = vio.get(r)
            if pose is None or sample is None:
                self._tracks.pop(r, None)
                continue
            v = np.asarray(sample.position_xyz, dtype=np.float64)
            z_meas = np.asarray(pose.position_xyz, dtype=np.float64)
            tr = self._tracks.get(r)
            if tr is None:
                self._tracks[r] = _Track(z_meas.copy(), np.full(3, cfg.init_sigma_m**2),
                                         np.eye(2) * cfg.init_sigma_m**2, v)
                continue
            # Predict with the VIO displacement rotated into the common frame.
            R_common_body = quat_wxyz_to_R(pose.orientation_wxyz)
            R_odom_body = quat_wxyz_to_R(sample.orientation_wxyz)
            R_common_odom = R_common_body @ R_odom_body.T
            d = R_common_odom @ (v - tr.vio_prev)
            tr.vio_prev = v
            step = float(np.linalg.norm(d))
            tr.p = tr.p + d
            q = (cfg.drift_fraction * step) ** 2 + cfg.floor_m**2
            tr.P = tr.P + q
            tr.P_xy = tr.P_xy + q * np.eye(2)
            if not holding:
                # Update with the localizer's position; its CRLB sets the noise, the
                # range geometry its shape.
                crlb = loc.crlb_m.get(r) if loc.crlb_m else None
                s_xy = max(cfg.meas_sigma_floor_m,
                           float(crlb) if crlb is not None and math.isfinite(crlb) else 0.0)
                y = z_meas - tr.p
                S_xy = tr.P_xy + s_xy**2 * self._shape(r, loc, ranges)
                S_z = tr.P[2] + cfg.meas_sigma_z_m**2
                m2 = float(y[:2] @ np.linalg.solve(S_xy, y[:2]))
                ok_xy = m2 <= cfg.gate_sigma**2
                ok = np.array([ok_xy, ok_xy, abs(y[2]) <= cfg.gate_sigma * math.sqrt(S_z)])
                if ok_xy:
                    K_xy = tr.P_xy @ np.linalg.inv(S_xy)
                    tr.p[:2] = tr.p[:2] + K_xy @ y[:2]
                    tr.P_xy = (np.eye(2) - K_xy) @ tr.P_xy
                    tr.P_xy = 0.5 * (tr.P_xy + tr.P_xy.T)
                if ok[2]:
                    k_z = tr.P[2] / S_z
                    tr.p[2] = tr.p[2] + k_z * y[2]
                    tr.P[2] = (1.0 - k_z) * tr.P[2]
                if tr.n_gated is None:
                    tr.n_gated = np.zeros(3, dtype=np.int64)
                if not ok.all():
                    self.rejected += 1
                tr.n_gated = np.where(ok, 0, tr.n_gated + 1)
                tr.gated_travel_m = 0.0 if ok[2] else tr.gated_travel_m + step
                # A persistent disagreement (the realization moved) must not lock the
                # filter out: after a while, re-open that axis to the measurement.
                limit = np.array([cfg.relock_epochs, cfg.relock_epochs, cfg.relock_epochs_z])
                relock = tr.n_gated >= limit
                relock[2] &= tr.gated_travel_m >= cfg.relock_distance_z_m
                if relock.any():
                    tr.P = np.where(relock, tr.P + y**2, tr.P)
                    if relock[0] or relock[1]:
                        tr.P_xy = tr.P_xy + np.outer(y[:2], y[:2])
                    tr.n_gated = np.where(relock, 0, tr.n_gated)
                    if relock[2]:
                        tr.gated_travel_m = 0.0
            out[r] = Pose(tr.p.copy(), np.asarray(pose.orientation_wxyz, dtype=np.float64))
        return out
