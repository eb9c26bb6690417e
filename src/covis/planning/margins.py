"""The FoV margin the planner keeps, from the predicted localization uncertainty.

The planner keeps every MAV ``planner.fov_margin_rad`` inside each half of the tracker's
horizontal FoV (and of its vertical FoV). A position error of ``sigma_xy_m`` (1 sigma,
per axis, of the MAV relative to its tracker) seen from ``range_m`` away moves the
bearing by up to ``atan(sigma / range)``; a yaw error of the tracker adds to it. The
margin is ``k_sigma`` times their sum, at the closest range the MAVs come to.
"""

from __future__ import annotations

import math

from covis.errors import PlanningError

__all__ = ["fov_margin_rad"]


def fov_margin_rad(sigma_xy_m: float, min_range_m: float, *, yaw_sigma_rad: float = 0.0,
                   k_sigma: float = 3.0) -> float:
    """``k_sigma * (atan(sigma_xy_m / min_range_m) + yaw_sigma_rad)`` (module doc)."""
    for name, value in (("sigma_xy_m", sigma_xy_m), ("yaw_sigma_rad", yaw_sigma_rad),
                        ("k_sigma", k_sigma)):
        if not (math.isfinite(value) and value >= 0.0):
            raise PlanningError(f"{name} must be finite and >= 0, got {value!r}")
    if not (math.isfinite(min_range_m) and min_range_m > 0.0):
        raise PlanningError(f"min_range_m must be finite and > 0, got {min_range_m!r}")
    return float(k_sigma * (math.atan2(sigma_xy_m, min_range_m) + yaw_sigma_rad))
