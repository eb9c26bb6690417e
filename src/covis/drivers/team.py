"""The mission's team description (:class:`covis.mission.TeamSpec`) from the hardware config.

What the mission needs of each robot's mounts, taken from ``robots.<id>``:

- UGV: the lidar's height above the base (``lidar.T_base_sensor`` z: the sensor origin of
  the sweep's visibility and of the planner's line of sight) and the UWB antenna lever arm.
  The lidar's points reach the mission already in the base frame (the relay applies the
  whole ``T_base_sensor``); the mission models the lidar as facing the base's x axis on the
  base's vertical axis, so a mount that turns the field of view away from x (yaw or pitch
  beyond ``max_lidar_tilt_rad``, or a roll other than 0 or 180 degrees) is refused, and a
  horizontal offset only moves the sensor origin the visibility is computed from by that
  much (not modelled).
- MAV: its own depth-camera extrinsic ``T_body_cam`` (optical frame -> base,
  :func:`covis.drivers.topics.camera_extrinsics`) and the UWB antenna lever arm.  The range
  finder's mount is applied by the relay (``/ROBOT/rangefinder`` carries the base's height,
  :func:`covis.drivers.rangefinder.base_height_m`), so the mission needs no copy of it.
- anchors: static nodes.

The launch layout (which UGV each MAV takes off in front of) and the gauge (``origin`` /
``axis``) are the operator's choice of the run, not hardware: they are arguments.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from covis.drivers.config import HardwareConfig
from covis.drivers.topics import camera_extrinsics
from covis.errors import InputError
from covis.mission import TeamMav, TeamSpec, TeamUgv

__all__ = ["MAX_LIDAR_TILT_RAD", "team_spec"]

MAX_LIDAR_TILT_RAD = math.radians(3.0)
"""How far a UGV lidar's x axis may point away from the base's x axis (the mission's
field-of-view model is centred on the base heading)."""


def _lidar_height_m(robot: str, hw: HardwareConfig, max_tilt_rad: float) -> float | None:
    lidar = hw.robots[robot].lidar
    if lidar is None:
        return None
    R = lidar.T_base_sensor.matrix()[:3, :3]
    field = f"robots.{robot}.lidar.T_base_sensor"
    off_axis = math.acos(float(np.clip(R[0, 0], -1.0, 1.0)))   # lidar x vs base x
    if off_axis > max_tilt_rad:
        raise InputError(f"the lidar's x axis points {math.degrees(off_axis):.1f} deg away "
                         "from the base's x axis (the mission's field of view is centred "
                         f"on the base heading; at most {math.degrees(max_tilt_rad):.1f} deg)",
                         field=field)
    if abs(abs(float(R[2, 2])) - 1.0) > 1.0 - math.cos(max_tilt_rad):
        raise InputError("the lidar is rolled about its x axis (only 0 or 180 deg keep its "
                         "field of view horizontal-by-vertical as the mission models it)",
                         field=field)
    z = float(lidar.T_base_sensor.xyz_m[2])
    if z <= 0.0:
        raise InputError(f"the lidar sits {z} m above the base (must be above it)", field=field)
    return z


def _antenna_m(hw: HardwareConfig, robot: str) -> tuple[float, float, float]:
    uwb = hw.robots[robot].uwb
    if uwb is None:
        return (0.0, 0.0, 0.0)
    x, y, z = (float(v) for v in uwb.T_base_antenna.xyz_m)
    return (x, y, z)


def team_spec(hw: HardwareConfig, *, origin: str, axis: str,
              start_in_view_of: Mapping[str, str] | None = None,
              max_lidar_tilt_rad: float = MAX_LIDAR_TILT_RAD,
              **team: Any) -> TeamSpec:
    """The mission's team of the hardware config (robots with a UWB node), in config order.

    ``origin`` / ``axis``: robot ids whose nodes fix the gauge; ``start_in_view_of``: MAV
    robot id -> the UGV robot id whose lidar sees it after take-off; further keyword
    arguments are :class:`~covis.mission.TeamSpec` fields (``fov_h_rad``,
    ``launch_heading_prior_rad`` ...).  Ids in the result are UWB node ids (what the
    mission and the recordings know each robot by).  The robots' ``launch_heading`` (the
    operator's survey) give ``launch_heading_prior_rad`` and
    ``launch_heading_sigma_by_robot_rad`` unless ``launch_heading_prior_rad`` is given.
    ``InputError`` naming the field for an unknown robot or a lidar mount the mission
    cannot model.
    """
    def node(robot: str, field: str) -> str:
        r = hw.robots.get(robot)
        if r is None or r.uwb is None:
            raise InputError(f"no robot {robot!r} with a UWB node in robots", field=field)
        return hw.node_of(robot)

    surveyed = {hw.node_of(n): r.launch_heading for n, r in hw.robots.items()
                if r.launch_heading is not None and r.uwb is not None}
    if surveyed and "launch_heading_prior_rad" not in team:   # the config's survey
        team["launch_heading_prior_rad"] = {n: math.radians(h.yaw_deg)
                                            for n, h in surveyed.items()}
        team["launch_heading_sigma_by_robot_rad"] = {n: math.radians(h.sigma_deg)
                                                     for n, h in surveyed.items()}
    in_view = dict(start_in_view_of or {})
    for mav, ugv in in_view.items():
        node(mav, "start_in_view_of")
        node(ugv, "start_in_view_of")
    cams = camera_extrinsics(hw)
    ugvs: list[TeamUgv] = []
    mavs: list[TeamMav] = []
    static: list[str] = []
    for name, r in hw.robots.items():
        if r.uwb is None:
            continue
        nid = hw.node_of(name)
        if r.role == "ugv":
            height = _lidar_height_m(name, hw, max_lidar_tilt_rad)
            extra = {} if height is None else {"lidar_height_m": height}
            ugvs.append(TeamUgv(id=nid, antenna_m=_antenna_m(hw, name), **extra))
        elif r.role == "mav":
            T = cams.get(nid)
            rows = None if T is None else tuple(
                (float(a), float(b), float(c), float(d)) for a, b, c, d in T)
            mavs.append(TeamMav(
                id=nid, antenna_m=_antenna_m(hw, name), T_body_cam=rows,
                start_in_view_of=(hw.node_of(in_view[name]) if name in in_view else None)))
        else:
            static.append(nid)
    try:
        return TeamSpec(ugvs=tuple(ugvs), mavs=tuple(mavs), static_nodes=tuple(static),
                        origin=node(origin, "origin"), axis=node(axis, "axis"), **team)
    except ValueError as exc:   # pydantic: the team's own consistency checks
        raise InputError(str(exc).splitlines()[-1].strip(), field="team") from None
