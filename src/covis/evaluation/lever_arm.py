"""Evaluation-only antenna lever arm and range model (fitted against ground truth).

The truth of a node is its mocap body origin, but the UWB antenna may sit at a body-frame
offset ``l`` from it.  Fitting ``l`` (common to all nodes, like a sensor-to-body
extrinsic) jointly with the per-epoch rigid alignments changes only what "truth" means in
the evaluation; nothing here is ever fed to the estimator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from covis.errors import EvaluationError
from covis.localization.rigid_alignment import rotation_2d, weighted_kabsch_2d

__all__ = ["LeverArmEvaluation", "RangeModelFit", "fit_lever_arm_alignment", "fit_range_model"]


def _align_batch(a: np.ndarray, b: np.ndarray, w: np.ndarray, allow_reflection: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-epoch weighted rigid alignment a -> b, vectorized over epochs.

    a, b: (T, N, 2); w: (T, N) 0/1; allow_reflection: (T,) bool.
    Returns the residual vectors (T, N, 2) (zero where w == 0) and the reflected flags (T,).
    """
    fit = weighted_kabsch_2d(a, b, w, allow_reflection=allow_reflection)
    return fit.residuals_m * w[..., None], fit.reflected


@dataclass(frozen=True)
class LeverArmEvaluation:
    """Accuracy against the antenna-frame truth p + R(yaw) l, l fitted (evaluation only).

    ``errors_m`` is (T, N) with NaN where a node has no truth at an epoch;
    ``heldout_rmse_m[n]``: node n's RMSE when l is fitted without node n (leave-one-out)
    and then used for all nodes in the same per-epoch alignment; ``heldout_lever_arm_m[n]``
    is that l.
    """

    lever_arm_m: np.ndarray                       # (2,) body frame (x forward, y left)
    nodes: tuple[str, ...]
    errors_m: np.ndarray                          # (T, N)
    reflected: np.ndarray                         # (T,) per-epoch mirror used
    rmse_m: float
    per_node_rmse_m: dict[str, float]
    body_rmse_m: float                            # same epochs/alignment, l = 0
    heldout_rmse_m: dict[str, float]
    heldout_lever_arm_m: dict[str, np.ndarray]


def _lever_fit(est: np.ndarray, pos: np.ndarray, yaw: np.ndarray, w: np.ndarray,
               refl: np.ndarray) -> np.ndarray:
    cy, sy = np.cos(yaw), np.sin(yaw)

    def residual(l_m: np.ndarray) -> np.ndarray:
        ant = pos + np.stack([cy * l_m[0] - sy * l_m[1], sy * l_m[0] + cy * l_m[1]], -1)
        return _align_batch(est, ant, w, refl)[0].reshape(-1)

    # observability: the Jacobian of the antenna positions wrt l after removing each
    # epoch's mean (a common R l is a translation, absorbed by the alignment)
    jac = np.stack([np.stack([cy, sy], -1), np.stack([-sy, cy], -1)], -1)  # (T, N, 2, 2)
    sw = w.sum(axis=1)[:, None, None, None]
    jc = (jac - (w[..., None, None] * jac).sum(axis=1, keepdims=True) / sw) * w[..., None, None]
    info = np.einsum("tnki,tnkj->ij", jc, jc)
    if np.linalg.eigvalsh(info)[0] < 1e-6 * max(float(w.sum()), 1.0):
        raise EvaluationError("lever arm not observable: the nodes' yaws do not differ "
                                "enough at the evaluated epochs")
    sol = least_squares(residual, np.zeros(2), method="lm", x_scale=0.1)
    return np.asarray(sol.x, dtype=float)


