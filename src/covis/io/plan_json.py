"""``plan.json``: the one file format of a plan, written by ``covis plan`` and ``covis demo``.

One JSON object (format :data:`PLAN_FORMAT`)::

    {"format": "covis.plan/1", "frame": "common", "t_start_s": 0.0,
     "fov_h_rad": .., "fov_v_rad": ..,
     "neighborhoods": [{"region": i, "x", "y", "radius", "visit_disk": [x, y, r] | null,
                        "skipped": reason | null, "source_index": j}],
     "obstacles": [{"min": [x, y, z], "max": [x, y, z]}],
     "ugvs": [{"id", "x", "y", "yaw"}], "mavs": [{"id", "x", "y", "altitude_m"}],
     "ours": PLAN, "baseline": PLAN | null, "baseline_error": text | null,
     "skipped": [{"region": i, "reason": ..}], "notes": [text]}

PLAN is ``MissionPlan.to_contract()`` (``makespan_s``, ``ugvs`` with ``samples`` rows
``t, x, y, yaw``, ``mavs`` with ``tracker``, ``visits`` and ``samples`` rows
``t, x, y, z, yaw, speed``); ``region`` indexes ``neighborhoods`` (the planned scenario),
``source_index`` is the region's index in the list it came from (the mission's
neighbourhoods in a demo, where unreachable ones may have been dropped before planning;
the scenario's own index for ``covis plan``); ``visit_disk`` is the disk the plan aimed
at inside the region.  ``t_start_s`` is when the plan starts on the run's clock (plan
sample times are relative to it); ``notes`` are the run's own remarks (a demo's dropped
or skipped regions in its own numbering).  NaN/inf are written as null.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from covis.io.atomic import write_atomic
from covis.planning.results import MissionPlan
from covis.planning.scenario import PlanningScenario

__all__ = ["PLAN_FORMAT", "plan_document", "write_plan_json"]

PLAN_FORMAT = "covis.plan/1"


def _finite(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "item") and not isinstance(obj, str | bytes):
        return _finite(obj.item())
    return obj


def plan_document(
    ours: MissionPlan,
    baseline: MissionPlan | None,
    scenario: PlanningScenario,
    *,
    baseline_error: str | None = None,
    t_start_s: float = 0.0,
    source_index: Sequence[int] | None = None,
    notes: Sequence[str] = (),
    frame: str = "common",
) -> dict[str, Any]:
    """The plan.json object of a plan pair on its planning scenario."""
    n = len(scenario.neighborhoods)
    index = list(range(n)) if source_index is None else [int(i) for i in source_index]
    if len(index) != n:
        raise ValueError(f"source_index has {len(index)} entries for {n} neighbourhoods")
    skipped = {s.index: s.reason for s in ours.skipped}
    hoods = []
    for k, nb in enumerate(scenario.neighborhoods):
        disk = ours.visit_disks.get(k)
        hoods.append({"region": k, "x": float(nb.x), "y": float(nb.y),
                      "radius": float(nb.radius),
                      "visit_disk": None if disk is None else [float(v) for v in disk],
                      "skipped": skipped.get(k), "source_index": index[k]})
    doc: dict[str, Any] = _finite({
        "format": PLAN_FORMAT,
        "frame": frame,
        "t_start_s": float(t_start_s),
        "fov_h_rad": float(scenario.fov_h_rad),
        "fov_v_rad": float(scenario.fov_v_rad),
        "neighborhoods": hoods,
        "obstacles": [{"min": list(b.min_xyz), "max": list(b.max_xyz)}
                      for b in scenario.obstacles],
        "ugvs": [{"id": u.id, "x": u.x, "y": u.y, "yaw": u.yaw} for u in scenario.ugvs],
        "mavs": [{"id": m.id, "x": m.x, "y": m.y, "altitude_m": m.altitude_m}
                 for m in scenario.mavs],
        "ours": ours.to_contract(),
        "baseline": None if baseline is None else baseline.to_contract(),
        "baseline_error": baseline_error,
        "skipped": [{"region": s.index, "reason": s.reason} for s in ours.skipped],
        "notes": [str(s) for s in notes],
    })
    return doc


def write_plan_json(path: Path, document: dict[str, Any]) -> Path:
    """Write a :func:`plan_document` atomically (compact JSON, no NaN)."""
    write_atomic(Path(path), json.dumps(document, allow_nan=False))
    return Path(path)
