"""covis.planning: Dubins paths, the DTSPN solver and the LoS/FoV-constrained DMTSPN.

- ``solve_dtspn`` (and ``parse_disk_instance``, ``DtspnTour``): a short closed Dubins
  tour (or open path) touching every disk neighbourhood;
- ``dubins_path``, ``dubins_lengths``: shortest Dubins paths between configurations;
- ``PlanningScenario`` (``parse_scenario``, ``validate_scenario``): the ``covis plan``
  YAML; ``plan_both`` / ``plan_mission``: multi-MAV plans that keep every MAV in line of
  sight and inside its UGV tracker's field of view, and the baseline; ``check_plan``: the
  planner's own constraint check of a plan.

Names are imported lazily (the solvers pull in scipy and OR-Tools).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from covis._lazy import lazy_exports

if TYPE_CHECKING:
    from covis.planning.dtspn import DtspnTour, parse_disk_instance, solve_dtspn
    from covis.planning.dubins import DubinsPath, dubins_lengths, dubins_path
    from covis.planning.mission import (
        ConstraintReport,
        MissionPlan,
        PlanPair,
        check_plan,
        plan_both,
        plan_mission,
    )
    from covis.planning.scenario import (
        PlannerOptions,
        PlanningScenario,
        parse_scenario,
        validate_scenario,
    )

_EXPORTS = {
    "DtspnTour": "covis.planning.dtspn",
    "parse_disk_instance": "covis.planning.dtspn",
    "solve_dtspn": "covis.planning.dtspn",
    "DubinsPath": "covis.planning.dubins",
    "dubins_lengths": "covis.planning.dubins",
    "dubins_path": "covis.planning.dubins",
    "ConstraintReport": "covis.planning.mission",
    "MissionPlan": "covis.planning.mission",
    "PlanPair": "covis.planning.mission",
    "check_plan": "covis.planning.mission",
    "plan_both": "covis.planning.mission",
    "plan_mission": "covis.planning.mission",
    "PlannerOptions": "covis.planning.scenario",
    "PlanningScenario": "covis.planning.scenario",
    "parse_scenario": "covis.planning.scenario",
    "validate_scenario": "covis.planning.scenario",
}

__all__ = [
    "ConstraintReport",
    "DtspnTour",
    "DubinsPath",
    "MissionPlan",
    "PlanPair",
    "PlannerOptions",
    "PlanningScenario",
    "check_plan",
    "dubins_lengths",
    "dubins_path",
    "parse_disk_instance",
    "parse_scenario",
    "plan_both",
    "plan_mission",
    "solve_dtspn",
    "validate_scenario",
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
