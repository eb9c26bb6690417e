"""Mission configuration: the team description and the tunables of each phase.

The team description is what an operator knows before the run (robot ids, which
nodes fix the gauge, how sensors are mounted, which UGV each MAV takes off in front
of); nothing in here is ground truth of a run.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from covis.mission.fusion import FusionConfig

__all__ = [
    "CameraMount",
    "MissionConfig",
    "TeamMav",
    "TeamSpec",
    "TeamUgv",
]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class TeamUgv(_Frozen):
    """A UGV as the operator knows it (id, sensor mount, limits); never its pose.

    Not to be confused with ``covis.sim.scenario.SimUgv`` (the simulated robot's true
    pose, simulator only) or the planner's start state (``covis.planning.scenario``).
    """

    id: str
    lidar_height_m: float = Field(default=0.4, gt=0.0)
    max_yaw_rate_rad_s: float = Field(default=0.6, gt=0.0)
    antenna_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """UWB antenna in the body frame (the mount, as the operator measured it)."""


class TeamMav(_Frozen):
    """A MAV as the operator knows it (id, launch layout); never its pose."""

    id: str
    start_in_view_of: str | None = None
    """UGV whose lidar sees this MAV after take-off (the launch layout), used for orientation."""
    antenna_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """UWB antenna in the body frame (the mount, as the operator measured it)."""
    T_body_cam: tuple[tuple[float, float, float, float], ...] | None = None
    """This MAV's own depth-camera extrinsic (4x4 rows, optical-frame points -> body),
    e.g. from the hardware config (``covis.drivers.team.team_spec``); None: the team's
    shared ``camera`` mount."""


class CameraMount(_Frozen):
    """Depth camera on the MAV body (x forward, y left, z up), pitched down."""

    pitch_down_rad: float = Field(default=math.radians(36.0), ge=0.0, le=math.pi / 2)
    offset_xyz_m: tuple[float, float, float] = (0.1, 0.0, 0.0)

    def T_body_cam(self) -> np.ndarray:
        """4x4 transform mapping camera points (OpenCV: x right, y down, z forward) to body."""
        # Level camera: z_cam = +x_body, x_cam = -y_body, y_cam = -z_body.
        R_level = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        c, s = math.cos(self.pitch_down_rad), math.sin(self.pitch_down_rad)
        R_pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # nose down about +y
        T = np.eye(4)
        T[:3, :3] = R_pitch @ R_level
        T[:3, 3] = self.offset_xyz_m
        return T


class TeamSpec(_Frozen):
    """Robots of the team and the gauge of the realization.

    The one operator-side team description for every source: UGVs, MAVs and static
    nodes (anchors).  Any mix is a valid team for localization (static nodes only, as in
    a parked fleet); the full mission also needs at least one UGV and one MAV.
    """

    ugvs: tuple[TeamUgv, ...]
    mavs: tuple[TeamMav, ...]
    static_nodes: tuple[str, ...] = ()
    origin: str
    axis: str
    camera: CameraMount = CameraMount()
    fov_h_rad: float = Field(default=math.radians(81.7), gt=0.0, lt=2 * math.pi)
    fov_v_rad: float = Field(default=math.radians(25.1), gt=0.0, lt=math.pi)
    lidar_max_range_m: float = Field(default=40.0, gt=0.0)
    launch_heading_prior_rad: dict[str, float] = Field(default_factory=dict)
    """Surveyed heading of each robot's odometry (VIO) frame in the common frame at
    launch: a prior with error ``launch_heading_sigma_rad``, never taken as exact. The
    team estimates every frame offset from UWB + VIO motion (calibration manoeuvre);
    robots not listed start from no prior."""
    launch_heading_sigma_rad: float = Field(default=math.radians(5.0), gt=0.0)
    launch_heading_sigma_by_robot_rad: dict[str, float] = Field(default_factory=dict)
    """Per robot, the survey's own 1-sigma (robots not listed: ``launch_heading_sigma_rad``)."""

    @model_validator(mode="after")
    def _check(self) -> TeamSpec:
        ids = [u.id for u in self.ugvs] + [m.id for m in self.mavs] + list(self.static_nodes)
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot/node ids must be unique, got {ids}")
        for name in ("origin", "axis"):
            if getattr(self, name) not in ids:
                raise ValueError(f"{name} {getattr(self, name)!r} is not a node of the team")
        for name in ("launch_heading_prior_rad", "launch_heading_sigma_by_robot_rad"):
            unknown = sorted(set(getattr(self, name)) - set(ids))
            if unknown:
                raise ValueError(f"{name} names unknown robots {unknown}")
        if not all(s > 0 for s in self.launch_heading_sigma_by_robot_rad.values()):
            raise ValueError("launch_heading_sigma_by_robot_rad: every sigma must be > 0")
        if self.origin == self.axis:
            raise ValueError("origin and axis must be different nodes")
        ugv_ids = {u.id for u in self.ugvs}
        for m in self.mavs:
            if m.start_in_view_of is not None and m.start_in_view_of not in ugv_ids:
                raise ValueError(f"MAV {m.id}: start_in_view_of {m.start_in_view_of!r} is not a UGV")
        return self

    def mav_index(self, mav_id: str) -> int:
        return self.mav_ids.index(mav_id)

    @property
    def nodes(self) -> tuple[str, ...]:
        return tuple(u.id for u in self.ugvs) + tuple(m.id for m in self.mavs) + self.static_nodes

    @property
    def ugv_ids(self) -> tuple[str, ...]:
        return tuple(u.id for u in self.ugvs)

    @property
    def mav_ids(self) -> tuple[str, ...]:
        return tuple(m.id for m in self.mavs)

    def ugv(self, ugv_id: str) -> TeamUgv:
        return next(u for u in self.ugvs if u.id == ugv_id)


