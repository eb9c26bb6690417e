"""The planning step of the mission behind a small protocol (Algorithm 2, steps 2-4).

``DmtspnPlanner`` is covis's LoS-FoV constrained DMTSPN (``covis.planning.mission``)
solved together with its unconstrained baseline and both checked by ``check_plan``.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from covis.mission.messages import PlanOutcome

__all__ = ["DmtspnPlanner", "Planner"]


class Planner(Protocol):
    def plan(self, scenario: dict[str, Any], *, rng: np.random.Generator,
             t_start_s: float) -> tuple[Any, PlanOutcome]:
        """(validated planning scenario, plans) for a scenario in the YAML schema."""
        ...

    def mav_state(self, plan: Any, mav: str, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) of ``mav`` at plan time ``t_s``."""
        ...

    def ugv_yaw(self, plan: Any, ugv: str, t_s: float) -> float:
        ...


class DmtspnPlanner:
    """Our plan and the baseline from ``covis.planning.mission``."""

    def plan(self, scenario: dict[str, Any], *, rng: np.random.Generator,
             t_start_s: float) -> tuple[Any, PlanOutcome]:
        from covis.planning.mission import check_plan, plan_both
        from covis.planning.scenario import PlanningScenario

        scn = PlanningScenario.model_validate(scenario)
        pair = plan_both(scn, rng=rng)
        outcome = PlanOutcome(
            ours=pair.ours,
            baseline=pair.baseline,
            ours_report=check_plan(pair.ours, scn),
            baseline_report=check_plan(pair.baseline, scn),
            skipped=tuple(str(s) for s in (getattr(pair, "skipped", ()) or ())),
            t_start_s=t_start_s,
        )
        return scn, outcome

    def mav_state(self, plan: Any, mav: str, t_s: float) -> tuple[float, float, float, float]:
        from covis.planning.mission import mav_state_at

        x, y, z, yaw = mav_state_at(plan, mav, t_s)
        return float(x), float(y), float(z), float(yaw)

    def ugv_yaw(self, plan: Any, ugv: str, t_s: float) -> float:
        from covis.planning.mission import ugv_yaw_at

        return float(ugv_yaw_at(plan, ugv, t_s))
