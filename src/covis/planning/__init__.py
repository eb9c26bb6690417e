"""covis.planning: LoS/FoV-constrained multi-MAV planning (Algorithm 2) and its parts.

- ``plan_mission`` / ``plan_both`` (``dmtspn``): the constrained DMTSPN and its
  unconstrained baseline; results in ``results`` (``MissionPlan``, ``PlanPair``), the
  planner's own check in ``checker`` (``check_plan``, ``ConstraintReport``).
- ``solve_dtspn`` (``dtspn``): Dubins TSP with disk neighbourhoods.
- ``PlanningScenario`` / ``parse_scenario`` (``scenario``): the YAML schema.
- ``fov_margin_rad`` (``margins``): ``planner.fov_margin_rad`` from a predicted
  localization uncertainty.
- Building blocks: ``dubins``, ``gtsp``, ``visibility``, ``paths``, ``timing``,
  ``assignment``, ``prepare``, ``tours``.

Names are imported lazily (``import covis.planning`` stays cheap).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "ConstraintReport",
    "DtspnSettings",
    "DtspnTour",
    "DubinsPath",
    "MissionPlan",
    "PlanPair",
    "PlannerOptions",
    "PlanningScenario",
    "check_plan",
    "dubins_lengths",
    "dubins_path",
    "fov_margin_rad",
    "parse_disk_instance",
    "parse_scenario",
    "plan_both",
    "plan_mission",
    "solve_dtspn",
    "validate_scenario",
]

_WHERE = {
    "ConstraintReport": "checker", "check_plan": "checker",
    "DtspnSettings": "dtspn", "DtspnTour": "dtspn", "solve_dtspn": "dtspn",
    "MissionPlan": "results", "PlanPair": "results",
    "PlanningScenario": "scenario", "parse_scenario": "scenario",
    "PlannerOptions": "scenario", "validate_scenario": "scenario",
    "DubinsPath": "dubins", "dubins_lengths": "dubins", "dubins_path": "dubins",
    "parse_disk_instance": "dtspn", "fov_margin_rad": "margins",
    "plan_both": "dmtspn", "plan_mission": "dmtspn",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"covis.planning.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'covis.planning' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
