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
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict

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
    """The height re-opens only after ``relock_epochs_z`` gated epochs *and* this much
    travel: a range finder over an unmapped obstacle gives wrong heights for as long as
    the MAV stays there, while VIO keeps the height (its drift grows with distance)."""


@dataclass
class _Track:
    p: np.ndarray  # (3,) common frame
    P: np.ndarray  # (3,) per-axis variance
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

    def step(self, loc: LocalizationResult, vio: Mapping[str, VioSample]) -> dict[str, Pose]:
        """Fused poses for the robots that have a pose in ``loc`` (others untouched)."""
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
                self._tracks[r] = _Track(z_meas.copy(), np.full(3, cfg.init_sigma_m**2), v)
                continue
            # Predict with the VIO displacement rotated into the common frame.
            R_common_body = quat_wxyz_to_R(pose.orientation_wxyz)
            R_odom_body = quat_wxyz_to_R(sample.orientation_wxyz)
            R_common_odom = R_common_body @ R_odom_body.T
            d = R_common_odom @ (v - tr.vio_prev)
            tr.vio_prev = v
            step = float(np.linalg.norm(d))
            tr.p = tr.p + d
            tr.P = tr.P + (cfg.drift_fraction * step) ** 2 + cfg.floor_m**2
            if not holding:
                # Update with the localizer's position; its CRLB sets the noise.
                crlb = loc.crlb_m.get(r) if loc.crlb_m else None
                s_xy = max(cfg.meas_sigma_floor_m,
                           float(crlb) if crlb is not None and math.isfinite(crlb) else 0.0)
                R_meas = np.array([s_xy**2, s_xy**2, cfg.meas_sigma_z_m**2])
                y = z_meas - tr.p
                S = tr.P + R_meas
                ok = np.abs(y) <= cfg.gate_sigma * np.sqrt(S)
                K = np.where(ok, tr.P / S, 0.0)
                tr.p = tr.p + K * y
                tr.P = (1.0 - K) * tr.P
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
                    tr.n_gated = np.where(relock, 0, tr.n_gated)
                    if relock[2]:
                        tr.gated_travel_m = 0.0
            out[r] = Pose(tr.p.copy(), np.asarray(pose.orientation_wxyz, dtype=np.float64))
        return out
