"""3D UWB ranges to planar ranges with the fused heights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ProjectedRanges", "project_ranges"]


@dataclass(frozen=True)
class ProjectedRanges:
    d_xy_m: np.ndarray            # planar ranges sqrt(max(d^2 - dh^2, 0))
    sigma_xy_m: np.ndarray        # first-order propagated sigma: sigma * d / d_xy (inf if d_xy = 0)
    ill_conditioned: np.ndarray   # bool: near-vertical, |dh| / d > ratio (or dh > d)


def project_ranges(
    ranges_m: np.ndarray, dh_m: np.ndarray, sigma_m: np.ndarray | float = 0.1,
    *, ill_conditioned_ratio: float = 0.9,
) -> ProjectedRanges:
    """d_xy = sqrt(max(d^2 - dh^2, 0)); flag |dh|/d > ratio where d_xy is ill-conditioned.

    d(d_xy)/d(d) = d / d_xy grows without bound as the range becomes vertical, so the
    planar range carries an inflated error there.
    """
    d = np.asarray(ranges_m, dtype=float)
    dh = np.abs(np.asarray(dh_m, dtype=float))
    dxy = np.sqrt(np.maximum(d**2 - dh**2, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(dxy > 0, d / np.where(dxy > 0, dxy, 1.0), np.inf)
        ratio = np.where(d > 0, dh / np.where(d > 0, d, 1.0), np.inf)
    ill = ratio > ill_conditioned_ratio
    sigma = np.broadcast_to(np.asarray(sigma_m, dtype=float), d.shape) * gain
    return ProjectedRanges(dxy, sigma, ill)
