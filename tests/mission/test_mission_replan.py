"""An unreachable neighbourhood is skipped with its reason and the rest planned again
(``covis.mission.replan.plan_reachable``), every index in the mission's own list."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from covis.errors import PlanningError
from covis.mission.messages import PlanOutcome
from covis.mission.replan import plan_reachable
from covis.planning.errors import UnreachableRegionError
from covis.planning.results import SkippedRegion


class _Scripted:
    """A planner whose regions (by x, a stand-in for geometry) in ``unreachable`` cannot be
    reached: it raises ``UnreachableRegionError`` with the index in the list it was given,
    as the adapter does; it reports the regions in ``unobservable`` as skipped itself."""

    def __init__(self, unreachable: set[float], unobservable: set[float] = frozenset()) -> None:
        self.unreachable, self.unobservable = unreachable, unobservable
        self.calls: list[list[float]] = []

    def plan(self, scenario: dict[str, Any], *, rng: np.random.Generator,
             t_start_s: float) -> tuple[Any, PlanOutcome]:
        xs = [float(h["x"]) for h in scenario["neighborhoods"]]
        self.calls.append(xs)
        for k, x in enumerate(xs):
            if x in self.unreachable:
                raise UnreachableRegionError(f"no admissible path to x={x:g}", region=k)
        skipped = tuple(SkippedRegion(k, "not observable") for k, x in enumerate(xs)
                        if x in self.unobservable)
        return scenario, PlanOutcome(ours=None, baseline=None,  # type: ignore[arg-type]
                                     ours_report=None,  # type: ignore[arg-type]
                                     baseline_report=None, skipped=skipped,
                                     t_start_s=t_start_s)


def _scenario(n_regions: int, n_mavs: int = 2) -> dict[str, Any]:
    return {"neighborhoods": [{"x": float(10 * i), "y": 0.0, "radius": 0.5}
                              for i in range(n_regions)],
            "mavs": [{"id": f"mav{k}"} for k in range(n_mavs)]}


def test_unreachable_regions_are_skipped_and_the_rest_planned() -> None:
    planner = _Scripted(unreachable={10.0, 40.0}, unobservable={50.0})
    scn, out = plan_reachable(planner, _scenario(6), rng=np.random.default_rng(0),
                              t_start_s=3.0)
    # region 1 first (index 1 of 6), then region 4 (index 3 of the 5 left)
    assert planner.calls == [[0, 10, 20, 30, 40, 50], [0, 20, 30, 40, 50], [0, 20, 30, 50]]
    assert [h["x"] for h in scn["neighborhoods"]] == [0.0, 20.0, 30.0, 50.0]
    assert out.region_index == (0, 2, 3, 5)
    # typed records, by their index in the mission's list (no text is parsed back)
    assert [s.index for s in out.skipped] == [1, 4, 5]
    assert out.skipped[0].reason.startswith("skipped, the planner could not reach it")
    assert "x=10" in out.skipped[0].reason
    assert str(out.skipped[1]).startswith("region 4: skipped") and "x=40" in str(out.skipped[1])
    # the planner's own skip of the planned list's region 3 is region 5 of the mission's
    assert out.skipped[2] == SkippedRegion(5, "not observable")
    assert out.t_start_s == 3.0


def test_nothing_unreachable_plans_once() -> None:
    planner = _Scripted(unreachable=set())
    _, out = plan_reachable(planner, _scenario(3), rng=np.random.default_rng(0), t_start_s=0.0)
    assert len(planner.calls) == 1 and out.skipped == () and out.region_index == (0, 1, 2)


def test_fewer_reachable_regions_than_mavs_is_an_error_with_every_reason() -> None:
    planner = _Scripted(unreachable={0.0, 20.0})
    with pytest.raises(PlanningError, match="1 reachable neighbourhood") as info:
        plan_reachable(planner, _scenario(3, n_mavs=2), rng=np.random.default_rng(0),
                       t_start_s=0.0)
    assert "region 0: skipped" in str(info.value) and "region 2: skipped" in str(info.value)
