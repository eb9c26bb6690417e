"""What goes into the mission each epoch and what comes out.

In: a :class:`MissionEpoch` — the localization epoch (UWB ranges, VIO, range finder,
UGV lidar scans) plus any MAV depth frames received since the last epoch. Out: a
:class:`MissionOutput` — the phase, the localization result, a command per robot, the
plan once it exists, and which heavy sensors the mission wants next epoch. A simulator,
a bag replay or a live node produce the former and act on the latter.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from covis.localization import LocalizationEpoch, LocalizationResult
from covis.mission.frames import FrameOffset
from covis.stamps import stamp_ns

if TYPE_CHECKING:
    from covis.planning.checker import ConstraintReport
    from covis.planning.results import MissionPlan, SkippedRegion

__all__ = [
    "DepthFrame",
    "MavCommand",
    "MavMode",
    "MissionEpoch",
    "MissionOutput",
    "MissionPhase",
    "PlanOutcome",
    "SensorRequest",
    "UgvCommand",
]


class MissionPhase(StrEnum):
    WAIT_CONNECTED = "wait_connected"
    WAIT_RIGID = "wait_rigid"
    LOCALIZE = "localize"
    TAKE_OFF = "take_off"
    ORIENT = "orient"
    CALIBRATE = "calibrate"
    UGV_SCAN = "ugv_scan"
    BLIND_SPOTS = "blind_spots"
    PLAN = "plan"
    FLY = "fly"
    MERGE = "merge"
    DONE = "done"


PHASE_ORDER: tuple[MissionPhase, ...] = tuple(MissionPhase)


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """One depth image of a MAV camera (metres, 0 = no return) with its pinhole intrinsics."""

    mav: str
    t_s: float
    depth_m: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    t_ns: int | None = None


@dataclass(frozen=True, eq=False)
class MissionEpoch:
    localization: LocalizationEpoch
    depth: tuple[DepthFrame, ...] = ()
    t_ns: int | None = None
    """The epoch's stamp on the source's clock, integer nanoseconds (None: the
    localization epoch's ``t_ns``, else only ``t_s``)."""
    localizer_yaw_offsets_rad: Mapping[str, float] = field(default_factory=dict)
    """Odometry-frame yaw offsets a recorded mission gave its localizer after this epoch
    (a recording's ``/covis/localizer/input``); mode ``localize`` hands them on the same
    way. Empty: none (a live source; mode ``full`` estimates its own)."""

    @property
    def t_s(self) -> float:
        return float(self.localization.t_s)

    @property
    def stamp_ns(self) -> int:
        """The stamp in integer nanoseconds, what the mission computes durations from."""
        t_ns = self.t_ns if self.t_ns is not None else self.localization.t_ns
        return stamp_ns(t_ns, self.t_s)


class MavMode(StrEnum):
    GROUND = "ground"  # motors off, stay where it is
    TAKE_OFF = "take_off"  # climb vertically to ``altitude_m``
    ALTITUDE = "altitude"  # climb or descend vertically to ``altitude_m`` (hold x, y)
    HOLD = "hold"  # hover in place
    TRACK = "track"  # go to ``position_xyz`` / ``yaw_rad`` (common frame)
    ODOM = "odom"  # go to ``position_xyz`` in the MAV's own odometry frame (xy; z = height)


@dataclass(frozen=True, eq=False)
class MavCommand:
    """``position_xyz``/``yaw_rad`` in the common frame (TRACK) or the MAV's odometry
    frame (ODOM); ``velocity_xyz`` the setpoint's velocity (feed-forward, same frame)."""

    mode: MavMode
    altitude_m: float | None = None
    position_xyz: np.ndarray | None = None
    yaw_rad: float | None = None
    velocity_xyz: np.ndarray | None = None


@dataclass(frozen=True)
class UgvCommand:
    """Yaw setpoint (common frame) or a yaw rate; both None = hold the current heading.

    ``odom_x_m``: drive straight to this coordinate along the x axis of the UGV's own
    odometry frame (its start heading) without turning (the calibration leg)."""

    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    odom_x_m: float | None = None


@dataclass(frozen=True)
class SensorRequest:
    """Which heavy sensors the mission needs next epoch (a source may send them anyway)."""

    lidar: bool = False
    depth: bool = False


@dataclass(frozen=True, eq=False)
class PlanOutcome:
    """Algorithm 2's planning result: our LoS-FoV plan and the unconstrained baseline."""

    ours: MissionPlan
    baseline: MissionPlan | None
    ours_report: ConstraintReport
    baseline_report: ConstraintReport | None
    skipped: tuple[SkippedRegion, ...] = ()
    """Neighbourhoods not planned, by their index in the mission's ``neighborhoods`` list."""
    t_start_s: float = 0.0
    """When the plan starts on the source's clock, seconds (for display and files)."""
    t_start_ns: int | None = None
    """The same start, integer nanoseconds (the stamp of the epoch that planned; plan
    time ``t`` is at ``t_start_ns + round(t * 1e9)``).  None: a plan made outside a mission."""
    baseline_error: str | None = None
    """Why there is no baseline (None when there is one)."""
    region_index: tuple[int, ...] = ()
    """Index in the mission's neighbourhood list of each region of the planned scenario
    (the plans' ``visits`` refer to the planned scenario)."""


@dataclass(frozen=True, eq=False)
class MissionOutput:
    t_s: float
    phase: MissionPhase
    localization: LocalizationResult
    """The localizer's result with the VIO-aided poses the mission acts on."""
    localization_raw: LocalizationResult
    """The localizer's result as it came out (its own poses)."""
    mav_commands: Mapping[str, MavCommand]
    ugv_commands: Mapping[str, UgvCommand]
    request: SensorRequest
    plan: PlanOutcome | None = None
    events: tuple[str, ...] = field(default=())
    """Every phase change of this epoch, in order (``"a -> b"``): several phases can begin
    and end within one epoch (blind spots, plan)."""
    phases_entered: tuple[MissionPhase, ...] = field(default=())
    """The phases entered in this epoch, in order (the right-hand sides of ``events``)."""
    frames: Mapping[str, FrameOffset] = field(default_factory=dict)
    """Each robot's estimated odometry-frame yaw offset with its uncertainty; no pose is
    published for a robot whose offset is not yet known."""
    t_ns: int | None = None
    """The epoch's stamp, integer nanoseconds (``t_s`` as a float)."""
    localizer_input: LocalizationEpoch | None = None
    """The epoch exactly as the localizer got it (heights over mapped terrain corrected,
    NLOS-weighted range sigmas, the lidar scans it was shown with their MAVs in view)."""
    localizer_yaw_offsets_rad: Mapping[str, float] = field(default_factory=dict)
    """The odometry-frame yaw offsets given to the localizer after this epoch's step."""
