"""Timed plans: UGV and MAV trajectories on one time grid, skipped regions, and
state queries (interpolated position / yaw at a time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covis.errors import PlanningError
from covis.planning.visibility import wrap_angle

__all__ = ["MavTrajectory", "MissionPlan", "PlanPair", "SkippedRegion", "UgvTrajectory",
           "mav_state_at", "ugv_yaw_at"]


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class UgvTrajectory:
    id: str
    samples: np.ndarray  # (T, 4): t, x, y, yaw


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class MavTrajectory:
    id: str
    tracker: str
    visits: tuple[int, ...]
    samples: np.ndarray  # (T, 6): t, x, y, z, yaw, speed


@dataclass(frozen=True)
class SkippedRegion:
    """A neighbourhood the planner did not plan, by its index in the list it was given."""

    index: int
    reason: str

    def __str__(self) -> str:
        return f"region {self.index}: {self.reason}"


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class MissionPlan:
    """A timed plan for all robots on one time grid."""

    makespan_s: float
    dt_s: float
    constrained: bool
    ugvs: tuple[UgvTrajectory, ...]
    mavs: tuple[MavTrajectory, ...]
    visit_disks: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    """Disk actually aimed at for each visited region (inside the region's disk)."""
    skipped: tuple[SkippedRegion, ...] = ()

    @property
    def t_s(self) -> np.ndarray:
        return self.ugvs[0].samples[:, 0]

    def to_contract(self) -> dict[str, Any]:
        """The PLAN object of issue 4's plan.json."""
        return {
            "makespan_s": round(float(self.makespan_s), 6),
            "ugvs": [{"id": u.id, "samples": np.round(u.samples, 6).tolist()} for u in self.ugvs],
            "mavs": [{"id": m.id, "tracker": m.tracker, "visits": [int(v) for v in m.visits],
                      "samples": np.round(m.samples, 6).tolist()} for m in self.mavs],
        }


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class PlanPair:
    ours: MissionPlan
    baseline: MissionPlan
    skipped: tuple[SkippedRegion, ...]

    def to_contract(self, fov_h_rad: float) -> dict[str, Any]:
        return {
            "fov_h_rad": float(fov_h_rad),
            "ours": self.ours.to_contract(),
            "baseline": self.baseline.to_contract(),
            "skipped": [{"region": s.index, "reason": s.reason} for s in self.skipped],
        }


def _row_at(samples: np.ndarray, t_s: float) -> np.ndarray:
    t = samples[:, 0]
    return np.array([np.interp(t_s, t, samples[:, k]) for k in range(samples.shape[1])])


def mav_state_at(plan: MissionPlan, mav_id: str, t_s: float) -> tuple[float, float, float, float]:
    """Interpolated (x, y, z, yaw) of a MAV at time ``t_s`` (clamped to the plan)."""
    for m in plan.mavs:
        if m.id == mav_id:
            s = m.samples
            row = _row_at(s, t_s)
            yaw = float(np.interp(t_s, s[:, 0], np.unwrap(s[:, 4])))
            return float(row[1]), float(row[2]), float(row[3]), float(wrap_angle(yaw))
    raise PlanningError(f"unknown MAV {mav_id!r}")


def ugv_yaw_at(plan: MissionPlan, ugv_id: str, t_s: float) -> float:
    """Interpolated yaw of a UGV at time ``t_s`` (clamped to the plan)."""
    for u in plan.ugvs:
        if u.id == ugv_id:
            s = u.samples
            return float(wrap_angle(np.interp(t_s, s[:, 0], np.unwrap(s[:, 3]))))
    raise PlanningError(f"unknown UGV {ugv_id!r}")
