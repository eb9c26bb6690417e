"""Downward single-beam range finder (TF Mini-like): height above ground or box tops."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.sim.raycast import raycast
from covis.sim.world import World

__all__ = ["RangeFinder"]

_DOWN = np.array([0.0, 0.0, -1.0])


class RangeFinder(BaseModel):
    """Vertical beam from the MAV position; sigma 2 cm, 2% dropouts (None), 12 m max."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sigma_m: float = Field(default=0.02, ge=0)
    dropout_prob: float = Field(default=0.02, ge=0, le=1)
    min_range_m: float = Field(default=0.0, ge=0)
    max_range_m: float = Field(default=12.0, gt=0)

    def measure_many(
        self, world: World, positions_xyz: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """(n,) ranges in metres, NaN for a dropout or no return within range."""
        p = np.atleast_2d(np.asarray(positions_xyz, dtype=np.float64))
        n = len(p)
        drop = rng.random(n) < self.dropout_prob
        noise = rng.normal(0.0, self.sigma_m, size=n)
        r = raycast(world, p, np.broadcast_to(_DOWN, p.shape), self.max_range_m)
        z = np.maximum(r + noise, 0.0)
        ok = ~drop & np.isfinite(r) & (r >= self.min_range_m)
        return np.where(ok, z, np.nan)

    def measure(
        self, world: World, position_xyz: np.ndarray, rng: np.random.Generator
    ) -> float | None:
        """Range to the surface below (m), None for a dropout or no return."""
        z = float(self.measure_many(world, position_xyz, rng)[0])
        return None if np.isnan(z) else z
