"""Frames stage of Algorithm 1: the gauge -> common map, orientation and VIO yaw offsets.

The realization lives in the gauge frame (origin node at 0, axis node on +x, a mirror
undetermined).  Once a UGV's lidar sees the MAVs (:func:`search_orientation`) the map
``common = Rot(theta) M gauge + shift`` is known (``M`` the mirror); as the origin and axis
nodes move, the gauge frame moves with them and the map is re-fitted each epoch on the
nodes whose motion in the common frame is known.  Each robot's odometry frame gets a yaw
offset in the common frame from its VIO motion against its UWB motion.

The first scan fixes theta to the search's resolution and the MAVs' position errors
then (about 0.5-1 degree: 5-10 cm at 4-8 m); every later scan of the *origin* UGV that
sees MAVs refines it (:meth:`FrameTracker.refine`). The origin UGV's odometry frame is
the common frame, so its lidar gives each detected MAV j's bearing in the common frame,
yaw_u + atan2(d_j) (d_j the blob centre in the body frame,
:func:`~covis.localization.orientation.mav_detections`), against the bearing of its
tracked position from the UGV's, atan2(p_j - p_u). The residual e_j is the frame's yaw
error plus the MAV's position error across the line of sight; per scan

    z = sum_j w_j e_j / sum_j w_j,   w_j = r_j^2 / (sigma_j^2 + sigma_u^2),
    R = c^2 / sum_j w_j

(sigma the nodes' CRLB floored at ``sigma_floor_m``; c ``correlation_inflation``: the
tracked positions are smoothed, so consecutive scans' errors are not independent). A
scalar Kalman filter on the frame's yaw error (random walk of ``process_rad_per_sqrt_s``
between scans) fuses the scans, one every ``period_s``; its estimate is applied at once
as a rotation of the common map about the UGV (the lidar's centre), so the filter's
mean is back to zero and its variance is the frame's orientation uncertainty
(:attr:`FrameTracker.refinement`). The first refinement scan is the orientation's own.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.localization.config import OrientationConfig
from covis.localization.orientation import mav_detections, search_orientation
from covis.localization.rigid_alignment import rotation_2d, weighted_kabsch_2d
from covis.localization.types import LidarScan, Pose, VioSample
from covis.localization.vio_altitude import VioDelta
from covis.rotations import quat_mul_wxyz, wxyz_to_yaw, yaw_to_wxyz

__all__ = ["FrameRefinement", "FrameTracker", "LidarRefineConfig"]

log = logging.getLogger(__name__)


class LidarRefineConfig(BaseModel):
    """The frame-yaw refinement from the origin UGV's lidar detections of the MAVs."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = True
    period_s: float = Field(default=1.0, gt=0.0)
    """At most one scan per period (from the scans' own stamps: a replay of a recording
    that holds these scans uses the same ones)."""
    sigma_floor_m: float = Field(default=0.05, gt=0.0)
    correlation_inflation: float = Field(default=2.0, ge=1.0)
    process_rad_per_sqrt_s: float = Field(default=math.radians(0.02), ge=0.0)
    """Random walk of the frame's yaw error between scans (the static nodes hold the
    frame between them: a small drift)."""
    initial_sigma_rad: float = Field(default=math.radians(3.0), gt=0.0)
    """The filter's prior before the first scan (the coarse search alone)."""
    max_correction_rad: float = Field(default=math.radians(3.0), gt=0.0)
    """A scan whose mean residual exceeds this is an outlier (a wrong association)."""
    min_isolation: float = Field(default=0.8, gt=0.0, le=1.0)
    min_points: int = Field(default=5, ge=1)
    min_range_m: float = Field(default=1.0, ge=0.0)
    still_window_s: float = Field(default=2.0, ge=0.0)
    still_max_m: float = Field(default=0.1, ge=0.0)
    """Only MAVs that moved at most this much (VIO) over the last ``still_window_s`` are
    used: the tracked position of a moving MAV lags it (the ranges are smoothed), which
    the scan, taken at its current position, would read as a rotation."""


