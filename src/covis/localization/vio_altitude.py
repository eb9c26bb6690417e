"""VIO and altitude stage of Algorithm 1: planar VIO displacements and fused heights.

Per robot the last VIO sample is kept; each epoch gives the planar VIO displacement
since the previous one (rotated into the common frame once the robot's odometry yaw
offset is known and the realization is oriented), and every node's height: static nodes
at their configured antenna height, MAVs from the range finder / VIO / UWB fusion
(:func:`~covis.localization.altitude.fuse_altitude`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np

from covis.localization.altitude import (
    AltitudeEstimate,
    AltitudeSource,
    fuse_altitude,
    uwb_height_m,
)
from covis.localization.config import LocalizerConfig
from covis.localization.types import LocalizationEpoch, VioSample

__all__ = ["VioAltitude", "VioDelta"]

RangeCorrection = Callable[[float, int, int], float]
"""``(raw range m, node index i, node index j) -> corrected range m``."""


class VioDelta(NamedTuple):
    """A robot's planar VIO displacement since the last epoch."""

    xy_m: np.ndarray
    in_common_frame: bool   # rotated by a known odometry yaw offset into the common frame


class VioAltitude:
    """VIO displacements and node heights, epoch by epoch."""

    def __init__(self, nodes: Sequence[str], mavs: Sequence[str], config: LocalizerConfig
                 ) -> None:
        self.nodes = tuple(nodes)
        self.mavs = tuple(mavs)
        self.config = config
        self._idx = {n: k for k, n in enumerate(self.nodes)}
        self.last_vio: dict[str, VioSample] = {}
        self.heights_m: dict[str, float] = {}
        self.altitude: dict[str, AltitudeEstimate] = {}
        self._alt_offset: dict[str, float] = {}

    def displacements(self, vio: Mapping[str, VioSample], yaw_offsets_rad: Mapping[str, float],
                      oriented: bool) -> dict[str, VioDelta]:
        """Per robot, the planar VIO displacement since the last epoch; in the common frame
        when the yaw offset of its odometry frame is known and the realization oriented."""
        out: dict[str, VioDelta] = {}
        for robot, s in vio.items():
            prev = self.last_vio.get(robot)
            self.last_vio[robot] = s
            if prev is None:
                continue
            d = np.asarray(s.position_xyz, dtype=float)[:2] - np.asarray(prev.position_xyz)[:2]
            off = yaw_offsets_rad.get(robot)
            if off is not None and oriented:
                c, sn = math.cos(off), math.sin(off)
                out[robot] = VioDelta(np.array([c * d[0] - sn * d[1], sn * d[0] + c * d[1]]),
                                      True)
            else:
                out[robot] = VioDelta(d, False)
        return out

    def forget(self, robot: str) -> None:
        """The robot's odometry restarted at a new origin: no displacement across the
        restart, and its VIO height is referenced to the range finder anew."""
        self.last_vio.pop(robot, None)
        self._alt_offset.pop(robot, None)

    def fuse(self, epoch: LocalizationEpoch, positions_xy: Mapping[int, np.ndarray],
             correct: RangeCorrection) -> None:
        """Heights of every node this epoch (MAVs: range finder, VIO and UWB fused)."""
        cfg = self.config
        for node in self.nodes:
            if node not in self.mavs:
                self.heights_m[node] = cfg.static_heights_m.get(node, 0.0)
                self.altitude[node] = AltitudeEstimate(self.heights_m[node],
                                                       AltitudeSource.STATIC, None)
        for mav in self.mavs:
            rf = epoch.rangefinder_m.get(mav)
            vio = epoch.vio.get(mav) or self.last_vio.get(mav)
            uv: float | None = None
            if vio is not None:
                z = float(np.asarray(vio.position_xyz)[2])
                if mav not in self._alt_offset and rf is not None and math.isfinite(rf):
                    self._alt_offset[mav] = rf - z       # VIO height referenced to the ground
                uv = z + self._alt_offset.get(mav, 0.0)
                h_uwb = self._uwb_height(mav, epoch, positions_xy, correct)
                if h_uwb is not None:
                    uv = (1 - cfg.altitude.uwb_weight) * uv + cfg.altitude.uwb_weight * h_uwb
            est = fuse_altitude(rf, uv, threshold_m=cfg.altitude.threshold_m)
            if est.source is AltitudeSource.RANGEFINDER and vio is not None and uv is not None:
                # keep the VIO height referenced to the agreeing range finder (bounded drift)
                self._alt_offset[mav] = self._alt_offset.get(mav, 0.0) + 0.1 * (rf - uv)  # type: ignore[operator]
            if est.source is AltitudeSource.NONE and mav in self.heights_m:
                est = AltitudeEstimate(self.heights_m[mav], AltitudeSource.NONE, None)
            self.heights_m[mav] = est.height_m
            self.altitude[mav] = est

    def _uwb_height(self, mav: str, epoch: LocalizationEpoch,
                    positions_xy: Mapping[int, np.ndarray], correct: RangeCorrection
                    ) -> float | None:
        k = self._idx[mav]
        if k not in positions_xy:
            return None
        r, dxy, hs = [], [], []
        for m in epoch.ranges:
            other = m.b if m.a == mav else m.a if m.b == mav else None
            if other is None or other not in self._idx or other in self.mavs:
                continue
            j = self._idx[other]
            if j not in positions_xy or not math.isfinite(m.range_m):
                continue
            r.append(correct(m.range_m, k, j))
            dxy.append(float(np.linalg.norm(positions_xy[k] - positions_xy[j])))
            hs.append(self.heights_m.get(other, 0.0))
        if not r:
            return None
        return uwb_height_m(np.array(r), np.array(dxy), np.array(hs))
