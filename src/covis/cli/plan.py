"""`covis plan SCENARIO.yaml --out DIR`: LoS/FoV-constrained multi-MAV plan and baseline."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from covis.cli._app import app
from covis.cli._common import print_json, user_errors


@app.command("plan")
@user_errors
def plan_command(
    scenario: Annotated[Path, typer.Argument(help="Planning scenario (YAML).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    seed: Annotated[int, typer.Option("--seed", metavar="N", help="Random seed (>= 0).")] = 0,
    dt: Annotated[float, typer.Option("--dt", help="Sample period (s), at most 0.05.")] = 0.05,
    figures: Annotated[bool, typer.Option("--figures/--no-figures",
                                          help="Write paths/profiles/separation PNGs.")] = True,
) -> None:
    """Plan the survey of every neighbourhood under LoS/FoV constraints, and the baseline.

    Writes DIR/plan.json, DIR/report.json, DIR/scenario.resolved.yaml and the figures;
    prints a summary as JSON.
    """
    import json

    import numpy as np
    import yaml

    from covis.cli._errors import check_out_path, read_text_file
    from covis.errors import InputError, PlanningError
    from covis.io.atomic import write_atomic
    from covis.io.config_file import yaml_mapping
    from covis.io.plan_json import plan_document, write_plan_json
    from covis.planning.checker import check_plan
    from covis.planning.dmtspn import plan_both
    from covis.planning.scenario import parse_scenario, validate_scenario

    name = str(scenario)
    if seed < 0:
        raise InputError(f"must be a non-negative integer, got {seed}", field="--seed")
    if not math.isfinite(dt) or not 0.0 < dt <= 0.05:
        raise InputError(f"must be in (0, 0.05] s, got {dt!r}", field="--dt")
    check_out_path(out)
    text = read_text_file(scenario, what="planning scenario (YAML) file")
    data = yaml_mapping(text, source=name)   # a key given twice, an empty file: errors
    sc = parse_scenario(data, source=name)
    validate_scenario(sc, source=name)
    try:
        pair = plan_both(sc, rng=np.random.default_rng(seed), dt_s=dt)
    except PlanningError as exc:
        raise PlanningError(f"{name}: {exc}") from None
    rep_ours = check_plan(pair.ours, sc)
    rep_base = check_plan(pair.baseline, sc)

    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "scenario.resolved.yaml",
                 yaml.safe_dump(sc.model_dump(mode="json", by_alias=True), sort_keys=False))
    write_plan_json(out / "plan.json", plan_document(pair.ours, pair.baseline, sc))
    summary = {
        "scenario": name,
        "seed": seed,
        "fov_h_rad": sc.fov_h_rad,
        "skipped": [{"region": s.index, "reason": s.reason} for s in pair.skipped],
        "ours": {"makespan_s": pair.ours.makespan_s, "visits": {m.id: list(m.visits) for m in pair.ours.mavs},
                 **_compact(rep_ours.summary())},
        "baseline": {"makespan_s": pair.baseline.makespan_s, **_compact(rep_base.summary())},
        "makespan_ratio": round(pair.ours.makespan_s / max(pair.baseline.makespan_s, 1e-9), 4),
    }
    write_atomic(out / "report.json", json.dumps(summary, indent=2, allow_nan=False))
    if figures:
        from covis.report.planning_figures import write_planning_figures

        write_planning_figures(pair, sc, rep_ours, rep_base, out)
    print_json(summary)


def _compact(summary: dict[str, object]) -> dict[str, object]:
    keep = ("ok", "fov_violation_fraction", "los_violation_fraction", "collision_fraction",
            "speed_violation_fraction", "accel_violation_fraction", "yaw_rate_violation_fraction",
            "max_angular_separation_rad", "max_speed_m_s", "max_accel_m_s2", "max_yaw_rate_rad_s")
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in summary.items() if k in keep}
