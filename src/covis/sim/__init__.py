"""covis.sim: a seeded simulated world, robots and sensors (one source of mission messages).

The world is a ground plane with axis-aligned boxes (and optional walls); sensors are
ray cast against it (vectorized slab test). Every random draw takes an explicit
``numpy.random.Generator``: the same seed gives the same run.
"""

from covis.sim.camera import R_BODY_CAM0, DepthCameraD435, T_body_cam, pose_matrix
from covis.sim.lidar import LivoxHorizon, LivoxScanResult, beam_directions_sensor, fov_mask
from covis.sim.rangefinder import RangeFinder
from covis.sim.raycast import (
    HIT_BOX,
    HIT_GROUND,
    HIT_NONE,
    HIT_SPHERE,
    RayHits,
    raycast,
    raycast_hits,
    segment_blocked,
)
from covis.sim.robots import (
    MavState,
    MavTrajectory,
    Ugv,
    concat_samples,
    hover_samples,
    mav_sphere,
    step_yaw,
    takeoff_samples,
    wrap_angle,
)
from covis.sim.scenario import (
    BoxSpec,
    SimMav,
    SimScenario,
    SimUgv,
    StaticNodeSpec,
    default_scenario,
    large_scenario,
    load_scenario,
    scenario_by_name,
)
from covis.sim.uwb import UwbModel, UwbRanges
from covis.sim.vio import VioModel, VioReading, VioTrack, yaw_quaternion_wxyz
from covis.sim.world import Box, Sphere, World, stacked_boxes_room

__all__ = [
    "HIT_BOX",
    "HIT_GROUND",
    "HIT_NONE",
    "HIT_SPHERE",
    "R_BODY_CAM0",
    "Box",
    "BoxSpec",
    "DepthCameraD435",
    "LivoxHorizon",
    "LivoxScanResult",
    "MavState",
    "MavTrajectory",
    "RangeFinder",
    "RayHits",
    "SimMav",
    "SimScenario",
    "SimUgv",
    "Sphere",
    "StaticNodeSpec",
    "T_body_cam",
    "Ugv",
    "UwbModel",
    "UwbRanges",
    "VioModel",
    "VioReading",
    "VioTrack",
    "World",
    "beam_directions_sensor",
    "concat_samples",
    "default_scenario",
    "fov_mask",
    "hover_samples",
    "large_scenario",
    "load_scenario",
    "mav_sphere",
    "pose_matrix",
    "raycast",
    "raycast_hits",
    "scenario_by_name",
    "segment_blocked",
    "stacked_boxes_room",
    "step_yaw",
    "takeoff_samples",
    "wrap_angle",
    "yaw_quaternion_wxyz",
]
