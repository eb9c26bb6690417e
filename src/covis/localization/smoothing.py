"""Per-edge range smoothing: predict the range change from VIO, correct with UWB.

Each undirected edge carries a scalar Kalman filter on its planar range.  Predict:
r <- r + dr_vio (the range change implied by both robots' VIO translations), P <- P +
q dt + var(dr_vio).  Correct with the UWB range z unless the innovation fails the gate
|z - r| > max(k sqrt(P + R), gate_min); gated ranges (NLOS, multipath, outliers) are
counted.  After ``reinit_after`` consecutive gated ranges (``reinit_after_up`` when they
are longer than the estimate: NLOS only lengthens ranges) the filter restarts at their
median, so a genuine jump (a missed motion) is followed instead of rejected forever.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from covis.localization.config import SmoothingConfig

__all__ = ["EdgeEstimate", "RangeSmoother", "RejectReason", "validate_range"]

EdgeKey = tuple[int, int]


class RejectReason(StrEnum):
    NON_FINITE = "non_finite"
    NON_POSITIVE = "non_positive"
    BEYOND_MAX = "beyond_max"
    UNKNOWN_NODE = "unknown_node"
    SELF_LOOP = "self_loop"
    ILL_CONDITIONED = "ill_conditioned"
    INNOVATION_GATE = "innovation_gate"
    OUT_OF_ORDER = "out_of_order"
    DUPLICATE = "duplicate"


def validate_range(range_m: float, max_range_m: float) -> RejectReason | None:
    """NaN/inf, <= 0 and beyond-max ranges are unusable."""
    if not math.isfinite(range_m):
        return RejectReason.NON_FINITE
    if range_m <= 0.0:
        return RejectReason.NON_POSITIVE
    if range_m > max_range_m:
        return RejectReason.BEYOND_MAX
    return None


@dataclass
class _EdgeFilter:
    r_m: float
    var_m2: float
    t_s: float
    last_meas_t_s: float
    last_z_m: float = math.nan
    gated: list[float] = field(default_factory=list)
    n_updates: int = 1


@dataclass(frozen=True)
class EdgeEstimate:
    range_m: float
    sigma_m: float
    t_s: float       # last accepted measurement
    n_updates: int


class RangeSmoother:
    """Bank of per-edge filters; keys are (i, j) node indices with i < j."""

    def __init__(self, config: SmoothingConfig | None = None) -> None:
        self.config = config or SmoothingConfig()
        self._filters: dict[EdgeKey, _EdgeFilter] = {}
        self.rejected: Counter[str] = Counter()

    def predict(self, key: EdgeKey, t_s: float, dr_m: float = 0.0, var_m2: float = 0.0) -> None:
        """Move an edge's filter to time t_s with the VIO-predicted range change dr_m."""
        f = self._filters.get(key)
        if f is None or t_s <= f.t_s:
            return
        q = self.config.process_sigma_m_per_sqrt_s ** 2 * (t_s - f.t_s)
        f.r_m = max(f.r_m + dr_m, 0.0)
        f.var_m2 += q + var_m2
        f.t_s = t_s

    def update(self, key: EdgeKey, t_s: float, z_m: float, sigma_m: float | None = None
               ) -> RejectReason | None:
        """Correct edge ``key`` with range z_m; returns the reject reason or None."""
        c = self.config
        r_var = (sigma_m if sigma_m is not None else c.range_sigma_m) ** 2
        f = self._filters.get(key)
        if f is None:
            self._filters[key] = _EdgeFilter(z_m, r_var, t_s, t_s, last_z_m=z_m)
            return None
        if t_s < f.last_meas_t_s:
            self.rejected[RejectReason.OUT_OF_ORDER.value] += 1
            return RejectReason.OUT_OF_ORDER
        if t_s == f.last_meas_t_s and z_m == f.last_z_m:
            self.rejected[RejectReason.DUPLICATE.value] += 1
            return RejectReason.DUPLICATE
        f.last_z_m = z_m
        self.predict(key, t_s)
        s = f.var_m2 + r_var
        nu = z_m - f.r_m
        if abs(nu) > max(c.gate_sigma * math.sqrt(s), c.gate_min_m):
            f.gated.append(z_m)
            # NLOS and multipath only lengthen a range: restarting on longer ranges needs
            # a longer run of consistent evidence than restarting on shorter ones
            need = c.reinit_after_up if np.median(f.gated) > f.r_m else c.reinit_after
            if len(f.gated) >= need:
                f.r_m, f.var_m2 = float(np.median(f.gated)), r_var
                f.last_meas_t_s, f.n_updates = t_s, 1
                f.gated.clear()
            self.rejected[RejectReason.INNOVATION_GATE.value] += 1
            return RejectReason.INNOVATION_GATE
        f.gated.clear()
        k = f.var_m2 / s
        f.r_m += k * nu
        f.var_m2 *= 1.0 - k
        f.last_meas_t_s = t_s
        f.n_updates += 1
        return None

    def estimates(self, t_s: float) -> dict[EdgeKey, EdgeEstimate]:
        """Edges with an accepted range no older than ``max_age_s`` at t_s."""
        out: dict[EdgeKey, EdgeEstimate] = {}
        for key, f in self._filters.items():
            if t_s - f.last_meas_t_s <= self.config.max_age_s:
                dt = max(t_s - f.t_s, 0.0)
                var = f.var_m2 + self.config.process_sigma_m_per_sqrt_s ** 2 * dt
                out[key] = EdgeEstimate(f.r_m, math.sqrt(var), f.last_meas_t_s, f.n_updates)
        return out

    def keys(self) -> list[EdgeKey]:
        return list(self._filters)

    def shift(self, key: EdgeKey, delta_m: float) -> None:
        """Add delta_m to an edge's state (a range bias estimate changed)."""
        f = self._filters.get(key)
        if f is not None:
            f.r_m = max(f.r_m + delta_m, 0.0)
            f.last_z_m = math.nan
