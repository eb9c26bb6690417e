"""Every config and example shipped in the repository loads under the strict schemas."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from covis.errors import InputError
from covis.io.localize_config import load_run_config
from covis.planning.scenario import parse_scenario, validate_scenario

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))
PLANS = sorted((ROOT / "examples" / "plan").glob("*.yaml"))


def test_there_is_something_to_check() -> None:
    assert CONFIGS and PLANS


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_localize_configs_load(path: Path) -> None:
    cfg = load_run_config(path)
    assert cfg.origin in cfg.nodes and cfg.axis in cfg.nodes


@pytest.mark.parametrize("path", PLANS, ids=[p.name for p in PLANS])
def test_plan_examples_load(path: Path) -> None:
    data = yaml.safe_load(path.read_text())
    if path.name.startswith("bad_"):    # bad on purpose: a value or the geometry, not a key
        with pytest.raises(InputError) as err:
            validate_scenario(parse_scenario(data, source=path.name), source=path.name)
        assert "unknown key" not in str(err.value)
    else:
        validate_scenario(parse_scenario(data, source=path.name), source=path.name)


def test_notes_is_free_form_but_other_extra_keys_are_not(tmp_path: Path) -> None:
    data = yaml.safe_load((ROOT / "examples" / "plan" / "two_mavs.yaml").read_text())
    assert parse_scenario({**data, "notes": "surveyed on Tuesday"}).notes == "surveyed on Tuesday"
    with pytest.raises(InputError, match=r"s\.yaml: planner\.fov_margin: unknown key "
                                         r"\(did you mean 'fov_margin_rad'\?\)"):
        parse_scenario({**data, "planner": {"fov_margin": 0.1}}, source="s.yaml")
    with pytest.raises(InputError, match=r"obstacles\[0\]\.mx: unknown key"):
        parse_scenario({**data, "obstacles": [{"min": [3, -1, 0], "max": [4, 1, 1],
                                               "mx": 1}]}, source="s.yaml")
    cfg = yaml.safe_load(CONFIGS[0].read_text())
    cfg["nodes"]["1"]["truht"] = "/x"
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(InputError, match=r"c\.yaml: nodes\.1\.truht: unknown key "
                                         r"\(did you mean 'truth'\?\)"):
        load_run_config(tmp_path / "c.yaml")


def test_every_pydantic_model_forbids_unknown_keys() -> None:
    import importlib
    import inspect
    import pkgutil

    from pydantic import BaseModel

    import covis

    models: dict[str, type[BaseModel]] = {}
    for info in pkgutil.walk_packages(covis.__path__, "covis."):
        module = importlib.import_module(info.name)
        for obj in vars(module).values():
            if (inspect.isclass(obj) and issubclass(obj, BaseModel)
                    and obj.__module__.startswith("covis.")):
                models[f"{obj.__module__}.{obj.__qualname__}"] = obj
    assert len(models) >= 30
    lax = sorted(name for name, m in models.items() if m.model_config.get("extra") != "forbid")
    assert lax == []


def test_resolved_scenarios_load_back() -> None:
    """What `covis plan` writes as scenario.resolved.yaml (and the demo as its scenario)
    is accepted again by the strict schemas, unchanged."""
    from covis.sim.scenario import SimScenario, default_scenario

    sc = parse_scenario(yaml.safe_load((ROOT / "examples" / "plan" / "two_mavs.yaml").read_text()))
    text = yaml.safe_dump(sc.model_dump(mode="json", by_alias=True), sort_keys=False)
    assert parse_scenario(yaml.safe_load(text)) == sc
    sim = default_scenario(3)
    text = yaml.safe_dump(sim.model_dump(mode="json", by_alias=True), sort_keys=False)
    assert SimScenario.model_validate(yaml.safe_load(text)) == sim