class MissionConfig(_Frozen):
    """Tunables of the mission phases (defaults: the design's experiment).

    ``mode``: ``"full"`` runs Algorithm 1 then Algorithm 2 (take-off, orientation, scan,
    plan, flight, merge); ``"localize"`` runs Algorithm 1 only (ranges, VIO/odometry and
    range finder in; no lidar, planning or flight: the phase stops at LOCALIZE).
    """

    mode: Literal["full", "localize"] = "full"
    localize_lidar: bool = False
    """Mode ``localize``: hand the source's lidar scans to the localizer (it orients from
    the first scans once localized). For recordings whose scans start with the MAVs
    airborne, as a demo's ``mission.mcap`` (the mission requested them then); off: no lidar."""

    localize_settle_s: float = Field(default=1.0, ge=0.0)
    """Time the realization keeps refining after LOCALIZED before the MAVs take off."""
    takeoff_altitude_m: float = Field(default=0.6, gt=0.0)
    takeoff_stagger_m: float = Field(default=0.5, ge=0.0)
    """Every second MAV (team order) takes off this much higher. Two MAVs placed
    symmetrically about the UGV's axis look the same to the lidar in both mirror
    images of the realization; at different heights they do not."""
    plan_start_altitude_m: float = Field(default=0.7, gt=0.0)
    """Common altitude the MAVs move to once oriented (during the UGV sweep); the plan
    starts there (inside the tracker's vertical FoV with the planner's margins)."""
    takeoff_tolerance_m: float = Field(default=0.15, gt=0.0)
    orient_timeout_s: float = Field(default=20.0, gt=0.0)
    calibrate_leg_odom_xy_m: tuple[float, float] = (0.0, 1.5)
    """Calibration manoeuvre: after orientation each MAV flies this leg in its own
    odometry frame (default 1.5 m to its left) and back; its VIO displacement against
    its UWB displacement gives its frame's yaw offset."""
    calibrate_ugv_leg_m: float = -1.0
    """Every UGV but the origin drives this far along its heading (negative: reverse)
    and back, for the same purpose (a UGV that only turns in place never reveals it)."""
    calibrate_speed_m_s: float = Field(default=0.4, gt=0.0)
    calibrate_settle_s: float = Field(default=1.0, ge=0.0)
    calibrate_timeout_s: float = Field(default=60.0, gt=0.0)
    frame_known_sigma_rad: float = Field(default=math.radians(6.0), gt=0.0)
    """A robot's frame offset counts as known (its pose is published, with the offset's
    sigma in ``MissionOutput.frames``) at or below this 1-sigma yaw uncertainty: a
    surveyed launch heading of the default 5 degrees is enough; without a survey the
    robot must move first (the calibration manoeuvre)."""
    fov_margin_sigmas: float = Field(default=2.0, ge=0.0)
    """The planner's FoV margin: this many predicted sigmas of the MAV bearing seen from
    its tracker (position sigma over ``fov_margin_range_m`` plus the tracker's yaw
    sigma), never below the planner's own default."""
    fov_margin_range_m: float = Field(default=3.0, gt=0.0)
    fov_margin_max_rad: float = Field(default=0.08, gt=0.0)
    """Cap of that margin: the planner applies one margin to both FoV halves, and the
    25 degree vertical FoV leaves no room at the plan's start altitude beyond about this."""
    fly_lidar_period_s: float | None = Field(default=1.0, gt=0.0)
    """During the flight the UGVs scan once per period: the origin UGV's scans of the
    MAVs (kept in its FoV by the plan) refine the common frame's yaw
    (:meth:`covis.localization.frames.FrameTracker.refine`). None: no lidar in flight."""
    scan_yaw_rate_rad_s: float = Field(default=0.5, gt=0.0)
    scan_sweep_rad: float = Field(default=2 * math.pi, gt=0.0, le=2 * math.pi + 1e-9)
    scan_return_tolerance_rad: float = Field(default=math.radians(3.0), gt=0.0)
    mav_exclusion_radius_m: float = Field(default=0.6, ge=0.0)
    """UGV lidar points this close to an estimated MAV position are the MAV, not the scene."""
    map_cell_m: float = Field(default=0.1, gt=0.0)
    map_margin_m: float = Field(default=0.5, ge=0.0)
    obstacle_height_m: float = Field(default=0.3, gt=0.0)
    blind_min_area_m2: float = Field(default=0.25, gt=0.0)
    blind_max_radius_m: float = Field(default=1.5, gt=0.0)
    wall_gap_cells: int = Field(default=2, ge=0)
    """Occupied cells are dilated by this much before the reachable region is flood-filled
    from the UGVs (closes sparse gaps in walls seen at long range); the obstacle boxes
    may hold gaps of up to twice this between occupied cells."""
    fill_obstacle_max_m: float = Field(default=3.0, gt=0.0)
    """Unobserved cells enclosed by an obstacle smaller than this are its interior."""
    max_neighborhoods: int | None = Field(default=None, gt=0)
    nlos_range_sigma_m: float | None = Field(default=2.0, gt=0.0)
    """Once the obstacles are mapped, a range whose straight path between the two nodes'
    estimated positions passes through a mapped obstacle box is given this 1-sigma
    (a blocked UWB path measures long by tens of centimetres to a metre); the localizer
    then weights it down instead of pulling the realization by its bias. The excess is
    one-sided, not zero-mean noise: the sigma covers the largest expected excess (at
    0.5 m a blocked range still pulled the direction it alone constrains by its mean
    excess). None: off."""
    max_speed_m_s: float = Field(default=1.0, gt=0.0)
    max_accel_m_s2: float = Field(default=0.5, gt=0.0)
    turning_radius_m: float = Field(default=0.5, gt=0.0)
    min_altitude_m: float = Field(default=0.5, gt=0.0)
    max_altitude_m: float = Field(default=4.0, gt=0.0)
    plan_dt_s: float = Field(default=0.05, gt=0.0)
    hover_after_plan_s: float = Field(default=1.0, ge=0.0)
    depth_max_m: float = Field(default=8.0, gt=0.0)
    depth_voxel_m: float = Field(default=0.03, gt=0.0)
    merge_voxel_m: float = Field(default=0.05, gt=0.0)
    refine: bool = True
    refine_max_correction_m: float = Field(default=0.3, gt=0.0)
    refine_max_correction_rad: float = Field(default=math.radians(5.0), gt=0.0)
    refine_margin_m: float = Field(default=1.0, gt=0.0)
    """The UGV cloud is cropped to each frame's bounding box plus this margin."""
    refine_window_frames: int = Field(default=4, ge=1)
    refine_min_inlier_fraction: float = Field(default=0.3, gt=0.0, le=1.0)
    refine_source_voxel_m: float | None = Field(default=0.1, gt=0.0)
    """Each window's points are registered at this voxel size (the UGV cloud stays at
    ``merge_voxel_m``); 2x the merge voxel makes each registration about twice as fast
    at the same alignment. None: ``merge_voxel_m``."""
    refine_yaw: bool = True
    """Refine the yaw of each window too (about its centroid, roll and pitch kept: gravity
    fixes them): the heading error of a MAV (its frame offset and the common frame's
    orientation, about a degree) is 5-15 cm at 3-8 m depth."""
    refine_yaw_window_s: float = Field(default=10.0, gt=0.0)
    """Each window's yaw is the median of the window registrations within this time (a
    MAV's heading error also changes within seconds, with its frame offset's updates and
    the VIO-aided attitude: default scene, seeds 0-4, re-merged, alignment mean 4.7 cm
    against 5.1 cm at 30 s)."""
    refine_prior_sigma_m: float = Field(default=0.03, gt=0.0)
    """The windows' translations (found together, ``chain_translations``): prior sigma
    of each about the MAV's common offset (the localization error's fast part, about
    3 cm per axis in flight)."""
    refine_bias_sigma_m: float | None = Field(default=0.1, gt=0.0)
    """... prior sigma of that common offset (a localization error that is mostly a
    slow bias; None: no common offset, each prior about zero)."""
    refine_drift_sigma_m: float = Field(default=0.01, gt=0.0)
    """... and of their random walk between consecutive windows, per sqrt(second)."""
    refine_pairs_per_sample: float = Field(default=10.0, gt=0.0)
    """... point-to-plane pairs counted as one independent sample."""
    refine_gates_m: tuple[float, ...] = Field(default=(0.3,) * 4 + (0.2,) * 4, min_length=1)
    """... the pair gates of the successive solves (the pairs found again each time; the
    Huber weights hold a window's correction to a fraction of the error per solve, so it
    takes several: default scene, seeds 0-4, alignment 4.9 / 8.0 / 5.6 / 4.1 / 3.4 cm
    against 4.9 / 8.9 / 6.2 / 4.5 / 3.6 cm with 0.3 / 0.2 / 0.1, without the common
    yaw)."""
    refine_common_yaw_sigma_rad: float | None = Field(default=math.radians(1.0), gt=0.0)
    """... and the prior sigma of the common frame's yaw error about its origin, found
    with them (the lidar orientation's error, under a degree: 5-10 cm at the MAVs' 4-8 m
    from the origin UGV); None: not refined."""
    fusion: FusionConfig = Field(default_factory=FusionConfig)

    def takeoff_altitude_for(self, index: int) -> float:
        """Take-off altitude of the MAV at ``index`` in the team order."""
        return self.takeoff_altitude_m + self.takeoff_stagger_m * (index % 2)
