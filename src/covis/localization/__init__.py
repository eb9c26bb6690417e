"""covis.localization: collaborative UWB + VIO + altitude + lidar localization (Algorithm 1)."""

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
]
