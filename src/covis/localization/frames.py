"""Frames stage of Algorithm 1: the gauge -> common map, orientation and VIO yaw offsets.

The realization lives in the gauge frame (origin node at 0, axis node on +x, a mirror
undetermined).  Once a UGV's lidar sees the MAVs (:func:`search_orientation`) the map
``common = Rot(theta) M gauge + shift`` is known (``M`` the mirror); as the origin and axis
nodes move, the gauge frame moves with them and the map is re-fitted each epoch on the
nodes whose motion in the common frame is known.  Each robot's odometry frame gets a yaw
offset in the common frame from its VIO motion against its UWB motion.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import numpy as np

from covis.localization.config import OrientationConfig
from covis.localization.orientation import search_orientation
from covis.localization.rigid_alignment import rotation_2d, weighted_kabsch_2d
from covis.localization.types import LidarScan, Pose, VioSample
from covis.localization.vio_altitude import VioDelta
from covis.rotations import quat_mul_wxyz, wxyz_to_yaw, yaw_to_wxyz

__all__ = ["FrameTracker"]

log = logging.getLogger(__name__)


class FrameTracker:
    """The gauge -> common map of one team and the robots' odometry yaw offsets."""

    def __init__(self, nodes: Sequence[str], origin: str, *, ugvs: Sequence[str] = (),
                 mavs: Sequence[str] = (),
                 vio_yaw_offsets_rad: Mapping[str, float] | None = None) -> None:
        self.nodes = tuple(nodes)
        self.origin = origin
        self.ugvs, self.mavs = tuple(ugvs), tuple(mavs)
        self._idx = {n: k for k, n in enumerate(self.nodes)}
        self.oriented = False
        self.theta_rad: float | None = None
        self.mirrored: bool | None = None
        self._rot = np.eye(2)          # common = _rot @ gauge + _shift once oriented
        self._shift = np.zeros(2)
        self._prev_common: dict[int, np.ndarray] = {}
        self.yaw_offsets_rad: dict[str, float] = dict(vio_yaw_offsets_rad or {})
        if origin in self.ugvs:
            self.yaw_offsets_rad.setdefault(origin, 0.0)   # its odometry frame IS the common one
        self._motion: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._motion_ref: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def common(self, p_gauge: np.ndarray) -> np.ndarray:
        """A gauge-frame position in the common frame (unchanged before orientation)."""
        if not self.oriented:
            return p_gauge
        return np.asarray(self._rot @ p_gauge + self._shift)

    def remember(self, positions_xy: Mapping[int, np.ndarray]) -> None:
        """Keep this epoch's common-frame positions for the next frame re-fit."""
        if self.oriented:
            self._prev_common = {k: self.common(p) for k, p in positions_xy.items()}

    def track(self, positions_xy: Mapping[int, np.ndarray],
              deltas: Mapping[str, VioDelta]) -> None:
        """The gauge frame follows the origin and axis nodes as they move; the common frame
        does not.  Re-fit common = Rot(phi) M gauge + t each epoch on the nodes whose motion
        in the common frame is known: static nodes (zero) and the origin UGV when at least
        two of them span a metre, otherwise also the robots whose VIO displacement is in
        the common frame by an estimated yaw offset (2D Kabsch, mirror M kept)."""
        m = np.diag([1.0, -1.0 if self.mirrored else 1.0])
        h, c, exact = [], [], []
        for k, p in positions_xy.items():
            prev = self._prev_common.get(k)
            if prev is None:
                continue
            name = self.nodes[k]
            if name not in self.ugvs and name not in self.mavs:
                d = np.zeros(2)
            elif name in deltas and deltas[name].in_common_frame:
                d = deltas[name].xy_m
            else:
                continue
            # Exactly known motion: static nodes and the origin UGV (its odometry frame is
            # the common one). Other robots' displacements are rotated by an *estimated*
            # yaw offset, whose error would otherwise rotate the common frame a little
            # with every metre they fly (the frame drifts along with the offset error).
            exact.append(name == self.origin or (name not in self.ugvs
                                                 and name not in self.mavs))
            h.append(m @ p)
            c.append(prev + d)
        if not h:
            return
        keep = np.array(exact)
        if keep.sum() >= 2 and float(np.ptp(np.array(h)[keep], axis=0).max()) > 1.0:
            h = [x for x, e in zip(h, exact, strict=True) if e]
            c = [x for x, e in zip(c, exact, strict=True) if e]
        ha, ca = np.array(h), np.array(c)
        rot = self._rot @ m          # current Rot(phi)
        if len(ha) >= 2 and float(np.ptp(ha, axis=0).max()) > 1e-6:
            rot = rotation_2d(float(weighted_kabsch_2d(ha, ca).angle_rad))
        self._rot = rot @ m
        self._shift = np.asarray(np.mean(ca - ha @ rot.T, axis=0))
        self.theta_rad = math.atan2(rot[1, 0], rot[0, 0])

    def orient(self, scans: Sequence[LidarScan], positions_xy: Mapping[int, np.ndarray],
               heights_m: Mapping[str, float], last_vio: Mapping[str, VioSample],
               cfg: OrientationConfig) -> bool:
        """Orientation from the first lidar scan that sees enough MAVs (Algorithm 1, 5)."""
        for scan in scans:
            u = self._idx.get(scan.ugv)
            yaw_off = self.yaw_offsets_rad.get(scan.ugv)
            vio = last_vio.get(scan.ugv)
            if u is None or u not in positions_xy or yaw_off is None:
                continue
            yaw = yaw_off + (wxyz_to_yaw(np.asarray(vio.orientation_wxyz)) if vio else 0.0)
            mavs = [m for m in scan.visible_mavs if m in self._idx
                    and self._idx[m] in positions_xy]
            if len(mavs) < max(cfg.min_visible, 1) or len(scan.points_xyz) == 0:
                continue
            rel = np.stack([positions_xy[self._idx[m]] - positions_xy[u] for m in mavs])
            z = np.array([heights_m.get(m, 0.0) - cfg.ugv_body_height_m for m in mavs])
            res = search_orientation(scan.points_xyz, rel, z, ugv_yaw_rad=yaw, r_mav_m=cfg.r_mav_m,
                                     coarse_steps=cfg.coarse_steps,
                                     tolerance_rad=cfg.tolerance_rad,
                                     refine_candidates=cfg.refine_candidates)
            if res.score >= cfg.min_score * len(mavs):
                self.theta_rad, self.mirrored, self.oriented = res.theta_rad, res.mirrored, True
                c, sn = math.cos(res.theta_rad), math.sin(res.theta_rad)
                self._rot = np.array([[c, -sn], [sn, c]]) @ np.diag(
                    [1.0, -1.0 if res.mirrored else 1.0])
                # the origin UGV's odometry frame is the common frame: its VIO position
                # places the gauge origin (it may have moved since the start)
                ov = last_vio.get(self.origin)
                self._shift = (np.asarray(ov.position_xyz, dtype=float)[:2]
                               if ov is not None and self.origin in self.ugvs else np.zeros(2))
                log.info("oriented: theta %.4f rad, mirrored %s, score %.3f (other %.3f)",
                         res.theta_rad, res.mirrored, res.score, res.other_mirror_score)
                return True
        return False

    def update_yaw_offsets(self, last_vio: Mapping[str, VioSample],
                           positions_xy: Mapping[int, np.ndarray]) -> None:
        """Yaw of each robot's odometry frame in the common frame, from its VIO displacement
        against its UWB displacement (after orientation, once it has moved enough)."""
        if not self.oriented:
            return
        for robot, s in last_vio.items():
            k = self._idx.get(robot)
            if k is None or k not in positions_xy or robot in self.yaw_offsets_rad:
                continue
            v = np.asarray(s.position_xyz, dtype=float)[:2]
            g = self.common(positions_xy[k])
            ref = self._motion_ref.setdefault(robot, (v, g))
            dv, dg = v - ref[0], g - ref[1]
            if np.linalg.norm(dv) < 1.0 or np.linalg.norm(dg) < 1.0:
                continue
            pairs = self._motion.setdefault(robot, [])
            pairs.append((dv, dg))
            self._motion_ref[robot] = (v, g)
            if len(pairs) >= 3:
                cross = sum(p[0][0] * p[1][1] - p[0][1] * p[1][0] for p in pairs)
                dot = sum(float(p[0] @ p[1]) for p in pairs)
                self.yaw_offsets_rad[robot] = math.atan2(cross, dot)

    def set_yaw_offsets(self, offsets_rad: Mapping[str, float]) -> None:
        """Yaw offsets estimated outside (the mission's frame offsets, fused from the
        survey prior and the motion): they replace this tracker's own motion estimate for
        these robots; the origin UGV's stays zero."""
        for robot, yaw in offsets_rad.items():
            if robot != self.origin and robot in self._idx:
                self.yaw_offsets_rad[robot] = float(yaw)

    def poses(self, positions_common: Mapping[str, np.ndarray],
              last_vio: Mapping[str, VioSample], heights_m: Mapping[str, float]
              ) -> dict[str, Pose]:
        """Full poses of the robots with VIO once oriented (VIO attitude, yaw offset applied)."""
        poses: dict[str, Pose] = {}
        if not self.oriented:
            return poses
        for name, p in positions_common.items():
            vio = last_vio.get(name)
            if vio is None:
                continue
            q = np.asarray(vio.orientation_wxyz, dtype=float)
            q = quat_mul_wxyz(yaw_to_wxyz(self.yaw_offsets_rad.get(name, 0.0)), q)
            poses[name] = Pose(np.array([p[0], p[1], heights_m.get(name, 0.0)]), q)
        return poses
