"""Plan what can be reached: a neighbourhood the planner cannot reach is skipped, the rest
flown.

The planner adapter (``mission.planner``) drops unreachable neighbourhoods itself up to
its own limit; past that it raises ``UnreachableRegionError`` with the region's index in
the ``neighborhoods`` list it was given. Here that region is skipped with the reason and
the remaining ones are planned again, so one unreachable blind spot does not abort the
mission. Every index reported (``PlanOutcome.skipped``, ``PlanOutcome.region_index``)
refers to the mission's own neighbourhood list.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

import numpy as np

from covis.errors import PlanningError
from covis.mission.messages import PlanOutcome
from covis.planning.errors import UnreachableRegionError
from covis.planning.results import SkippedRegion

__all__ = ["plan_reachable"]

log = logging.getLogger(__name__)


def _reindex(skip: SkippedRegion, index: list[int]) -> SkippedRegion:
    """A region skipped by its index in the planned (reduced) list -> by ``index[k]``, its
    index in the mission's list."""
    if not 0 <= skip.index < len(index):
        raise ValueError(f"skipped region {skip.index} is not in the planned list "
                         f"of {len(index)}")
    return replace(skip, index=index[skip.index])


def plan_reachable(planner: Any, scenario: dict[str, Any], *, rng: np.random.Generator,
                   t_start_s: float) -> tuple[Any, PlanOutcome]:
    """``planner.plan`` on ``scenario`` (the planning YAML schema), skipping every
    neighbourhood the planner reports unreachable and planning the others again.

    Raises ``PlanningError`` (with every skipped region and its reason) when fewer
    reachable neighbourhoods than MAVs are left: the formulation gives each MAV at
    least one."""
    hoods = list(enumerate(scenario.get("neighborhoods", [])))
    n_mavs = len(scenario.get("mavs", []))
    skipped: list[SkippedRegion] = []
    while True:
        try:
            scn, outcome = planner.plan({**scenario, "neighborhoods": [h for _, h in hoods]},
                                        rng=rng, t_start_s=t_start_s)
        except UnreachableRegionError as exc:
            k = exc.region
            if not 0 <= k < len(hoods):
                raise
            region = hoods[k][0]
            skipped.append(SkippedRegion(
                region, f"skipped, the planner could not reach it ({exc})"))
            log.warning("skipping neighbourhood %d: %s", region, exc)
            del hoods[k]
            if len(hoods) < max(n_mavs, 1):
                raise PlanningError(
                    f"{len(hoods)} reachable neighbourhood(s) left for {n_mavs} MAV(s): "
                    + "; ".join(map(str, skipped))) from exc
            continue
        index = [i for i, _ in hoods]
        planned = outcome.region_index or tuple(range(len(index)))
        return scn, replace(
            outcome,
            skipped=tuple(skipped) + tuple(_reindex(s, index) for s in outcome.skipped),
            region_index=tuple(index[j] for j in planned))
