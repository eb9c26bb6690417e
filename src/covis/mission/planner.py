"""The planning step of the mission behind a small protocol (Algorithm 2, steps 2-4).

``DmtspnPlanner`` is covis's LoS-FoV constrained DMTSPN (``covis.planning.dmtspn``)
solved together with its unconstrained baseline and both checked by ``check_plan``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any, Protocol

import numpy as np

from covis.errors import PlanningError
from covis.mission.messages import PlanOutcome
from covis.mission.replan import _reindex
from covis.planning.checker import check_plan
from covis.planning.dmtspn import plan_both, plan_mission
from covis.planning.errors import UnreachableRegionError
from covis.planning.results import MissionPlan, SkippedRegion, mav_state_at, ugv_yaw_at
from covis.planning.scenario import PlannerOptions, PlanningScenario

__all__ = ["DmtspnPlanner", "Planner"]

log = logging.getLogger(__name__)





def _with_separation(scenario: dict[str, Any], margin_m: float = 0.1) -> dict[str, Any]:
    """The mission's MAVs start where they are: if two start closer than the planner's
    MAV-MAV separation, keep the separation they have (less a margin) and say so."""
    mavs = scenario.get("mavs", [])
    pts = [(float(m["x"]), float(m["y"]), float(m["altitude_m"])) for m in mavs]
    closest = min((math.dist(a, b) for i, a in enumerate(pts) for b in pts[i + 1:]),
                  default=math.inf)
    planner = dict(scenario.get("planner", {}))
    want = float(planner.get("min_separation_m", 1.0))
    if closest >= want:
        return scenario
    planner["min_separation_m"] = max(0.0, closest - margin_m)
    log.warning("MAVs start %.2f m apart: planning with %.2f m MAV-MAV separation instead "
                "of %.2f m", closest, planner["min_separation_m"], want)
    return {**scenario, "planner": planner}


def _merge_knobs(options: dict[str, Any], mission: dict[str, Any]) -> dict[str, Any]:
    """The planner's knobs with the mission's per-run values (the MAV separation they
    start with, the FoV margin from the predicted localization uncertainty): the FoV
    margin is the larger of the two, the other mission values replace the option."""
    out = {**options, **mission}
    if "fov_margin_rad" in mission and "fov_margin_rad" in options:
        out["fov_margin_rad"] = max(float(options["fov_margin_rad"]),
                                    float(mission["fov_margin_rad"]))
    return out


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
    """Our plan and the baseline from ``covis.planning.dmtspn``."""

    def __init__(self, attempts: int = 2, max_drops: int = 4,
                 options: PlannerOptions | None = None) -> None:
        self.attempts = attempts
        self.max_drops = max_drops
        self.options = options   # the planner's knobs (None: PlannerOptions defaults)

    def plan(self, scenario: dict[str, Any], *, rng: np.random.Generator,
             t_start_s: float) -> tuple[Any, PlanOutcome]:
        """Plan; a neighbourhood the planner cannot reach (``UnreachableRegionError``
        carries its index) is dropped, reported as skipped, and the rest re-planned (at most
        ``max_drops``). When no more can be dropped the error is raised again with the
        region's index in the mission's ``neighborhoods`` list (not the reduced one)."""
        hoods = list(enumerate(scenario.get("neighborhoods", [])))
        dropped: list[SkippedRegion] = []
        n_mavs = len(scenario.get("mavs", []))
        # the adapter's options, overridden by the scenario's own planner keys (e.g.
        # planner.fov_margin_rad set from the predicted localization uncertainty)
        knobs = _merge_knobs({} if self.options is None else self.options.model_dump(),
                             dict(scenario.get("planner") or {}))
        scenario = _with_separation({**scenario, "planner": knobs})
        while True:
            scn = PlanningScenario.model_validate(
                {**scenario, "neighborhoods": [h for _, h in hoods]})
            try:
                outcome = self._plan_scenario(scn, rng, t_start_s)
            except UnreachableRegionError as exc:
                k = exc.region  # index in the reduced list
                if len(dropped) >= self.max_drops or len(hoods) <= n_mavs:
                    # the caller knows the regions by their index in its own list
                    original = hoods[k][0] if 0 <= k < len(hoods) else k
                    raise UnreachableRegionError(str(exc), region=original) from exc
                log.warning("dropping neighbourhood %d: %s", hoods[k][0], exc)
                dropped.append(SkippedRegion(
                    hoods[k][0], f"dropped, the planner could not reach it ({exc})"))
                del hoods[k]
                continue
            # Report skipped regions by their index in the mission's list.
            index = [i for i, _ in hoods]
            renamed = tuple(_reindex(s, index) for s in outcome.skipped)
            return scn, replace(outcome, skipped=tuple(dropped) + renamed,
                                region_index=tuple(index))

    def _plan_scenario(self, scn: PlanningScenario, rng: np.random.Generator,
                       t_start_s: float) -> PlanOutcome:
        rng_pair, rng_ours = rng.spawn(2)
        try:
            pair = plan_both(scn, rng=rng_pair)
        except PlanningError as exc:
            # The baseline is only a comparison: if it cannot be timed, fly ours alone
            # (the mission must not fail on the comparison) and say why.
            log.warning("plan_both failed (%s); planning ours alone", exc)
            ours = self._ours_with_retries(scn, rng_ours)
            return PlanOutcome(
                ours=ours, baseline=None, ours_report=check_plan(ours, scn),
                baseline_report=None, skipped=ours.skipped, t_start_s=t_start_s,
                baseline_error=str(exc),
            )
        return PlanOutcome(
            ours=pair.ours,
            baseline=pair.baseline,
            ours_report=check_plan(pair.ours, scn),
            baseline_report=check_plan(pair.baseline, scn),
            skipped=pair.skipped,
            t_start_s=t_start_s,
        )

    def _ours_with_retries(self, scn: PlanningScenario, rng: np.random.Generator) -> MissionPlan:
        """Our plan; the planner is randomized, so a failed attempt is retried with fresh
        streams (``attempts`` in all) before the failure is reported."""
        last: PlanningError | None = None
        for child in rng.spawn(self.attempts):
            try:
                return plan_mission(scn, rng=child, constrained=True)
            except PlanningError as exc:
                log.warning("planning attempt failed: %s", exc)
                last = exc
        assert last is not None
        raise last

    def mav_state(self, plan: Any, mav: str, t_s: float) -> tuple[float, float, float, float]:
        x, y, z, yaw = mav_state_at(plan, mav, t_s)
        return float(x), float(y), float(z), float(yaw)

    def ugv_yaw(self, plan: Any, ugv: str, t_s: float) -> float:
        return float(ugv_yaw_at(plan, ugv, t_s))
