"""Livox Horizon model: limited FoV, non-repetitive Risley-prism (rosette) scan pattern.

Sensor frame: x forward, y left, z up. The beam direction at time t comes from two
counter-rotating prisms (a Risley pair): in normalised FoV coordinates

    w(t) = a * exp(i * w1 * t) + (1 - a) * exp(-i * w2 * t),   |w| <= 1,

with an irrational ratio w1 / w2, so the pattern never repeats and its coverage of the
FoV grows with integration time (like the real sensor). Six channels are offset in
prism phase as the Horizon's six lasers. Azimuth = Re(w) * fov_h / 2, elevation =
Im(w) * fov_v / 2, so every beam is inside the FoV box. One scan lasts ``scan_period_s``
from ``t_s``; its ``n_points`` beams are spread evenly over that time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.errors import SimulationError
from covis.reconstruction.visibility import points_in_fov as fov_mask  # the one FoV test
from covis.sim.raycast import HIT_SPHERE, raycast_hits
from covis.sim.world import Sphere, World

__all__ = ["LivoxHorizon", "LivoxScanResult", "beam_directions_sensor", "fov_mask"]


@dataclass(frozen=True)
class LivoxScanResult:
    """One scan: points in the sensor frame, per-point beam time, sphere label.

    ``sphere_index[i]`` is the index into ``extra_spheres`` that point i hit, -1 if the
    point is on the static world. ``visible_spheres`` are the labels of spheres hit by at
    least ``min_points`` beams (see :meth:`LivoxHorizon.scan_full`).
    """

    points_xyz: np.ndarray
    t_s: np.ndarray
    sphere_index: np.ndarray
    visible_spheres: tuple[str, ...]


def beam_directions_sensor(
    t_s: np.ndarray,
    fov_h_rad: float,
    fov_v_rad: float,
    *,
    omega1_rad_s: float,
    omega2_rad_s: float,
    prism_ratio: float,
    channel: np.ndarray,
    n_channels: int,
) -> np.ndarray:
    """(n,3) unit beam directions (sensor frame) of the rosette pattern at times t_s."""
    phase = 2.0 * np.pi * channel / n_channels
    a = prism_ratio
    u = a * np.cos(omega1_rad_s * t_s + phase) + (1 - a) * np.cos(omega2_rad_s * t_s - phase)
    v = a * np.sin(omega1_rad_s * t_s + phase) - (1 - a) * np.sin(omega2_rad_s * t_s - phase)
    az = u * (fov_h_rad / 2)
    el = v * (fov_v_rad / 2)
    ce = np.cos(el)
    return np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], axis=1)


class LivoxHorizon(BaseModel):
    """Livox Horizon lidar: 81.7 x 25.1 deg FoV, 2 cm range noise, 90 m max range.

    Defaults are the sensor's data sheet values; everything is overridable.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    fov_h_rad: float = Field(default=float(np.deg2rad(81.7)), gt=0, lt=np.pi)
    fov_v_rad: float = Field(default=float(np.deg2rad(25.1)), gt=0, lt=np.pi)
    max_range_m: float = Field(default=90.0, gt=0)
    min_range_m: float = Field(default=0.5, ge=0, description="blind zone in front of the window")
    range_sigma_m: float = Field(default=0.02, ge=0)
    scan_period_s: float = Field(default=0.1, gt=0, description="10 Hz frames")
    points_per_scan: int = Field(default=24000, gt=0, description="240k points/s at 10 Hz")
    omega1_rad_s: float = Field(default=2 * np.pi * 97.0, description="first prism")
    omega2_rad_s: float = Field(default=2 * np.pi * 97.0 * (np.sqrt(5.0) - 1.0) * 0.71,
                                description="second prism; irrational ratio -> non-repetitive")
    prism_ratio: float = Field(default=0.5, gt=0, lt=1)
    n_channels: int = Field(default=6, ge=1)
    min_points_visible: int = Field(default=3, ge=1,
                                    description="beams on a sphere for it to count as seen")

    def beam_directions(self, t_s: float, n_points: int) -> tuple[np.ndarray, np.ndarray]:
        """Beam times (n,) and unit directions (n,3) in the sensor frame for one scan."""
        if n_points <= 0:
            raise SimulationError(f"n_points must be positive, got {n_points}")
        i = np.arange(n_points)
        t = t_s + self.scan_period_s * i / n_points
        dirs = beam_directions_sensor(
            t, self.fov_h_rad, self.fov_v_rad,
            omega1_rad_s=self.omega1_rad_s, omega2_rad_s=self.omega2_rad_s,
            prism_ratio=self.prism_ratio, channel=i % self.n_channels,
            n_channels=self.n_channels,
        )
        return t, dirs

    def scan_full(
        self,
        world: World,
        T_world_sensor: np.ndarray,
        t_s: float,
        n_points: int | None,
        rng: np.random.Generator,
        extra_spheres: Sequence[Sphere] = (),
        *,
        noise: bool = True,
    ) -> LivoxScanResult:
        """Scan with per-point times and sphere labels (which MAVs the beams hit)."""
        n = self.points_per_scan if n_points is None else int(n_points)
        T = np.asarray(T_world_sensor, dtype=np.float64)
        if T.shape != (4, 4):
            raise SimulationError(f"T_world_sensor must be 4x4, got {T.shape}")
        t, d_s = self.beam_directions(t_s, n)
        R, p = T[:3, :3], T[:3, 3]
        d_w = d_s @ R.T
        hits = raycast_hits(world, np.broadcast_to(p, d_w.shape), d_w, self.max_range_m,
                            extra_spheres)
        r = hits.distance_m
        noise_m = rng.normal(0.0, self.range_sigma_m, size=n) if noise else np.zeros(n)
        keep = np.isfinite(r) & (r >= self.min_range_m)
        r_noisy = r + noise_m
        keep &= (r_noisy > 0) & (r_noisy <= self.max_range_m)
        sphere_index = np.where(hits.kind == HIT_SPHERE, hits.index, -1)[keep]
        counts = np.bincount(sphere_index[sphere_index >= 0], minlength=len(extra_spheres))
        visible = tuple(
            s.label for k, s in enumerate(extra_spheres) if counts[k] >= self.min_points_visible
        )
        return LivoxScanResult(
            points_xyz=d_s[keep] * r_noisy[keep, None],
            t_s=t[keep],
            sphere_index=sphere_index,
            visible_spheres=visible,
        )

    def scan(
        self,
        world: World,
        T_world_sensor: np.ndarray,
        t_s: float,
        n_points: int | None,
        rng: np.random.Generator,
        extra_spheres: Sequence[Sphere] = (),
    ) -> np.ndarray:
        """(m,3) points in the SENSOR frame (x forward, y left, z up); misses dropped."""
        return self.scan_full(world, T_world_sensor, t_s, n_points, rng, extra_spheres).points_xyz
