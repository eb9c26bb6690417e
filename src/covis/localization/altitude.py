"""Altitude fusion: the range finder unless it disagrees with the UWB+VIO height."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

__all__ = ["AltitudeEstimate", "AltitudeSource", "fuse_altitude", "uwb_height_m"]


class AltitudeSource(StrEnum):
    RANGEFINDER = "rangefinder"
    UWB_VIO = "uwb_vio"
    STATIC = "static"
    NONE = "none"


@dataclass(frozen=True)
class AltitudeEstimate:
    height_m: float
    source: AltitudeSource
    disagreement_m: float | None  # |range finder - UWB+VIO| when both exist


def fuse_altitude(
    rangefinder_m: float | None, uwb_vio_m: float | None, *, threshold_m: float = 1.0
) -> AltitudeEstimate:
    """Take the range-finder height unless |rf - uwb_vio| > threshold_m, then UWB+VIO.

    A missing or non-finite range finder reading (dropout) falls back to UWB+VIO; with
    neither, the height is 0 and the source ``none``.
    """
    rf = rangefinder_m if rangefinder_m is not None and math.isfinite(rangefinder_m) else None
    uv = uwb_vio_m if uwb_vio_m is not None and math.isfinite(uwb_vio_m) else None
    if rf is not None and rf < 0:
        rf = None
    if rf is None and uv is None:
        return AltitudeEstimate(0.0, AltitudeSource.NONE, None)
    if rf is None:
        assert uv is not None
        return AltitudeEstimate(uv, AltitudeSource.UWB_VIO, None)
    if uv is None:
        return AltitudeEstimate(rf, AltitudeSource.RANGEFINDER, None)
    gap = abs(rf - uv)
    if gap > threshold_m:
        return AltitudeEstimate(uv, AltitudeSource.UWB_VIO, gap)
    return AltitudeEstimate(rf, AltitudeSource.RANGEFINDER, gap)


def uwb_height_m(
    ranges_m: np.ndarray, planar_distances_m: np.ndarray, other_heights_m: np.ndarray,
    *, min_ratio: float = 0.3,
) -> float | None:
    """Height of a node from its 3D ranges and planar distances to nodes of known height.

    For each edge, dh^2 = d^2 - d_xy^2; only edges where the vertical part is a sizeable
    share of the range (|dh|/d >= min_ratio) constrain the height; returns the median
    over them of other_height + dh, or None if no edge qualifies.
    """
    d = np.asarray(ranges_m, dtype=float)
    dxy = np.asarray(planar_distances_m, dtype=float)
    dh2 = d**2 - dxy**2
    ok = (dh2 > 0) & (d > 0)
    ok &= np.sqrt(np.where(ok, dh2, 0.0)) >= min_ratio * np.where(d > 0, d, 1.0)
    if not np.any(ok):
        return None
    return float(np.median(np.asarray(other_heights_m, dtype=float)[ok] + np.sqrt(dh2[ok])))
