"""Planar registration of a ground robot's lidar scans and the pose graph of its sweep.

A UGV that turns in place places each lidar scan with its odometry pose (x, y, yaw).
The odometry's yaw drifts with time (0.5 deg/min for a T265-class VIO), so a cloud
built from those poses is rotated against the frame the odometry started in by the
drift at the scan's time. Two steps remove it:

- :func:`register_planar` aligns one scan (points in the robot's body frame) onto a
  target cloud in the three planar degrees of freedom: Gauss-Newton on the
  point-to-plane residuals ``n . (R(yaw) p + t - q)`` of the nearest target points
  within a gate, Huber-weighted on a robust residual scale. It is degeneracy-aware:
  the normal matrix is split into its eigen-directions (yaw scaled by the scan's
  lever arm, so that all three count effective pairs), and a direction with fewer
  than ``min_direction_pairs`` effective pairs (a scan that sees one wall says
  nothing along the wall) keeps the initial pose and gets no information.
- :func:`correct_sweep` solves a linear pose graph over the corrections to the
  odometry poses: a zero-mean prior on the first scan's correction (the odometry's
  drift bound at that time), one factor per consecutive pair (the odometry increment,
  its sigma from the drift rate over the interval) and one per registered scan (its
  pose against the reference with the registration's information), with the drift
  rate over the sweep as one more unknown (the odometry's yaw error grows at a
  constant rate plus a random walk). The correction is small (degrees), so the
  increments are linearised about the odometry.

The reference is the cloud whose frame is the one wanted: a scan taken where the
odometry started (its frame is then the odometry frame itself) or the sweep's own
first scan (the sweep is then made consistent with itself: the loop closes where the
UGV turns back to its start heading).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from covis.errors import ReconstructionError
from covis.reconstruction.geometry import as_points
from covis.reconstruction.merge import RegistrationTarget
from covis.rotations import wrap_angle

__all__ = ["PlanarFit", "SweepCorrection", "correct_sweep", "planar_transform",
           "register_planar"]

_J = np.array([[0.0, -1.0], [1.0, 0.0]])    # 90-degree rotation (d R(yaw) / d yaw)


def _rot2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def planar_transform(pose: Sequence[float] | np.ndarray, z_m: float = 0.0) -> np.ndarray:
    """4x4 transform of a planar pose ``(x, y, yaw)`` (z up; height ``z_m``)."""
    x, y, yaw = (float(v) for v in pose)
    T = np.eye(4)
    T[:2, :2] = _rot2(yaw)
    T[:3, 3] = (x, y, z_m)
    return T


@dataclass(frozen=True, eq=False)
class PlanarFit:
    """A scan registered onto a target: its pose ``(x, y, yaw)`` in the target's frame
    and the information matrix of that pose (3x3, in m and rad; zero along the
    directions the scan does not constrain)."""

    pose: np.ndarray
    information: np.ndarray
    pairs: int            # correspondences within the gate at the end
    rmse_m: float         # point-to-plane RMS residual of those pairs
    constrained: int      # number of constrained directions (1-3; the yaw always)
    overlap: float = 1.0  # fraction of the scan's points within the gate of the target


def register_planar(
    points_body: np.ndarray,
    target: RegistrationTarget,
    init_pose: Sequence[float] | np.ndarray,
    *,
    gate_m: float = 0.25,
    iterations: int = 30,
    huber_sigmas: float = 1.5,
    residual_floor_m: float = 0.01,
    min_pairs: int = 50,
    min_overlap: float = 0.5,
    min_direction_pairs: float = 50.0,
    min_direction_ratio: float = 0.05,
    information_inflation: float = 10.0,
    max_normal_z: float = 0.5,
) -> PlanarFit | None:
    """Point-to-plane registration of ``points_body`` (robot body frame) onto
    ``target`` in x, y and yaw from ``init_pose``; None with fewer than ``min_pairs``
    correspondences within ``gate_m`` on surfaces whose normal has a vertical
    component of at most ``max_normal_z`` (walls and obstacle sides; the ground fixes
    none of the three). Only the constrained directions move from ``init_pose``
    (:func:`_constrained_basis`); None when the yaw is not constrained (a translation
    alone would take up the yaw's error). ``information_inflation`` divides the information (the pairs
    of neighbouring beams are not independent)."""
    pts = as_points(points_body, "scan")
    if not (gate_m > 0 and iterations >= 1 and huber_sigmas > 0 and residual_floor_m > 0
            and information_inflation >= 1):
        raise ReconstructionError("register_planar: gate, iterations, Huber threshold and "
                                  "residual floor must be positive, the inflation >= 1")
    pose = np.array([float(v) for v in init_pose], dtype=np.float64)
    xy, z = pts[:, :2], pts[:, 2]
    info = np.zeros((3, 3))
    s = residual_floor_m
    pairs = 0
    rmse = float("nan")
    for it in range(iterations + 1):
        rxy = xy @ _rot2(pose[2]).T                       # rotated, about the robot
        p = np.column_stack((rxy + pose[:2], z))
        d, j = target.tree.query(p, k=1, distance_upper_bound=gate_m)
        ok = np.isfinite(d)
        overlap = float(np.mean(ok))
        if overlap < min_overlap:
            return None
        n = target.normals[j[ok]]
        # only the walls' and the obstacles' sides: the ground's normals (up to their
        # noise) say nothing about x, y or yaw
        side = np.abs(n[:, 2]) <= max_normal_z
        ok[ok] = side
        n = n[side]
        pairs = int(np.count_nonzero(ok))
        if pairs < min_pairs:
            return None
        r = np.einsum("ij,ij->i", n, p[ok] - target.points[j[ok]])
        rmse = float(np.sqrt(np.mean(r**2)))
        if it == iterations:
            break
        s = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), residual_floor_m)
        a = np.abs(r) / s
        w = np.where(a <= huber_sigmas, 1.0, huber_sigmas / np.maximum(a, 1e-12))
        jyaw = np.einsum("ij,ij->i", n[:, :2], rxy[ok] @ _J.T)
        basis = _constrained_basis(n[:, :2], rxy[ok], jyaw, w, min_direction_pairs,
                                   min_direction_ratio)
        if basis.shape[1] == 0 or basis[2, -1] != 1.0:
            return None     # without the yaw a translation would take up its error
        Jm = np.column_stack((n[:, 0], n[:, 1], jyaw)) @ basis
        Hb = (Jm * w[:, None]).T @ Jm
        step = basis @ np.linalg.solve(Hb, (Jm * (w * r)[:, None]).sum(axis=0))
        pose = pose - step
        pose[2] = wrap_angle(pose[2])
        info = basis @ Hb @ basis.T / (s**2 * information_inflation)
        if np.abs(step[:2]).max() < 1e-5 and abs(step[2]) < 1e-6:
            break
    return PlanarFit(pose, 0.5 * (info + info.T), pairs, rmse, basis.shape[1], overlap)


def _constrained_basis(n_xy: np.ndarray, rxy: np.ndarray, jyaw: np.ndarray, w: np.ndarray,
                       min_pairs: float, min_ratio: float) -> np.ndarray:
    """Columns spanning the constrained directions of ``(x, y, yaw)``: the translations
    along which the normals count enough effective pairs (at least ``min_pairs`` and
    ``min_ratio`` of the best direction's: the normals' noise alone gives a few per cent
    along a wall), then the yaw if what the pairs say about it beyond those
    translations (its Schur complement, at the scan's lever arm) counts as many."""
    ew, ev = np.linalg.eigh((n_xy * w[:, None]).T @ n_xy)
    T = ev[:, ew >= max(min_pairs, min_ratio * float(ew[-1]))]
    cols = [np.r_[T[:, k], 0.0] for k in range(T.shape[1])]
    lever2 = max(float(np.mean(np.sum(rxy**2, axis=1))), 1e-6)
    jt = n_xy @ T
    a = jt * w[:, None]
    hyy = float(np.sum(w * jyaw**2))
    if T.shape[1]:
        hty = a.T @ jyaw
        hyy -= float(hty @ np.linalg.solve(a.T @ jt, hty))
    if hyy / lever2 >= min_pairs:
        cols.append(np.array([0.0, 0.0, 1.0]))
    return np.array(cols, dtype=np.float64).reshape(-1, 3).T


@dataclass(frozen=True, eq=False)
class SweepCorrection:
    """The corrected scan poses ``(n, 3)`` and the correction of each to its odometry
    pose (``poses - odometry``, yaw wrapped)."""

    poses: np.ndarray
    delta: np.ndarray
    registered: int       # scans with a registration factor


def correct_sweep(
    odometry: np.ndarray,
    t_s: np.ndarray,
    fits: Sequence[PlanarFit | None],
    *,
    prior_sigma_xy_m: float,
    prior_sigma_yaw_rad: float,
    yaw_drift_rad_s: float,
    yaw_walk_rad_sqrt_s: float = 2e-4,
    yaw_floor_rad: float = 1e-6,
    xy_drift_fraction: float = 0.02,
    xy_floor_m: float = 1e-3,
) -> SweepCorrection:
    """Linear pose graph over the corrections ``delta_k`` to the odometry poses
    ``(n, 3)`` at ``t_s`` (s) and the odometry's yaw drift rate ``omega`` over the
    sweep: prior ``N(0, sigma^2)`` on ``delta_0`` and ``N(0, yaw_drift_rad_s^2)`` on
    ``omega``; per consecutive pair ``delta_{k+1} - delta_k`` (xy also the increment
    turned by the yaw correction, linearised; yaw less ``omega dt``) with sigma
    ``yaw_walk_rad_sqrt_s sqrt(dt)`` (floored) in yaw and ``xy_drift_fraction`` of the
    step (floored) in x and y; per fit ``pose_k = fit.pose`` with the fit's
    information (of a fit that constrains one translation direction only its yaw,
    the translation marginalised out)."""
    odo = np.asarray(odometry, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    n = odo.shape[0]
    if t.shape[0] != n or len(fits) != n:
        raise ReconstructionError("correct_sweep: odometry, stamps and fits differ in length")
    if not (prior_sigma_xy_m > 0 and prior_sigma_yaw_rad > 0 and yaw_drift_rad_s > 0):
        raise ReconstructionError("correct_sweep: the priors' sigmas must be positive")
    if n == 0:
        return SweepCorrection(odo.copy(), np.zeros((0, 3)), 0)
    m = 3 * n                                     # the unknowns: delta (3n), omega
    A = np.zeros((m + 1, m + 1))
    b = np.zeros(m + 1)
    A[0:2, 0:2] += np.eye(2) / prior_sigma_xy_m**2
    A[2, 2] += 1.0 / prior_sigma_yaw_rad**2
    A[m, m] += 1.0 / yaw_drift_rad_s**2
    for k in range(n - 1):
        dxy = odo[k + 1, :2] - odo[k, :2]
        dt = max(float(t[k + 1] - t[k]), 0.0)
        sy = max(yaw_walk_rad_sqrt_s * math.sqrt(dt), yaw_floor_rad)
        sxy = max(xy_drift_fraction * float(np.hypot(*dxy)), xy_floor_m)
        # residual rows: D @ [delta_k; delta_{k+1}; omega]
        D = np.zeros((3, 7))
        D[:2, 0:2] = -np.eye(2)
        D[:2, 2] = -(_J @ dxy)
        D[:2, 3:5] = np.eye(2)
        D[2, 2], D[2, 5], D[2, 6] = -1.0, 1.0, -dt
        W = np.diag([1 / sxy**2, 1 / sxy**2, 1 / sy**2])
        idx = np.r_[3 * k: 3 * k + 6, m]
        A[np.ix_(idx, idx)] += D.T @ W @ D
    registered = 0
    for k, fit in enumerate(fits):
        if fit is None or fit.constrained == 0:
            continue
        registered += 1
        e = fit.pose - odo[k]
        e[2] = wrap_angle(e[2])
        info = fit.information
        if fit.constrained < 3:
            # one translation direction only: its direction is as noisy as the normals
            # that tilt it, so of that fit only the yaw is kept (translation marginalised)
            yy = float(info[2, 2] - info[2, :2] @ np.linalg.pinv(info[:2, :2]) @ info[:2, 2])
            info = np.diag([0.0, 0.0, max(yy, 0.0)])
        sl = slice(3 * k, 3 * k + 3)
        A[sl, sl] += info
        b[sl] += info @ e
    delta = np.linalg.solve(A, b)[:m].reshape(n, 3)
    poses = odo + delta
    poses[:, 2] = wrap_angle(poses[:, 2])
    return SweepCorrection(poses, delta, registered)