@dataclass(frozen=True)
class FrameRefinement:
    """State of the lidar refinement of the common frame's yaw.

    ``correction_rad``: the sum of the corrections applied so far (the frame is rotated
    by it about the origin UGV against the first scan's orientation); ``sigma_rad`` the
    frame's yaw uncertainty now (None before the first scan); ``scans`` / ``detections``
    used; ``last_delta_rad`` / ``pivot_xy`` the latest correction and its centre (common
    frame); ``t_ns`` the stamp of the latest scan used.
    """

    correction_rad: float = 0.0
    sigma_rad: float | None = None
    scans: int = 0
    detections: int = 0
    last_delta_rad: float = 0.0
    pivot_xy: tuple[float, float] = (0.0, 0.0)
    t_ns: int | None = None


class FrameTracker:
    """The gauge -> common map of one team and the robots' odometry yaw offsets."""

    def __init__(self, nodes: Sequence[str], origin: str, *, ugvs: Sequence[str] = (),
                 mavs: Sequence[str] = (),
                 vio_yaw_offsets_rad: Mapping[str, float] | None = None,
                 refine: LidarRefineConfig | None = None) -> None:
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
        self.refine_config = refine or LidarRefineConfig()
        self.refinement = FrameRefinement()
        self._refine_var = self.refine_config.initial_sigma_rad**2
        self._vio_hist: dict[str, list[tuple[float, np.ndarray]]] = {}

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
               cfg: OrientationConfig, sigma_m: Mapping[str, float] | None = None) -> bool:
        """Orientation from the first lidar scan that sees enough MAVs (Algorithm 1, 5);
        ``sigma_m`` the nodes' position sigma (the first refinement's weights)."""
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
                if scan.ugv == self.origin:   # the first refinement scan
                    self.refine([scan], positions_xy, heights_m, last_vio, sigma_m or {},
                                cfg)
                return True
        return False

    def refine(self, scans: Sequence[LidarScan], positions_xy: Mapping[int, np.ndarray],
               heights_m: Mapping[str, float], last_vio: Mapping[str, VioSample],
               sigma_m: Mapping[str, float], cfg: OrientationConfig) -> bool:
        """Refine the frame's yaw from the origin UGV's scan of the MAVs (see the module
        docstring); True when a correction was applied."""
        rc = self.refine_config
        if not (rc.enabled and self.oriented and self.origin in self.ugvs):
            return False
        for scan in scans:
            if scan.ugv != self.origin:
                continue
            # the period runs on the scans' stamps alone (EpochLog keeps the same scans)
            t_ns = scan.t_ns if scan.t_ns is not None else round(scan.t_s * 1e9)
            last = self.refinement.t_ns
            if last is not None and t_ns - last < round(rc.period_s * 1e9) - 1_000_000:
                continue
            self._refine_scan(scan, int(t_ns), positions_xy, heights_m, last_vio, sigma_m, cfg)
            return self.refinement.last_delta_rad != 0.0
        return False

    def _refine_scan(self, scan: LidarScan, t_ns: int, positions_xy: Mapping[int, np.ndarray],
                     heights_m: Mapping[str, float], last_vio: Mapping[str, VioSample],
                     sigma_m: Mapping[str, float], cfg: OrientationConfig) -> None:
        rc = self.refine_config
        dt = 0.0 if self.refinement.t_ns is None else (t_ns - self.refinement.t_ns) / 1e9
        self._refine_var += rc.process_rad_per_sqrt_s**2 * max(dt, 0.0)
        # the scan is used (its period starts) whether or not it sees a MAV
        self.refinement = replace(self.refinement, t_ns=t_ns, last_delta_rad=0.0)
        u = self._idx[self.origin]
        vio = last_vio.get(self.origin)
        if u not in positions_xy or vio is None or len(scan.points_xyz) == 0:
            return
        p_u = self.common(positions_xy[u])
        yaw = self.yaw_offsets_rad.get(self.origin, 0.0) + wxyz_to_yaw(
            np.asarray(vio.orientation_wxyz))
        c, s = math.cos(yaw), math.sin(yaw)
        names, rel, z = [], [], []
        for m in self.mavs:
            k = self._idx.get(m)
            if k is None or k not in positions_xy or m not in heights_m or not self._still(m):
                continue
            d = self.common(positions_xy[k]) - p_u
            if float(np.hypot(*d)) < rc.min_range_m:
                continue
            names.append(m)
            rel.append(d)
            z.append(heights_m[m] - cfg.ugv_body_height_m)
        state = self.refinement
        if names:
            R = np.array(rel)
            body = np.column_stack([c * R[:, 0] + s * R[:, 1], -s * R[:, 0] + c * R[:, 1],
                                    np.array(z)])
            det = mav_detections(scan.points_xyz, body, r_mav_m=cfg.r_mav_m,
                                 min_points=rc.min_points, min_isolation=rc.min_isolation)
            ok = np.all(np.isfinite(det), axis=1)
            if ok.any():
                e = np.arctan2(det[ok, 1], det[ok, 0]) - np.arctan2(body[ok, 1], body[ok, 0])
                e = (e + math.pi) % (2 * math.pi) - math.pi
                su = max(rc.sigma_floor_m, sigma_m.get(self.origin, 0.0) or 0.0)
                sig = np.array([max(rc.sigma_floor_m, sigma_m.get(m, 0.0) or 0.0)
                                for m, o in zip(names, ok, strict=True) if o])
                w = np.sum(R[ok] ** 2, axis=1) / (sig**2 + su**2)
                zk = float(np.sum(w * e) / np.sum(w))
                rk = rc.correlation_inflation**2 / float(np.sum(w))
                if abs(zk) <= rc.max_correction_rad:
                    gain = self._refine_var / (self._refine_var + rk)
                    delta = gain * zk
                    self._refine_var *= 1.0 - gain
                    self._rotate_about(delta, p_u)
                    state = replace(state, correction_rad=state.correction_rad + delta,
                                    scans=state.scans + 1,
                                    detections=state.detections + int(ok.sum()),
                                    last_delta_rad=delta,
                                    pivot_xy=(float(p_u[0]), float(p_u[1])))
        self.refinement = replace(state, sigma_rad=(math.sqrt(self._refine_var)
                                                    if state.scans else None))

    def note_motion(self, last_vio: Mapping[str, VioSample]) -> None:
        """Keep the MAVs' recent VIO positions (every epoch: the refinement's stillness
        test)."""
        window = self.refine_config.still_window_s
        for m in self.mavs:
            s = last_vio.get(m)
            if s is None:
                continue
            hist = self._vio_hist.setdefault(m, [])
            if hist and hist[-1][0] >= s.t_s:
                continue
            hist.append((float(s.t_s), np.asarray(s.position_xyz, dtype=float)[:2].copy()))
            while len(hist) > 1 and hist[0][0] < s.t_s - window - 1e-9:
                hist.pop(0)

    def _still(self, mav: str) -> bool:
        """The MAV moved at most ``still_max_m`` over the last ``still_window_s``."""
        rc = self.refine_config
        hist = self._vio_hist.get(mav)
        if not hist or hist[-1][0] - hist[0][0] < rc.still_window_s - 0.05 - 1e-9:
            return rc.still_window_s == 0.0
        now = hist[-1][1]
        return all(float(np.hypot(*(now - p))) <= rc.still_max_m for _, p in hist)

    def _rotate_about(self, delta_rad: float, pivot_xy: np.ndarray) -> None:
        """Rotate the common map by ``delta_rad`` about ``pivot_xy`` (common frame)."""
        rot = rotation_2d(delta_rad)
        self._rot = rot @ self._rot
        self._shift = np.asarray(rot @ (self._shift - pivot_xy) + pivot_xy)
        r = self._rot @ np.diag([1.0, -1.0 if self.mirrored else 1.0])
        self.theta_rad = math.atan2(r[1, 0], r[0, 0])
        self._prev_common = {k: np.asarray(rot @ (p - pivot_xy) + pivot_xy)
                             for k, p in self._prev_common.items()}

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

    def forget_yaw_offset(self, robot: str) -> None:
        """The robot's odometry restarted at a new origin: its yaw offset (given or its own
        motion estimate) no longer holds; it is estimated anew (or given again) from here.
        The origin UGV's stays zero."""
        if robot == self.origin:
            return
        self.yaw_offsets_rad.pop(robot, None)
        self._motion.pop(robot, None)
        self._motion_ref.pop(robot, None)
        self._vio_hist.pop(robot, None)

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