def fit_lever_arm_alignment(
    est_xy: np.ndarray, truth_xy: np.ndarray, truth_yaw_rad: np.ndarray,
    nodes: Sequence[str], *, valid: np.ndarray | None = None,
    allow_reflection: bool | np.ndarray = True, heldout: bool = True,
) -> LeverArmEvaluation:
    """Fit one body-frame lever arm l (shared by all nodes) with per-epoch rigid alignments.

    Minimizes sum_t sum_n |A_t est_tn + b_t - (p_tn + R(yaw_tn) l)|^2 over l and the
    per-epoch rigid (A_t, b_t) (a hand-eye style evaluation alignment: 2 parameters for
    the whole recording, like evo's alignment options): variable projection, each
    alignment in closed form, l by Levenberg-Marquardt.  est_xy, truth_xy: (T, N, 2);
    truth_yaw_rad: (T, N); valid: (T, N) bool (default: all finite).  ``allow_reflection``
    per epoch or for all.  Evaluation only: the estimate is not changed.
    """
    est = np.asarray(est_xy, dtype=float)
    pos = np.asarray(truth_xy, dtype=float)
    yaw = np.asarray(truth_yaw_rad, dtype=float)
    names = tuple(str(n) for n in nodes)
    if est.ndim != 3 or est.shape[2] != 2 or pos.shape != est.shape or yaw.shape != est.shape[:2]:
        raise EvaluationError("lever arm fit needs est/truth (T, N, 2) and yaw (T, N)")
    if len(names) != est.shape[1]:
        raise EvaluationError("lever arm fit: one name per node column")
    ok = np.all(np.isfinite(est), -1) & np.all(np.isfinite(pos), -1) & np.isfinite(yaw)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    keep = ok.sum(axis=1) >= 3
    if not np.any(keep):
        raise EvaluationError("lever arm fit needs epochs with >= 3 nodes with truth")
    refl = np.broadcast_to(np.asarray(allow_reflection, dtype=bool), (len(est),))[keep]
    est, pos, yaw, ok = (np.where(ok[..., None], est, 0.0)[keep],
                         np.where(ok[..., None], pos, 0.0)[keep],
                         np.where(ok, yaw, 0.0)[keep], ok[keep])
    w = ok.astype(float)

    def errors(l_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = rotation_2d(yaw) @ l_m
        res, mirrored = _align_batch(est, pos + r, w, refl)
        return np.where(ok, np.linalg.norm(res, axis=-1), np.nan), mirrored

    def rms(e: np.ndarray) -> float:
        return float(np.sqrt(np.nanmean(e**2)))

    lever = _lever_fit(est, pos, yaw, w, refl)
    err, mirrored = errors(lever)
    err_body, _ = errors(np.zeros(2))
    held: dict[str, float] = {}
    held_l: dict[str, np.ndarray] = {}
    if heldout:
        for j, n in enumerate(names):
            w_j = w.copy()
            w_j[:, j] = 0.0
            use = w_j.sum(axis=1) >= 3
            if not np.any(ok[:, j]) or not np.any(use):
                continue
            l_j = _lever_fit(est[use], pos[use], yaw[use], w_j[use], refl[use])
            held_l[n] = l_j
            held[n] = rms(errors(l_j)[0][:, j])
    full_err = np.full(np.asarray(est_xy).shape[:2], np.nan)
    full_err[keep] = err
    full_refl = np.zeros(len(keep), dtype=bool)
    full_refl[keep] = mirrored
    return LeverArmEvaluation(
        lever_arm_m=lever, nodes=names, errors_m=full_err, reflected=full_refl,
        rmse_m=rms(err),
        per_node_rmse_m={n: rms(err[:, j]) for j, n in enumerate(names) if np.any(ok[:, j])},
        body_rmse_m=rms(err_body), heldout_rmse_m=held, heldout_lever_arm_m=held_l)


@dataclass(frozen=True)
class RangeModelFit:
    """r_ab = s |(p_a + R(yaw_a) l) - (p_b + R(yaw_b) l)| + c, least squares (diagnostic)."""

    lever_arm_m: np.ndarray          # (2,) body frame; zeros when not fitted
    scale: float                     # 1.0 when not fitted
    offset_m: float
    residual_rms_m: float
    n_ranges: int
    # node -> RMS residual of the ranges touching the node when the model is fitted
    # without them (leave-one-node-out)
    heldout_residual_rms_m: dict[str, float]


def fit_range_model(ranges_m: np.ndarray, pairs: np.ndarray, body_xy: np.ndarray,
                    yaw_rad: np.ndarray, nodes: Sequence[str], *, lever_arm: bool = True,
                    scale: bool = False, heldout: bool = True) -> RangeModelFit:
    """Fit ranges against truth distances of static nodes (evaluation diagnostic only).

    ranges_m: (E,) ranges between node indices pairs (E, 2); body_xy (N, 2), yaw_rad (N,)
    the truth poses of the N nodes.  Free parameters: the offset c, optionally the lever
    arm l (shared by all nodes) and a scale s.
    """
    r = np.asarray(ranges_m, dtype=float).reshape(-1)
    e = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    p = np.asarray(body_xy, dtype=float).reshape(-1, 2)
    y = np.asarray(yaw_rad, dtype=float).reshape(-1)
    names = tuple(str(n) for n in nodes)
    if len(r) != len(e) or len(y) != len(p) or len(names) != len(p):
        raise EvaluationError("range model fit: inconsistent array sizes")
    rot = rotation_2d(y)

    def unpack(th: np.ndarray) -> tuple[np.ndarray, float, float]:
        l_m = th[:2] if lever_arm else np.zeros(2)
        return l_m, float(th[2 * lever_arm]) if scale else 1.0, float(th[-1])

    def solve(use: np.ndarray) -> tuple[np.ndarray, float, float]:
        x0 = np.array([0.0, 0.0] * lever_arm + [1.0] * scale + [0.0])
        if int(use.sum()) < len(x0):
            raise EvaluationError("range model fit: too few ranges for its parameters")
        sol = least_squares(lambda th: resid(*unpack(th))[use], x0, method="lm")
        return unpack(np.asarray(sol.x, dtype=float))

    def resid(l_m: np.ndarray, s: float, c: float) -> np.ndarray:
        ant = p + rot @ l_m
        return np.asarray(s * np.linalg.norm(ant[e[:, 0]] - ant[e[:, 1]], axis=1) + c - r)

    everything = np.ones(len(r), dtype=bool)
    l_m, s, c = solve(everything)
    held: dict[str, float] = {}
    if heldout:
        for k, n in enumerate(names):
            touch = (e[:, 0] == k) | (e[:, 1] == k)
            if not touch.any():
                continue
            held[n] = float(np.sqrt(np.mean(resid(*solve(~touch))[touch] ** 2)))
    return RangeModelFit(l_m, s, c, float(np.sqrt(np.mean(resid(l_m, s, c) ** 2))), len(r),
                         held)
