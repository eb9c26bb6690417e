"""Neighbourhoods all around the team: the bearing sweep plan, refused scenarios, the
adapter's typed drop. Plans are checked by the independent audit, not the planner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.errors import InputError
from covis.evaluation.plan_audit import audit_plan
from covis.planning.dmtspn import plan_mission
from covis.planning.families import allround_scenario
from covis.planning.scenario import validate_scenario


@pytest.fixture(scope="module")
def allround():  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=2, n_regions=12)
    return sc, plan_mission(sc, rng=rng)


def test_family_draws_regions_all_around() -> None:
    rng = np.random.default_rng(4)
    sc = allround_scenario(rng, n_ugvs=2, n_mavs=3, n_regions=30)
    ugv = np.array([[u.x, u.y] for u in sc.ugvs])
    assert np.allclose(ugv, [[0.0, 0.0], [7.0, 0.0]])
    reg = sc.regions()
    d = np.hypot(reg[:, None, 0] - ugv[None, :, 0], reg[:, None, 1] - ugv[None, :, 1])
    assert np.all((d.min(axis=1) >= 5.0 - 1e-9) & (d.min(axis=1) <= 9.0 + 1e-9) | (d.max(axis=1) <= 9.0))
    b = np.arctan2(reg[:, 1], reg[:, 0])
    assert np.ptp(b) > math.pi  # not a sector in front
    starts = np.array([[m.x, m.y, m.altitude_m] for m in sc.mavs])
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=2) + np.eye(len(starts)) * 9
    assert gaps.min() >= 1.2


def test_plan_visits_regions_behind_the_ugv_and_passes_the_audit(allround) -> None:  # type: ignore[no-untyped-def]
    sc, plan = allround
    audit = audit_plan(plan, sc)
    assert audit.ok, audit.problems
    assert audit.min_separation_m >= 1.0
    assert audit.max_yaw_rate_rad_s <= 0.6 + 1e-9
    visited = sorted(v for m in plan.mavs for v in m.visits)
    assert visited == sorted(set(range(len(sc.neighborhoods))) - {s.index for s in plan.skipped})
    # the tracker really turned round: regions behind it were seen inside its FoV
    behind = [i for i, (x, _y, _r) in enumerate(sc.regions()) if x < 0]
    assert set(behind) & set(visited)
    yaw = np.unwrap(plan.ugvs[0].samples[:, 3])
    assert np.ptp(yaw) > math.pi / 2


def test_mavs_starting_too_close_are_refused_with_the_reason() -> None:
    rng = np.random.default_rng(2)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=2, n_regions=12)
    a = sc.mavs[0]
    close = sc.model_copy(update={"mavs": (a, a.model_copy(update={"id": "b", "x": a.x + 0.5}))})
    with pytest.raises(InputError, match="closer than the separation"):
        validate_scenario(close)
    behind = sc.model_copy(update={"mavs": (a.model_copy(update={"x": -a.x}),)})
    with pytest.raises(InputError, match="outside the horizontal FoV"):
        validate_scenario(behind)


def test_adapter_drops_the_region_named_by_the_typed_error(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import covis.mission.planner as adapter
    from covis.planning.errors import UnreachableRegionError

    rng = np.random.default_rng(1)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=1, n_regions=4)
    data = sc.model_dump(mode="json", by_alias=True)
    seen: list[int] = []

    def fake_plan(scn, *, rng, constrained=True):  # type: ignore[no-untyped-def]
        seen.append(len(scn.neighborhoods))
        if len(scn.neighborhoods) == 4:
            raise UnreachableRegionError("no admissible path", region=2)
        assert [h.x for h in scn.neighborhoods] == [data["neighborhoods"][i]["x"] for i in (0, 1, 3)]
        raise RuntimeError("stop")  # the re-plan without region 2 was asked for

    monkeypatch.setattr(adapter, "plan_both", fake_plan)
    monkeypatch.setattr(adapter, "plan_mission", fake_plan)
    with pytest.raises(RuntimeError, match="stop"):
        adapter.DmtspnPlanner().plan(data, rng=np.random.default_rng(0), t_start_s=0.0)
    assert seen[-1] == 3 and set(seen[:-1]) == {4}


def test_the_allround_demo_scene_is_planned_all_around_and_passes_the_audit() -> None:
    # examples/plan/allround.yaml: the simulator's 'allround' scene (one UGV, three MAVs,
    # blind spots behind boxes ahead, left, right and behind-left) as a planning scenario
    from pathlib import Path

    import yaml

    from covis.planning.scenario import parse_scenario

    path = Path(__file__).parents[2] / "examples" / "plan" / "allround.yaml"
    sc = parse_scenario(yaml.safe_load(path.read_text(encoding="utf-8")))
    b = np.arctan2(sc.regions()[:, 1], sc.regions()[:, 0])
    assert np.ptp(b) > 2 * sc.fov_h_rad  # far more bearing than the FoV
    plan = plan_mission(sc, rng=np.random.default_rng(0))
    audit = audit_plan(plan, sc)
    assert audit.ok, audit.problems
    assert audit.min_separation_m >= 1.0
    assert sorted(v for m in plan.mavs for v in m.visits) == list(range(len(sc.neighborhoods)))
    yaw = np.unwrap(plan.ugvs[0].samples[:, 3])
    assert np.ptp(yaw) > sc.fov_h_rad  # the UGV turned with its MAVs
