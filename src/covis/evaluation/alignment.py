"""Evaluation against ground truth: 2D rigid alignment and error statistics."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covis.errors import EvaluationError

__all__ = ["Alignment2D", "ErrorStats", "align_2d", "error_stats", "kabsch_angle_rad"]


@dataclass(frozen=True)
class Alignment2D:
    rotation: np.ndarray     # (2, 2) orthogonal (det -1 when reflected)
    translation: np.ndarray  # (2,)
    reflected: bool
    errors_m: np.ndarray     # (n,) per-point error after alignment

    def apply(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(np.asarray(p, dtype=float) @ self.rotation.T + self.translation)


def align_2d(est_xy: np.ndarray, true_xy: np.ndarray, *, allow_reflection: bool = True
             ) -> Alignment2D:
    """Least-squares rigid alignment est -> true (Kabsch / Umeyama without scale).

    With ``allow_reflection`` the best of the proper and the mirrored alignment is kept
    (a realization in the origin/axis gauge is defined only up to a mirror).
    """
    a = np.asarray(est_xy, dtype=float).reshape(-1, 2)
    b = np.asarray(true_xy, dtype=float).reshape(-1, 2)
    if len(a) != len(b) or len(a) < 2:
        raise EvaluationError("alignment needs >= 2 matching points")
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ma).T @ (b - mb)
    u, _, vt = np.linalg.svd(h)
    best: Alignment2D | None = None
    for det in ((1.0, -1.0) if allow_reflection else (1.0,)):
        d = np.diag([1.0, det * np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])
        r = vt.T @ d @ u.T
        t = mb - ma @ r.T
        err = np.linalg.norm(a @ r.T + t - b, axis=1)
        cand = Alignment2D(r, t, bool(np.linalg.det(r) < 0), err)
        if best is None or float(np.sum(err**2)) < float(np.sum(best.errors_m**2)):
            best = cand
    assert best is not None
    return best


@dataclass(frozen=True)
class ErrorStats:
    rmse_m: float
    median_m: float
    p90_m: float
    n: int


def error_stats(errors_m: np.ndarray) -> ErrorStats:
    e = np.asarray(errors_m, dtype=float).reshape(-1)
    if len(e) == 0:
        return ErrorStats(float("nan"), float("nan"), float("nan"), 0)
    return ErrorStats(float(np.sqrt(np.mean(e**2))), float(np.median(e)),
                      float(np.percentile(e, 90)), len(e))


def kabsch_angle_rad(est_xy: np.ndarray, true_xy: np.ndarray) -> tuple[float, bool]:
    """(|angle| of the best proper 2D rotation est -> true, whether a mirror fits better)."""
    a = est_xy - est_xy.mean(axis=0)
    b = true_xy - true_xy.mean(axis=0)
    H = a.T @ b
    angle = math.atan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
    # residual of the best rotation vs the best reflection
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    res_rot = float(np.sum((a @ R.T - b) ** 2))
    U, _, Vt = np.linalg.svd(H)
    R_any = Vt.T @ U.T
    res_any = float(np.sum((a @ R_any.T - b) ** 2))
    mirrored = bool(np.linalg.det(R_any) < 0 and res_any < 0.5 * res_rot)
    return abs(angle), mirrored
