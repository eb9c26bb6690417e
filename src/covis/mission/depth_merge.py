"""Algorithm 2, last step: the MAV depth frames placed with the estimated poses, refined
against the UGV cloud and merged with it.

``DepthMerge.record`` back-projects each depth frame and places it with the MAV's
VIO-aided pose and that MAV's camera extrinsic; ``merge`` optionally refines windows of
frames by registering them onto the UGV cloud (yaw and translation, within what a
localization error explains) and merges everything into one voxel-downsampled cloud.

Camera extrinsics: ``T_body_cam_by_mav`` gives a MAV its own mount (4x4, camera points in
the OpenCV optical frame -> MAV body), e.g. the hardware team config's
``robots.<mav>.camera.T_base_sensor`` through :func:`covis.drivers.topics.camera_extrinsics`;
a MAV not listed uses the team's shared :class:`~covis.mission.config.CameraMount`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from covis.errors import ReconstructionError
from covis.localization import LocalizationResult
from covis.mission.config import MissionConfig, TeamSpec
from covis.mission.geometry import T_from_pose
from covis.mission.messages import DepthFrame
from covis.reconstruction import (
    RegistrationTarget,
    backproject_depth,
    chain_translations,
    merge_clouds,
    refine,
    transform_points,
    voxel_downsample,
)
from covis.stamps import ns_from_s, stamp_ns

__all__ = ["DepthMerge", "FrameRecord", "check_extrinsic"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class FrameRecord:
    """One MAV depth frame as the mission used it (camera-frame points + estimated pose).

    ``t_s`` is the frame's stamp as the source gave it, ``t_ns`` the same in integer
    nanoseconds: the refinement's time windows are differences of ``t_ns``."""

    mav: str
    t_s: float
    points_cam: np.ndarray
    T_world_cam_est: np.ndarray
    t_ns: int
    T_world_cam_refined: np.ndarray | None = None


