"""covis.evaluation: every score against ground truth, apart from the pipeline.

The simulator's truth (``covis.sim``) and a recording's mocap truth meet the estimates
only here.  The pipeline packages (graph, localization, planning, reconstruction,
mission, sim, io, runtime) import nothing from this package (a test checks the import
graph); the runs (``covis.runs``), the report and the benchmarks use it.

- ``alignment``: 2D rigid alignment (``align_2d``), error statistics, ``kabsch_angle_rad``.
- ``lever_arm``: antenna lever arm fitted with the per-epoch alignments (leave one out).
- ``node_mapping``: which UWB node rides on which mocap-tracked robot.
- ``localize``: metrics.json of a ``covis localize`` replay.
- ``demo``: metrics.json of a simulated mission (localization, planning, reconstruction).
- ``plan_audit``: an independent, continuous-time audit of a timed plan (``audit_plan``).
"""

from covis.evaluation.alignment import (
    Alignment2D,
    ErrorStats,
    align_2d,
    error_stats,
    kabsch_angle_rad,
)
from covis.evaluation.lever_arm import (
    LeverArmEvaluation,
    RangeModelFit,
    fit_lever_arm_alignment,
    fit_range_model,
)
from covis.evaluation.node_mapping import NodeMapping, derive_node_mapping

__all__ = [
    "Alignment2D",
    "ErrorStats",
    "LeverArmEvaluation",
    "NodeMapping",
    "RangeModelFit",
    "align_2d",
    "derive_node_mapping",
    "error_stats",
    "fit_lever_arm_alignment",
    "fit_range_model",
    "kabsch_angle_rad",
]
