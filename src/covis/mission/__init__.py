"""covis.mission: Algorithms 1 and 2 wired together as one streaming component.

``Mission.step(MissionEpoch) -> MissionOutput``: sensor messages in, phase, estimates
and robot commands out. Any message source drives it (``covis.sim.mission_driver``,
a bag replay, a live node); it never sees ground truth.
"""

from covis.mission.config import CameraMount, MissionConfig, TeamMav, TeamSpec, TeamUgv
from covis.mission.geometry import ObstacleBox, obstacles_from_map
from covis.mission.messages import (
    PHASE_ORDER,
    DepthFrame,
    MavCommand,
    MavMode,
    MissionEpoch,
    MissionOutput,
    MissionPhase,
    PlanOutcome,
    SensorRequest,
    UgvCommand,
)
from covis.mission.mission import FrameRecord, Mission, MissionResult
from covis.mission.sources import MessageSource, drive

__all__ = [
    "PHASE_ORDER",
    "CameraMount",
    "DepthFrame",
    "FrameRecord",
    "MavCommand",
    "MavMode",
    "MessageSource",
    "Mission",
    "MissionConfig",
    "MissionEpoch",
    "MissionOutput",
    "MissionPhase",
    "MissionResult",
    "ObstacleBox",
    "PlanOutcome",
    "SensorRequest",
    "TeamMav",
    "TeamSpec",
    "TeamUgv",
    "UgvCommand",
    "drive",
    "obstacles_from_map",
]
