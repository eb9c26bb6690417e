"""covis.localization: collaborative UWB + VIO + altitude + lidar localization (Algorithm 1).

``CollaborativeLocalizer`` (``pipeline``) orchestrates the stages: ``vio_altitude``,
``range_ingest``, ``gauge_estimate`` (realization and graph health), ``bias`` and
``frames`` (orientation, gauge -> common map, yaw offsets).  ``rigid_alignment`` is the
one weighted 2D Kabsch fit (the evaluation uses it too).
"""

from covis.localization.altitude import AltitudeEstimate, AltitudeSource, fuse_altitude
from covis.localization.config import LocalizerConfig
from covis.localization.orientation import (
    OrientationResult,
    apply_orientation,
    exhaustive_orientation,
    search_orientation,
)
from covis.localization.pipeline import CollaborativeLocalizer
from covis.localization.projection import ProjectedRanges, project_ranges
from covis.localization.realization import (
    BiasCalibration,
    Realization,
    apply_gauge,
    calibrate_biases,
    classical_mds,
    realize,
    realize_scipy,
)
from covis.localization.rigid_alignment import RigidAlignment2D, weighted_kabsch_2d
from covis.localization.smoothing import RangeSmoother, RejectReason, validate_range
from covis.localization.types import (
    HealthRecord,
    LidarScan,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerState,
    Pose,
    VioSample,
)

__all__ = [
    "AltitudeEstimate",
    "AltitudeSource",
    "BiasCalibration",
    "CollaborativeLocalizer",
    "HealthRecord",
    "LidarScan",
    "LocalizationEpoch",
    "LocalizationResult",
    "LocalizerConfig",
    "LocalizerState",
    "OrientationResult",
    "Pose",
    "ProjectedRanges",
    "RangeSmoother",
    "Realization",
    "RejectReason",
    "RigidAlignment2D",
    "VioSample",
    "apply_gauge",
    "apply_orientation",
    "calibrate_biases",
    "classical_mds",
    "exhaustive_orientation",
    "fuse_altitude",
    "project_ranges",
    "realize",
    "realize_scipy",
    "search_orientation",
    "validate_range",
    "weighted_kabsch_2d",
]