@dataclass
class DepthMerge:
    """The depth frames recorded during the flight and, after ``merge``, the merged cloud."""

    team: TeamSpec
    config: MissionConfig
    T_body_cam_by_mav: Mapping[str, np.ndarray] = field(default_factory=dict)
    """Per-MAV camera extrinsic (4x4 rigid, optical-frame points -> body); others: shared."""
    frames: list[FrameRecord] = field(default_factory=list)
    merged: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    refined: int = 0
    common_yaw_rad: float = 0.0
    """The common frame's yaw error the refinement found (rad; 0 without it)."""
    T_body_cam: np.ndarray = field(init=False)
    """The team's shared mount (``team.camera``), for MAVs without their own."""

    def __post_init__(self) -> None:
        self.T_body_cam = self.team.camera.T_body_cam()
        unknown = sorted(set(self.T_body_cam_by_mav) - set(self.team.mav_ids))
        if unknown:
            raise ReconstructionError(f"camera extrinsics given for robots that are not "
                                      f"MAVs of the team: {unknown}")
        self.T_body_cam_by_mav = {
            mav: check_extrinsic(T, f"camera extrinsic of {mav}")
            for mav, T in self.T_body_cam_by_mav.items()
        }

    def T_body_cam_of(self, mav: str) -> np.ndarray:
        """The camera extrinsic the frames of ``mav`` are placed with."""
        return self.T_body_cam_by_mav.get(mav, self.T_body_cam)

    def record(self, loc: LocalizationResult, frames: tuple[DepthFrame, ...]) -> None:
        """Back-project this epoch's depth frames; place them with the estimated poses."""
        cfg = self.config
        for f in frames:
            pose = loc.poses.get(f.mav)
            if pose is None:
                continue
            pts = backproject_depth(f.depth_m, f.fx, f.fy, f.cx, f.cy, max_depth_m=cfg.depth_max_m)
            if pts.shape[0] == 0:
                continue
            pts = voxel_downsample(pts, cfg.depth_voxel_m)
            T = T_from_pose(pose.position_xyz, pose.orientation_wxyz) @ self.T_body_cam_of(f.mav)
            self.frames.append(FrameRecord(f.mav, f.t_s, pts, T, stamp_ns(f.t_ns, f.t_s)))

    def merge(self, ugv_cloud: np.ndarray) -> None:
        """Merge the MAV depth clouds with the UGV cloud; optional refinement.

        Refinement works per MAV on short windows of consecutive frames: within a
        window the VIO-aided poses are consistent to a few centimetres, and the union of
        the frames holds enough structure (walls, box faces, ground) to be registered
        onto the UGV cloud. The heading error of a MAV (its frame offset and the common
        frame's orientation) changes only with the VIO's slow yaw drift, while one
        window's registration finds it to a few tenths of a degree: each window gets
        the median yaw of the registrations within ``refine_yaw_window_s``. The
        translations of all windows of all MAVs are then found together
        (:func:`covis.reconstruction.chain_translations`): each window's point-to-plane
        fit to the UGV cloud, a prior of the localization error's size about a per-MAV
        offset and a random walk between a MAV's consecutive windows, so a window whose
        surfaces leave a direction free (a ground plane and one wall) or that sees too
        little is held by its neighbours; and the common frame's own yaw error about
        the origin (``refine_common_yaw_sigma_rad``), which moves every window across
        its bearing from the origin UGV by its distance times the error: the windows
        that constrain that direction fix it for all.
        """
        cfg = self.config
        frames = list(self.frames)
        if cfg.refine and frames and ugv_cloud.shape[0] >= 50:
            # The UGV cloud prepared once (voxels, k-d tree, normals, GICP covariances)
            # for every window's registrations.
            target = RegistrationTarget(ugv_cloud, cfg.merge_voxel_m)
            windows: list[list[FrameRecord]] = []
            groups: list[int] = []
            for g, mav in enumerate(self.team.mav_ids):
                mine = sorted((f for f in frames if f.mav == mav), key=lambda f: f.t_ns)
                windows += [mine[k : k + cfg.refine_window_frames]
                            for k in range(0, len(mine), cfg.refine_window_frames)]
                groups += [g] * (len(windows) - len(groups))
            frames = sorted(self._refine_windows(windows, groups, target),
                            key=lambda f: (f.t_ns, f.mav))
            self.refined = sum(
                f.T_world_cam_refined is not None
                and not np.array_equal(f.T_world_cam_refined, f.T_world_cam_est) for f in frames
            )
            self.frames = frames
        clouds: list[tuple[np.ndarray, np.ndarray]] = [(ugv_cloud, np.eye(4))]
        for f in frames:
            T = f.T_world_cam_refined if f.T_world_cam_refined is not None else f.T_world_cam_est
            clouds.append((f.points_cam, T))
        self.merged = merge_clouds(clouds, cfg.merge_voxel_m)

    def _refine_windows(self, windows: list[list[FrameRecord]], groups: list[int],
                        target: RegistrationTarget) -> list[FrameRecord]:
        """The frames of every window (each MAV's in time order, ``groups`` its index)
        with their refined poses."""
        cfg = self.config
        # 1. The heading: per MAV, the median yaw of the window registrations nearby,
        #    applied about each window's mean camera position.
        mid2 = np.array(_window_mid2_ns(windows), dtype=np.int64)
        yaws = np.full(len(windows), np.nan)
        if cfg.refine_yaw:
            for i, w in enumerate(windows):
                pair = self._window_clouds(w, target)
                if pair is not None:
                    yaws[i] = self._window_yaw(*pair)
        grp = np.asarray(groups, dtype=np.int64)
        yaw_of = np.zeros(len(windows))
        for g in np.unique(grp):
            ix = np.flatnonzero(grp == g)
            yaw_of[ix] = _yaw_medians(yaws[ix], mid2[ix], cfg.refine_yaw_window_s)
        centres = np.array([_window_centre(w) for w in windows]).reshape(-1, 3)
        T_yaw = [_yaw_about(y, c) for y, c in zip(yaw_of, centres, strict=True)]
        # 2. The translations of all windows together, with the common frame's yaw.
        sources: list[np.ndarray | None] = []
        for w, Ty in zip(windows, T_yaw, strict=True):
            pts = voxel_downsample(np.concatenate(
                [transform_points(Ty @ f.T_world_cam_est, f.points_cam) for f in w]),
                cfg.refine_source_voxel_m or cfg.merge_voxel_m)
            sources.append(pts if pts.shape[0] >= 50 else None)
        t0 = {g: int(mid2[np.flatnonzero(grp == g)[0]]) for g in set(groups)}
        t_s = np.array([(m2 - t0[g]) * 0.5e-9 for m2, g in zip(mid2, groups, strict=True)])
        fit = chain_translations(
            sources, t_s, target, prior_sigma_m=cfg.refine_prior_sigma_m,
            drift_sigma_m=cfg.refine_drift_sigma_m, bias_sigma_m=cfg.refine_bias_sigma_m,
            groups=groups, yaw_sigma_rad=cfg.refine_common_yaw_sigma_rad, centres_xyz=centres,
            gates_m=cfg.refine_gates_m, pairs_per_sample=cfg.refine_pairs_per_sample)
        self.common_yaw_rad = fit.yaw_rad
        out: list[FrameRecord] = []
        for w, Ty, c in zip(windows, T_yaw, fit.shifts, strict=True):
            dT = Ty.copy()
            dT[:3, 3] += c
            out += [replace(f, T_world_cam_refined=dT @ f.T_world_cam_est) for f in w]
        return out

    def _window_clouds(self, window: list[FrameRecord], target: RegistrationTarget
                       ) -> tuple[np.ndarray, RegistrationTarget] | None:
        """The window's points as placed (source) and the prepared UGV cloud (target);
        None with too few points to register (of either, the target's within
        ``refine_margin_m`` of the source's bounding box)."""
        cfg = self.config
        src = voxel_downsample(
            np.concatenate([transform_points(f.T_world_cam_est, f.points_cam) for f in window]),
            cfg.merge_voxel_m,
        )
        if src.shape[0] < 50:
            return None
        lo = src.min(axis=0) - cfg.refine_margin_m
        hi = src.max(axis=0) + cfg.refine_margin_m
        pts = target.points
        if int(np.count_nonzero(np.all((pts >= lo) & (pts <= hi), axis=1))) < 50:
            return None
        return src, target

    def _window_yaw(self, src: np.ndarray, tgt: RegistrationTarget) -> float:
        """Yaw (rad) of a full registration of the window (NaN when refused: no
        convergence, too few inliers, a correction beyond what a localization error
        explains)."""
        cfg = self.config
        try:
            res = refine(src, tgt, voxel_m=cfg.merge_voxel_m,
                         max_correspondence_m=cfg.refine_max_correction_m,
                         max_correction_m=cfg.refine_max_correction_m,
                         max_correction_rad=cfg.refine_max_correction_rad,
                         min_inlier_fraction=cfg.refine_min_inlier_fraction,
                         source_voxel_m=cfg.refine_source_voxel_m)
        except ReconstructionError as exc:
            log.debug("window registration failed: %s", exc)
            return math.nan
        R = res.T_target_source[:3, :3]
        return float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])) if res.accepted \
            else math.nan


