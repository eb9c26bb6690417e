"""Everything a simulated demo run depends on, in one strict model: ``config.resolved.yaml``.

``covis demo`` writes this file next to its outputs, and ``covis demo --config
out/demo/config.resolved.yaml`` repeats the run from it alone: the seed, the simulated
scenario (world, robots and every sensor noise model: UWB, VIO, range finder, lidar,
depth camera), how much the simulator simulates (``driver``), the mission tunables,
the localizer config and the planner settings. ``team`` is what the operator knows of
the team; it is derived from the scenario's launch layout (and the launch-heading survey
drawn from the seed) and written for reference
(a file whose team disagrees with its scenario is refused). Unknown keys are errors.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from covis._validation import first_error, unknown_key_error
from covis.errors import InputError
from covis.io.config_file import read_yaml_mapping, yaml_mapping
from covis.localization.config import LocalizerConfig
from covis.mission.config import MissionConfig, TeamSpec
from covis.planning.scenario import PlannerOptions
from covis.sim.mission_driver import (
    DriverConfig,
    launch_survey_rng,
    mission_config_for,
    team_for,
)
from covis.sim.scenario import SimScenario, validate_layout

__all__ = ["QUICK_DRIVER", "DemoConfig", "DemoPlannerConfig", "demo_config", "load_demo_config"]

# Reduced size (tests, quick looks): fewer lidar points, smaller depth images, fewer frames.
QUICK_DRIVER = DriverConfig(lidar_points=6000, depth_width=106, depth_height=60,
                            depth_rate_hz=1.0)


class DemoPlannerConfig(BaseModel):
    """The mission's DMTSPN planner adapter and the planner's own knobs."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    attempts: int = Field(default=2, ge=1, description="fresh random streams per failed plan")
    max_drops: int = Field(default=4, ge=0, description="unreachable neighbourhoods dropped")
    options: PlannerOptions = PlannerOptions()


class DemoConfig(BaseModel):
    """One demo run: ``run_demo`` with this config and nothing else reproduces it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(ge=0, lt=2**63, description="the run's random streams")
    scenario: SimScenario
    team: TeamSpec | None = Field(
        default=None, description="derived from the scenario (reference only; checked)")
    driver: DriverConfig = DriverConfig()
    mission: MissionConfig
    localizer: LocalizerConfig = LocalizerConfig()
    planner: DemoPlannerConfig = DemoPlannerConfig()
    notes: str | None = None

    def derived_team(self) -> TeamSpec:
        """The team ``run_mission`` derives: launch layout and the drawn survey."""
        return team_for(self.scenario, survey_rng=launch_survey_rng(self.seed))

    def resolved(self) -> dict[str, Any]:
        """The YAML-ready dict of every setting in force (the team filled in)."""
        full = self.model_copy(update={"team": self.derived_team()})
        return full.model_dump(mode="json", by_alias=True)


def demo_config(
    scenario: SimScenario,
    *,
    seed: int,
    driver: DriverConfig | None = None,
    mission_overrides: dict[str, object] | None = None,
) -> DemoConfig:
    """The config of a demo on ``scenario``: mission tunables matched to its robots."""
    return DemoConfig(seed=seed, scenario=scenario, driver=driver or DriverConfig(),
                      mission=mission_config_for(scenario, **(mission_overrides or {})))


def load_demo_config(path: Path, text: str | None = None) -> DemoConfig:
    """Read ``config.resolved.yaml`` (or one written by hand); one-line ``InputError``s."""
    src = str(path)
    # a key given twice is an error too
    data = read_yaml_mapping(Path(path)) if text is None else yaml_mapping(text, source=src)
    try:
        cfg = DemoConfig.model_validate(data)
    except ValidationError as exc:
        err = first_error(exc)
        unknown = unknown_key_error(err, DemoConfig, source=src)
        if unknown is not None:
            raise unknown from None
        loc = ".".join(str(p) for p in err["loc"]) or None
        shown = repr(err.get("input"))
        value = f" (got {shown})" if err.get("type") != "missing" and len(shown) <= 60 else ""
        raise InputError(f"{err['msg']}{value}", source=src, field=loc) from None
    if cfg.team is not None and cfg.team != cfg.derived_team():
        raise InputError("differs from the team the scenario's launch layout gives; edit the "
                         "scenario (robots, lidar) instead, or delete the team section",
                         source=src, field="team")
    if cfg.mission.mode != "full":
        raise InputError(f"the demo runs the whole mission, 'full' only (got "
                         f"{cfg.mission.mode!r}; covis localize runs Algorithm 1 alone)",
                         source=src, field="mission.mode")
    validate_layout(cfg.scenario, clearance_m=cfg.planner.options.clearance_m, source=src,
                    prefix="scenario.")
    return cfg
