"""covis.reconstruction: elevation map, obstacles, blind spots -> neighbourhoods, cloud
merging and refinement.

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
    ChainFit,
    Refinement,
    RegistrationResult,
    RegistrationTarget,
    alignment_error,
    alignment_rmse,
    blind_spot_coverage,
    chain_translations,
    constrained_translation,
    merge_clouds,
    nearest_neighbor_distances,
    refine,
    refine_alignment,
    register,
)
from covis.reconstruction.obstacles import (
    ObstacleBox,
    fill_small_obstacles,
    obstacles_from_map,
    reachable_region,
)
from covis.reconstruction.visibility import (
    SensorView,
    expected_visibility,
    fov_mask,
    points_in_fov,
    shadow_mask,
)

__all__ = [
    "ChainFit",
    "ElevationMap",
    "Neighborhood",
    "ObstacleBox",
    "Refinement",
    "RegistrationResult",
    "RegistrationTarget",
    "SensorView",
    "alignment_error",
    "alignment_rmse",
    "backproject_depth",
    "blind_spot_coverage",
    "blind_spot_mask",
    "chain_translations",
    "constrained_translation",
    "elevation_map",
    "expected_visibility",
    "fill_small_obstacles",
    "find_blind_spots",
    "fov_mask",
    "invert_transform",
    "make_transform",
    "merge_clouds",
    "nearest_neighbor_distances",
    "neighborhoods_from_mask",
    "obstacles_from_map",
    "points_in_fov",
    "reachable_region",
    "refine",
    "refine_alignment",
    "register",
    "rotation_angle_rad",
    "shadow_mask",
    "transform_error",
    "transform_points",
    "voxel_downsample",
]
