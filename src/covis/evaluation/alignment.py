"""Evaluation against ground truth: 2D rigid alignment and error statistics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covis.errors import EvaluationError
from covis.localization.rigid_alignment import weighted_kabsch_2d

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
    (a realization in the origin/axis gauge is defined only up to a mirror).  The fit is
    :func:`covis.localization.rigid_alignment.weighted_kabsch_2d` with unit weights.
    """
    a = np.asarray(est_xy, dtype=float).reshape(-1, 2)
    b = np.asarray(true_xy, dtype=float).reshape(-1, 2)
    if len(a) != len(b) or len(a) < 2:
        raise EvaluationError("alignment needs >= 2 matching points")
    fit = weighted_kabsch_2d(a, b, allow_reflection=allow_reflection)
    return Alignment2D(fit.rotation, fit.translation, bool(fit.reflected), fit.errors_m)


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
    """(|angle| of the best proper 2D rotation est -> true, whether a mirror fits better:
    its squared residual below half the proper rotation's)."""
    proper = weighted_kabsch_2d(est_xy, true_xy)
    best = weighted_kabsch_2d(est_xy, true_xy, allow_reflection=True)
    mirrored = bool(best.reflected and float(best.sse) < 0.5 * float(proper.sse))
    return abs(float(proper.angle_rad)), mirrored
