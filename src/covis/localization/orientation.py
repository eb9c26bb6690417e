"""Orientation of the realization from a UGV lidar cloud and the MAVs it sees.

The realization is known up to a rotation theta and a mirror.  For a candidate
(theta, mirror), MAV j's predicted position in the UGV body frame is
q_j = Rot(-psi) Rot(theta) M (p_j - p_ugv) (plane) at the MAV's height, with M = diag(1, +-1)
and psi the UGV's yaw in the common frame.  Score: sum_j |N_R(q_j)| / (|N_2R(q_j)| + 1), the
lidar points within R = R_MAV and 2 R of q_j counted with a k-d tree.  It is near 1 per MAV
where the prediction falls on a small isolated object, about 1/4 on a wall, 0 in free space:
we maximize it.

Search: the cloud is first cropped to the points that can be within 2R of some prediction
for ANY theta (a horizontal annulus and a height band: exact, the distance to the UGV does
not depend on theta); then a coarse sweep of both mirrors, then bisection refinement of the
best candidates, stopping when the step is below ``tolerance_rad``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from covis.errors import LocalizationError

__all__ = [
    "OrientationResult",
    "apply_orientation",
    "exhaustive_orientation",
    "mav_detections",
    "search_orientation",
]


@dataclass(frozen=True)
class OrientationResult:
    theta_rad: float          # common = Rot(theta) @ M @ gauge
    mirrored: bool            # M = diag(1, -1) if True
    score: float              # best score
    other_mirror_score: float  # best coarse score of the other mirror image (ambiguity check)
    n_visible: int
    n_evaluations: int        # candidate (theta, mirror) pairs scored
    n_points_used: int        # lidar points left after the exact crop


def _rot(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def apply_orientation(positions_gauge_xy: np.ndarray, theta_rad: float, mirrored: bool
                      ) -> np.ndarray:
    """Gauge-frame positions (N, 2) into the common frame."""
    p = np.asarray(positions_gauge_xy, dtype=float) * np.array([1.0, -1.0 if mirrored else 1.0])
    return np.asarray(p @ _rot(np.array(theta_rad)).T)


class _Scorer:
    def __init__(self, cloud: np.ndarray, rel_xy: np.ndarray, z: np.ndarray, ugv_yaw: float,
                 r: float, crop: bool) -> None:
        self.rel = rel_xy
        self.z = z
        self.yaw = ugv_yaw
        self.r = r
        pts = cloud
        if crop:
            rho = np.hypot(rel_xy[:, 0], rel_xy[:, 1])
            prho = np.hypot(pts[:, 0], pts[:, 1])
            keep = (prho >= rho.min() - 2 * r) & (prho <= rho.max() + 2 * r)
            keep &= (pts[:, 2] >= z.min() - 2 * r) & (pts[:, 2] <= z.max() + 2 * r)
            pts = pts[keep]
        self.n_points = len(pts)
        self.tree = cKDTree(pts) if len(pts) else None
        self.evaluations = 0

    def __call__(self, thetas: np.ndarray, mirrored: bool) -> np.ndarray:
        thetas = np.atleast_1d(np.asarray(thetas, dtype=float))
        self.evaluations += len(thetas)
        if self.tree is None:
            return np.zeros(len(thetas))
        m = np.array([1.0, -1.0 if mirrored else 1.0])
        body = np.einsum("kab,jb->kja", _rot(thetas - self.yaw), self.rel * m)  # (K, J, 2)
        q = np.concatenate([body, np.broadcast_to(self.z[None, :, None],
                                                  (*body.shape[:2], 1))], axis=2)
        q = q.reshape(-1, 3)
        n_r = self.tree.query_ball_point(q, self.r, return_length=True)
        n_2r = self.tree.query_ball_point(q, 2 * self.r, return_length=True)
        s = (np.asarray(n_r, dtype=float) / (np.asarray(n_2r, dtype=float) + 1.0))
        return np.asarray(s.reshape(len(thetas), -1).sum(axis=1))


def _inputs(cloud_xyz: np.ndarray, mav_rel_xy: np.ndarray, mav_z_m: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cloud = np.asarray(cloud_xyz, dtype=float).reshape(-1, 3)
    rel = np.asarray(mav_rel_xy, dtype=float).reshape(-1, 2)
    z = np.asarray(mav_z_m, dtype=float).reshape(-1)
    if len(rel) == 0 or len(rel) != len(z):
        raise LocalizationError("orientation search needs >= 1 visible MAV with a height")
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    return cloud, rel, z


def search_orientation(
    cloud_xyz: np.ndarray, mav_rel_xy: np.ndarray, mav_z_m: np.ndarray, *,
    ugv_yaw_rad: float = 0.0, r_mav_m: float = 0.25, coarse_steps: int = 72,
    tolerance_rad: float = 1e-3, refine_candidates: int = 3,
) -> OrientationResult:
    """Coarse-to-fine search of (theta, mirror) maximizing the lidar score.

    ``cloud_xyz``: points in the UGV body frame; ``mav_rel_xy``: (J, 2) MAV minus UGV
    position in the gauge frame; ``mav_z_m``: (J,) MAV heights in the body frame.
    """
    cloud, rel, z = _inputs(cloud_xyz, mav_rel_xy, mav_z_m)
    scorer = _Scorer(cloud, rel, z, ugv_yaw_rad, r_mav_m, crop=True)
    step = 2 * np.pi / coarse_steps
    grid = np.arange(coarse_steps) * step
    coarse = {m: scorer(grid, m) for m in (False, True)}
    cands = sorted(((float(coarse[m][k]), m, float(grid[k])) for m in (False, True)
                    for k in range(coarse_steps)), reverse=True)[:refine_candidates]
    best = (-1.0, False, 0.0)
    for score, mirrored, theta in cands:
        if score <= 0.0:
            continue
        h = step
        while h > tolerance_rad:  # exit condition: bracket narrower than the tolerance
            h /= 2.0
            trial = np.array([theta - h, theta + h])
            s = scorer(trial, mirrored)
            k = int(np.argmax(s))
            if s[k] > score:
                score, theta = float(s[k]), float(trial[k])
        if score > best[0]:
            best = (score, mirrored, theta)
    score, mirrored, theta = best if best[0] >= 0 else (0.0, False, 0.0)
    if score > 0.0:
        theta = _plateau_center(scorer, theta, mirrored, score, step, tolerance_rad)
    other = float(coarse[not mirrored].max())
    return OrientationResult(float(np.mod(theta, 2 * np.pi)), mirrored, max(score, 0.0), other,
                             len(rel), scorer.evaluations, scorer.n_points)


def _plateau_center(scorer: _Scorer, theta: float, mirrored: bool, score: float,
                    half_width: float, resolution: float) -> float:
    """The score is flat while every prediction stays inside its MAV's blob: return the
    middle of the contiguous run of best scores around ``theta``."""
    grid = theta + np.arange(-half_width, half_width + resolution / 2, resolution)
    s = scorer(grid, mirrored)
    top = s >= max(score, float(s.max())) - 1e-12
    k = int(np.argmin(np.abs(grid - theta)))
    if not top[k]:
        k = int(np.argmax(s))
    lo, hi = k, k
    while lo > 0 and top[lo - 1]:
        lo -= 1
    while hi < len(grid) - 1 and top[hi + 1]:
        hi += 1
    return float(0.5 * (grid[lo] + grid[hi]))


def exhaustive_orientation(
    cloud_xyz: np.ndarray, mav_rel_xy: np.ndarray, mav_z_m: np.ndarray, *,
    ugv_yaw_rad: float = 0.0, r_mav_m: float = 0.25, resolution_rad: float = 1e-3,
    crop: bool = False,
) -> OrientationResult:
    """Baseline: every theta on a ``resolution_rad`` grid, both mirrors; the full cloud,
    or with ``crop`` the same exact crop as :func:`search_orientation`."""
    cloud, rel, z = _inputs(cloud_xyz, mav_rel_xy, mav_z_m)
    scorer = _Scorer(cloud, rel, z, ugv_yaw_rad, r_mav_m, crop=crop)
    grid = np.arange(0.0, 2 * np.pi, resolution_rad)
    s = {m: scorer(grid, m) for m in (False, True)}
    mirrored = bool(s[True].max() > s[False].max())
    k = int(np.argmax(s[mirrored]))
    return OrientationResult(float(grid[k]), mirrored, float(s[mirrored][k]),
                             float(s[not mirrored].max()), len(rel), scorer.evaluations,
                             scorer.n_points)


def mav_detections(
    cloud_xyz: np.ndarray, predicted_xyz: np.ndarray, *, r_mav_m: float = 0.25,
    min_points: int = 5, min_isolation: float = 0.8, iterations: int = 5,
) -> np.ndarray:
    """Centre of the lidar blob of each MAV near its predicted position (body frame).

    From each prediction (J, 3), the mean of the points within ``r_mav_m`` is taken and
    the ball moved onto it (mean shift, ``iterations`` times: the ball does not cut the
    blob off on the side the prediction is wrong). The blob is a detection when at
    least ``min_points`` points are within ``r_mav_m`` of its centre and they are
    isolated: n(R) / (n(2 R) + 1) >= ``min_isolation`` (about 1 for a small object in
    free space, low next to a wall or another MAV). The lidar sees the MAV's front; its
    visible surface is symmetric about the ray to the MAV's centre, so the blob centre's
    *bearing* is the MAV's (its range is short by about half the radius). (J, 3), NaN
    rows where no detection.
    """
    cloud = np.asarray(cloud_xyz, dtype=float).reshape(-1, 3)
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    pred = np.asarray(predicted_xyz, dtype=float).reshape(-1, 3)
    out = np.full(pred.shape, np.nan)
    if len(cloud) == 0:
        return out
    tree = cKDTree(cloud)
    for j, q in enumerate(pred):
        c = q
        for _ in range(max(iterations, 1)):
            idx = tree.query_ball_point(c, r_mav_m)
            if len(idx) < min_points:
                break
            c = cloud[idx].mean(axis=0)
        n_r = int(tree.query_ball_point(c, r_mav_m, return_length=True))
        n_2r = int(tree.query_ball_point(c, 2 * r_mav_m, return_length=True))
        if n_r >= min_points and n_r / (n_2r + 1.0) >= min_isolation:
            out[j] = c
    return out
