"""covis.reconstruction: elevation map, blind spots -> neighbourhoods, cloud merging.

Math only (numpy/scipy, optional small_gicp); file formats live in ``covis.io``.
"""

from covis.reconstruction.blindspots import (
    Neighborhood,
    blind_spot_mask,
    find_blind_spots,
    neighborhoods_from_mask,
)
from covis.reconstruction.elevation import ElevationMap, elevation_map
from covis.reconstruction.geometry import (
    backproject_depth,
    invert_transform,
    make_transform,
    rotation_angle_rad,
    transform_error,
    transform_points,
    voxel_downsample,
)
from covis.reconstruction.merge import (
    RegistrationResult,
    RegistrationTarget,
    alignment_error,
    alignment_rmse,
    blind_spot_coverage,
    merge_clouds,
    nearest_neighbor_distances,
    refine_alignment,
    register,
)
from covis.reconstruction.visibility import (
    SensorView,
    expected_visibility,
    fov_mask,
    shadow_mask,
)

__all__ = [
    "ElevationMap",
    "Neighborhood",
    "RegistrationResult",
    "RegistrationTarget",
    "SensorView",
    "alignment_error",
    "alignment_rmse",
    "backproject_depth",
    "blind_spot_coverage",
    "blind_spot_mask",
    "elevation_map",
    "expected_visibility",
    "find_blind_spots",
    "fov_mask",
    "invert_transform",
    "make_transform",
    "merge_clouds",
    "nearest_neighbor_distances",
    "neighborhoods_from_mask",
    "refine_alignment",
    "register",
    "rotation_angle_rad",
    "shadow_mask",
    "transform_error",
    "transform_points",
    "voxel_downsample",
]