def _yaw_about(yaw_rad: float, centre_xyz: np.ndarray) -> np.ndarray:
    """A rotation by ``yaw_rad`` about the vertical through ``centre_xyz`` (4x4)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    out = np.eye(4)
    out[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    out[:3, 3] = centre_xyz - out[:3, :3] @ centre_xyz
    return out


def check_extrinsic(T: np.ndarray, what: str, *, tol: float = 1e-6) -> np.ndarray:
    """``T`` as a float 4x4 rigid transform (rotation orthonormal with det +1, last row
    0 0 0 1, finite); :class:`ReconstructionError` naming ``what`` otherwise."""
    M = np.asarray(T, dtype=np.float64)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ReconstructionError(f"{what}: not a finite 4x4 matrix")
    R = M[:3, :3]
    if (not np.allclose(R.T @ R, np.eye(3), atol=tol) or abs(np.linalg.det(R) - 1.0) > tol
            or not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=tol)):
        raise ReconstructionError(f"{what}: not a rigid transform (rotation and translation)")
    return M.copy()


def _window_centre(w: list[FrameRecord]) -> np.ndarray:
    return np.asarray(np.mean([f.T_world_cam_est[:3, 3] for f in w], axis=0), dtype=np.float64)


def _yaw_medians(yaws_rad: np.ndarray, mid2_ns: np.ndarray, window_s: float) -> list[float]:
    """Each window's yaw: the median of the finite ``yaws_rad`` of the windows whose mid
    stamps lie within ``window_s`` of its own (0 when there is none). ``mid2_ns``: twice
    the mid stamps (:func:`_window_mid2_ns`), compared exactly as integers."""
    window2 = 2 * ns_from_s(window_s)
    out = []
    for m in mid2_ns:
        near = yaws_rad[(np.abs(mid2_ns - m) <= window2) & np.isfinite(yaws_rad)]
        out.append(float(np.median(near)) if near.size else 0.0)
    return out


def _window_mid2_ns(windows: list[list[FrameRecord]]) -> list[int]:
    """Twice each window's mid stamp (its first and last frames' ``t_ns`` summed): the
    windows' time tests are exact integer comparisons, whatever the stamps' origin."""
    return [w[0].t_ns + w[-1].t_ns for w in windows]
