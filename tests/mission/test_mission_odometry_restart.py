"""A MAV, a UGV other than the origin, or the origin UGV, whose odometry restarts at a new
origin after the calibration (its process killed and started again): the mission drops
its frame offset, publishes no pose for it until the offset is estimated again from its
motion (it flies, or drives, the calibration leg in its new odometry frame meanwhile),
then recovers the new offset. Truth (the simulator's start and restart headings) is used
for evaluation only."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from covis.localization import VioSample
from covis.mission import Mission, MissionEpoch, MissionOutput, MissionPhase
from covis.mission.frames import FrameOffsets
from covis.mission.messages import MavMode
from covis.rotations import wrap_angle, yaw_to_wxyz
from covis.runtime.nodes import frame_fields
from covis.sim.mission_driver import SimSource

DEAD_S = 3.0          # the MAV's process is down this long (no VIO, no ranges)
RECOVER_S = 40.0      # a restarted robot's offset must be known again within this
TURN_RAD = 1.0        # and is turned by this much meanwhile: its new frame's offset moves


class _Planned(Exception):
    """The mission asked for its plan: the scan (and the recovery) is over."""


class _StopAtPlan:
    scenario: dict | None = None   # type: ignore[type-arg]

    def plan(self, scenario: dict, *args: object, **kwargs: object) -> None:  # type: ignore[type-arg]
        self.scenario = scenario     # what the mission asked the planner for
        raise _Planned


class RestartsOdometry:
    """The simulator with robot ``mav`` (a MAV or a UGV) killed ``after_s`` into UGV_SCAN
    for ``DEAD_S`` (its VIO and ranges gone from the epochs), turned by ``TURN_RAD``, then
    started again: a fresh VIO track at its pose then (what a restarted robot process
    starts), and its controller's odometry references reset with it."""

    def __init__(self, inner: SimSource, mav: str, after_s: float) -> None:
        self.inner, self.mav, self.after_s = inner, mav, after_s
        self.phase = MissionPhase.WAIT_CONNECTED
        self.t_scan: float | None = None
        self.t_back: float | None = None
        self.restart_yaw: float | None = None
        self.restart_xyz: np.ndarray | None = None

    def epochs(self) -> Iterator[MissionEpoch]:
        src, m = self.inner, self.mav
        for e in src.epochs():
            t = e.localization.t_s
            if self.phase is MissionPhase.UGV_SCAN and self.t_scan is None:
                self.t_scan = t
            t_kill = None if self.t_scan is None else self.t_scan + self.after_s
            dead = t_kill is not None and t >= t_kill and (self.t_back is None
                                                           or t < self.t_back)
            if (dead and self.t_back is None and t_kill is not None
                    and t >= t_kill + DEAD_S):                          # starts again now
                robots = src.robots
                if m in robots.ugvs:
                    u = robots.ugvs[m]
                    robots.ugvs[m] = u.moved_to(u.x, u.y, u.yaw_rad + TURN_RAD)
                else:
                    robots.mav_yaw[m] += TURN_RAD
                    robots._z_ref.pop(m, None)
                    robots._hold_odom[m] = np.zeros(2)
                p, yaw = robots.pose(m)
                src._vio[m] = src.scn.vio.start(t, p, yaw, np.random.default_rng(7))
                # this epoch's VIO sample is still the old track's (drawn before the
                # restart): the restarted process publishes from the next epoch on
                self.t_back = round(t + src.drv.dt_s, 9)
                self.restart_yaw, self.restart_xyz = yaw, p
            if dead:
                loc = e.localization
                e = replace(e, localization=replace(
                    loc, vio={r: v for r, v in loc.vio.items() if r != m},
                    ranges=tuple(x for x in loc.ranges if m not in (x.a, x.b))))
            yield e

    def act(self, output: MissionOutput) -> None:
        self.phase = output.phase
        self.inner.act(output)


def _restart_run(scn, team, mcfg, robot: str):  # type: ignore[no-untyped-def]
    """The quick-size simulator of ``scn`` (seed 0) up to the blind spots, with ``robot``
    killed 2 s into the scan and restarted, and the mission that runs it."""
    from covis.runs.demo import QUICK_DRIVER

    driver = QUICK_DRIVER.model_copy(update={"stop_at_phase": MissionPhase.BLIND_SPOTS})
    streams = np.random.default_rng(0).spawn(6)
    sim = SimSource(scn, team, rng_uwb=streams[0], rng_vio=streams[1], rng_rf=streams[2],
                    rng_lidar=streams[3], rng_cam=streams[4], driver=driver)
    src = RestartsOdometry(sim, robot, after_s=2.0)
    mission = Mission(team, config=mcfg, rng=streams[5], planner=_StopAtPlan())  # type: ignore[arg-type]
    return sim, src, mission


def test_a_mav_whose_odometry_restarts_gets_a_new_offset_and_no_pose_meanwhile() -> None:
    from covis.sim.mission_driver import mission_config_for, team_for
    from covis.sim.scenario import scenario_by_name

    scn = scenario_by_name("default", 0)
    team, mcfg = team_for(scn), mission_config_for(scn)
    mav, origin = team.mav_ids[0], team.origin
    sim, src, mission = _restart_run(scn, team, mcfg, mav)
    start_yaw = {m.id: float(m.yaw_rad) for m in scn.mavs}
    ugv_yaw = {u.id: float(u.yaw_rad) for u in scn.ugvs}[origin]
    outs: list[tuple[float, MissionOutput]] = []
    known_at: float | None = None
    home_at: float | None = None
    home_xyz: np.ndarray | None = None
    try:
        for e in src.epochs():
            out = mission.step(e)
            src.act(out)
            t = e.localization.t_s
            outs.append((t, out))
            if (src.t_back is not None and t >= src.t_back and known_at is None
                    and out.frames[mav].known):
                known_at = t
            if (known_at is not None and home_at is None
                    and out.mav_commands[mav].mode is not MavMode.ODOM):
                home_at, home_xyz = t, sim.robots.mav_xyz[mav].copy()
            if home_at is not None and t >= home_at + 1.0:
                break
    except _Planned:
        pass                           # the plan after the scan is not this test's
    assert src.t_back is not None and src.restart_yaw is not None, "the scan ended first"
    assert src.t_scan is not None
    t_scan = src.t_scan
    before = [o for t, o in outs if t_scan <= t < t_scan + 2.0]
    after = [(t, o) for t, o in outs if t >= src.t_back]
    # before the kill: a pose, the offset known and right (truth: the start headings)
    fo1 = before[-1].frames[mav]
    assert fo1.known and fo1.yaw_rad is not None and mav in before[-1].localization.poses
    truth1 = start_yaw[mav] - ugv_yaw
    assert abs(float(wrap_angle(fo1.yaw_rad - truth1))) < math.radians(3.0)
    # from its restart until the new offset is known: no pose, the health says so, and
    # it flies the calibration leg in its new odometry frame
    assert known_at is not None, "the offset was not estimated again"
    assert home_at is not None and home_xyz is not None, "it did not fly back"
    waiting = [o for t, o in after if t < known_at]
    assert waiting, "known again at once: the old offset was kept"
    for o in waiting:
        assert mav not in o.localization.poses
        assert o.frames[mav].restarts == 1
        assert mav in frame_fields(o.frames)["frame_unknown"].split(",")
        assert frame_fields(o.frames)["odom_restarts"] == f"{mav}=1"
        assert o.mav_commands[mav].mode is MavMode.ODOM
    # recovered: the new offset (truth: its heading at the restart) within twice its
    # reported sigma (and 8 degrees); the old one is TURN_RAD off.  A pose from then on;
    # the MAV flew the leg back to where it restarted and has the phase's command again
    last = after[-1][1]
    assert all(mav in o.localization.poses for t, o in after if t >= known_at)
    fo2 = last.frames[mav]
    truth2 = src.restart_yaw - ugv_yaw
    assert fo2.known and fo2.yaw_rad is not None
    err2 = abs(float(wrap_angle(fo2.yaw_rad - truth2)))
    assert err2 < min(2.0 * fo2.sigma_rad, math.radians(8.0))
    assert abs(float(wrap_angle(fo1.yaw_rad - truth2))) > math.radians(45.0)
    assert last.mav_commands[mav].mode is MavMode.ALTITUDE
    assert src.restart_xyz is not None
    assert float(np.linalg.norm((home_xyz - src.restart_xyz)[:2])) < 0.5
    print(f"{mav}: dead {DEAD_S} s from {src.t_back - DEAD_S:.1f} s, offset known again "
          f"{known_at - src.t_back:.1f} s after its restart; offset error before "
          f"{math.degrees(float(wrap_angle(fo1.yaw_rad - truth1))):.2f} deg, after "
          f"{math.degrees(float(wrap_angle(fo2.yaw_rad - truth2))):.2f} deg "
          f"(sigma {math.degrees(fo2.sigma_rad):.2f} deg)")


def test_a_restarted_ugv_drives_the_calibration_leg_in_its_new_odometry_frame() -> None:
    """The default room with a second UGV (``ugv1``, not the origin) killed 2 s into the
    scan and started again turned by ``TURN_RAD``: no pose for it while its new offset is
    unknown, and meanwhile the calibration leg along its new odometry x axis, out and
    back (it used to get the scan's turn in place: no translation, so no motion for its
    offset). Truth (the UGV's true path) checks that it drove it: out by the leg's length
    along its heading at the restart, back where it restarted after each cycle; and that
    the offset is known again (the localizer's copy of the old one withdrawn too: with
    it kept, it was still unknown 118 s after the restart), within twice its sigma of
    the new odometry frame's true yaw, with a pose from then on."""
    from covis.sim.mission_driver import mission_config_for, team_for
    from covis.sim.scenario import SimUgv, scenario_by_name

    base = scenario_by_name("default", 0)
    scn = base.model_copy(update={"ugvs": (*base.ugvs, SimUgv(id="ugv1", x=-3.0, y=1.0,
                                                              yaw_rad=2.0))})
    team, mcfg = team_for(scn), mission_config_for(scn)
    ugv = "ugv1"
    leg = mcfg.calibrate_ugv_leg_m
    assert team.origin != ugv and leg != 0.0
    sim, src, mission = _restart_run(scn, team, mcfg, ugv)
    half = abs(leg) / mcfg.calibrate_speed_m_s + mcfg.calibrate_settle_s   # out, or back
    half = max(half, math.hypot(*mcfg.calibrate_leg_odom_xy_m) / mcfg.calibrate_speed_m_s
               + mcfg.calibrate_settle_s)                                  # the MAVs' leg
    outs: list[tuple[float, MissionOutput, np.ndarray]] = []
    try:
        for e in src.epochs():
            out = mission.step(e)
            src.act(out)
            u = sim.robots.ugvs[ugv]
            outs.append((e.localization.t_s, out, np.array([u.x, u.y])))
            if src.t_back is not None and e.localization.t_s >= src.t_back + 4 * half and (
                    out.frames[ugv].known or e.localization.t_s >= src.t_back + RECOVER_S):
                break
    except _Planned:
        pass
    assert src.t_back is not None and src.restart_yaw is not None, "the scan ended first"
    assert src.restart_xyz is not None
    t_back, p0 = src.t_back, src.restart_xyz[:2]
    before = [o for t, o, _ in outs if t < t_back - DEAD_S - 0.15]   # alive
    assert before[-1].phase is MissionPhase.UGV_SCAN and ugv in before[-1].localization.poses
    assert before[-1].ugv_commands[ugv].odom_x_m is None        # it was scanning
    after = [(t, o, xy) for t, o, xy in outs if t >= t_back]
    unknown = [(t, o, xy) for t, o, xy in after if not o.frames[ugv].known]
    assert unknown, "known again at once: the old offset was kept"
    for _, o, _ in unknown:
        assert ugv not in o.localization.poses
        assert o.frames[ugv].restarts == 1
        assert o.ugv_commands[ugv].odom_x_m in (leg, 0.0)
    cmds = [o.ugv_commands[ugv].odom_x_m for _, o, _ in unknown]
    assert leg in cmds and 0.0 in cmds                           # out and back
    # truth: out along its heading at the restart by the leg's length, and back
    heading = np.array([math.cos(src.restart_yaw), math.sin(src.restart_yaw)])
    along = [float((xy - p0) @ heading) for _, _, xy in after]
    across = [abs(float(heading[0] * (xy - p0)[1] - heading[1] * (xy - p0)[0]))
              for _, _, xy in after]
    assert min(along) < 0.9 * leg if leg < 0 else max(along) > 0.9 * leg
    assert max(across) < 0.1
    back = [xy for t, _, xy in after if abs((t - t_back) - 2 * half) < 0.15]
    assert back and float(np.linalg.norm(back[0] - p0)) < 0.15
    assert after[-1][1].frames[ugv].n_samples >= int(3 * half / 0.5)  # the new frame's
    fo = after[-1][1].frames[ugv]
    assert fo.known and fo.yaw_rad is not None, "the new offset was never known"
    known_at = next(t for t, o, _ in after if o.frames[ugv].known)
    assert all(ugv in o.localization.poses for t, o, _ in after if t >= known_at)
    ugv_yaw = {u.id: float(u.yaw_rad) for u in scn.ugvs}[team.origin]
    err = abs(float(wrap_angle(fo.yaw_rad - (src.restart_yaw - ugv_yaw))))
    assert err < min(2.0 * fo.sigma_rad, math.radians(8.0))
    print(f"{ugv}: leg {leg:+.1f} m driven ({min(along):+.2f} m along its heading); "
          f"offset known again {known_at - t_back:.1f} s after the restart, error "
          f"{math.degrees(err):.2f} deg (sigma {math.degrees(fo.sigma_rad):.1f} deg, "
          f"{fo.n_samples} samples)")


def test_the_origin_ugv_whose_odometry_restarts_gets_an_offset_to_the_common_frame() -> None:
    """The origin UGV killed 2 s into the scan and started again turned by ``TURN_RAD``.
    The common frame is its *first* odometry frame and stays so: its new odometry frame
    has an offset to it (its heading at the restart, against its start heading), unknown
    until its motion (the calibration leg along its new x axis) against its UWB positions
    gives it. It used to keep the offset zero: its heading was then 157 degrees off, and
    the scan and the plan went on with it. Truth: the offset within twice its sigma (and 8
    degrees) of the true new frame's, the heading of its pose and of the UGV given to the
    planner within 3 degrees of its true heading in the common frame (the world mapped
    through its true start pose), its position there within 0.3 m; no pose meanwhile, the
    leg driven along its heading at the restart; and the scan ends (the mission asks for
    its plan)."""
    from covis.rotations import wxyz_to_yaw
    from covis.sim.mission_driver import mission_config_for, team_for
    from covis.sim.scenario import scenario_by_name

    scn = scenario_by_name("default", 0)
    team, mcfg = team_for(scn), mission_config_for(scn)
    origin = team.origin
    leg = mcfg.calibrate_ugv_leg_m
    sim, src, mission = _restart_run(scn, team, mcfg, origin)
    start = next(u for u in scn.ugvs if u.id == origin)
    yaw0, p0_world = float(start.yaw_rad), np.array([start.x, start.y])

    def common_truth() -> tuple[np.ndarray, float]:
        """The origin's true planar position and heading in the common frame."""
        u = sim.robots.ugvs[origin]
        c, s = math.cos(yaw0), math.sin(yaw0)
        d = np.array([u.x, u.y]) - p0_world
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]]), float(u.yaw_rad) - yaw0

    outs: list[tuple[float, MissionOutput, np.ndarray, float, np.ndarray]] = []
    planned = False
    try:
        for e in src.epochs():
            out = mission.step(e)
            src.act(out)
            u = sim.robots.ugvs[origin]
            outs.append((e.localization.t_s, out, *common_truth(), np.array([u.x, u.y])))
            if src.t_back is not None and e.localization.t_s >= src.t_back + 3 * RECOVER_S:
                break
    except _Planned:
        planned = True
    assert src.t_back is not None and src.restart_yaw is not None, "the scan ended first"
    assert src.restart_xyz is not None
    t_back = src.t_back
    before = [o for t, o, *_ in outs if t < t_back - DEAD_S - 0.15]
    assert before[-1].phase is MissionPhase.UGV_SCAN and origin in before[-1].localization.poses
    after = [(t, o, xy, yaw, w) for t, o, xy, yaw, w in outs if t >= t_back]
    unknown = [o for _, o, *_ in after if not o.frames[origin].known]
    assert unknown, "known at once: the restart was not taken"
    for o in unknown:
        assert origin not in o.localization.poses
        assert o.frames[origin].restarts == 1
        assert origin in frame_fields(o.frames)["frame_unknown"].split(",")
        assert o.ugv_commands[origin].odom_x_m in (leg, 0.0)
    assert leg in [o.ugv_commands[origin].odom_x_m for o in unknown]
    # truth: the leg along its heading at the restart
    heading = np.array([math.cos(src.restart_yaw), math.sin(src.restart_yaw)])
    along = [float((w - src.restart_xyz[:2]) @ heading) for *_, w in after]
    assert min(along) < 0.9 * leg if leg < 0 else max(along) > 0.9 * leg
    known_at = next(t for t, o, *_ in after if o.frames[origin].known)
    assert known_at - t_back < RECOVER_S
    # the new offset against the truth: its heading at the restart in the common frame
    fo = after[-1][1].frames[origin]
    assert fo.known and fo.yaw_rad is not None and fo.source == "motion"
    err = abs(float(wrap_angle(fo.yaw_rad - (src.restart_yaw - yaw0))))
    assert err < min(2.0 * fo.sigma_rad, math.radians(8.0))
    # its poses from the next epoch on (the localizer gets its odometry from then on):
    # heading and position against the truth in the common frame
    known = [(o, xy, yaw) for t, o, xy, yaw, _ in after if t > known_at + 1e-6]
    assert all(origin in o.localization.poses for o, _, _ in known)
    yaw_err = max(abs(float(wrap_angle(wxyz_to_yaw(o.localization.poses[origin]
                                                   .orientation_wxyz) - yaw)))
                  for o, _, yaw in known)
    pos_err = max(float(np.linalg.norm(o.localization.poses[origin].position_xyz[:2] - xy))
                  for o, xy, _ in known)
    assert yaw_err < math.radians(3.0)
    assert pos_err < 0.3
    # the scan ended: the mission asked for its plan, the origin UGV in it where it is
    assert planned, "the scan never ended"
    planner = mission.planner
    assert isinstance(planner, _StopAtPlan) and planner.scenario is not None
    ugv = next(u for u in planner.scenario["ugvs"] if u["id"] == origin)
    xy, yaw = common_truth()
    assert abs(float(wrap_angle(ugv["yaw"] - yaw))) < math.radians(3.0)
    assert float(np.hypot(ugv["x"] - xy[0], ugv["y"] - xy[1])) < 0.3
    print(f"{origin}: offset known again {known_at - t_back:.1f} s after its restart, "
          f"error {math.degrees(err):.2f} deg (sigma {math.degrees(fo.sigma_rad):.2f} deg); "
          f"pose heading error at most {math.degrees(yaw_err):.2f} deg, position "
          f"{pos_err:.3f} m; planner's heading error "
          f"{math.degrees(float(wrap_angle(ugv['yaw'] - yaw))):.2f} deg")


def _vio(t: float, xy: np.ndarray, yaw: float = 0.0) -> VioSample:
    return VioSample(t, np.array([xy[0], xy[1], 0.0]), yaw_to_wxyz(yaw))


def test_the_origin_frame_offsets_closed_form() -> None:
    """``FrameOffsets`` alone, on exact positions: an origin restart before the common frame
    is fixed (no update yet) leaves the origin the frame's definition (offset 0, known,
    one restart counted); one after it makes the origin's new odometry frame a robot
    frame like any other, unknown until its motion, then the rotation psi of
    g = R(psi) v + t that generated the positions (to 1e-6 rad)."""
    fo = FrameOffsets(["ugv0", "mav0"], "ugv0")
    fo.start(0.0)
    fo.watch(0.0, {"ugv0": _vio(0.0, np.zeros(2))})
    assert fo.watch(5.0, {"ugv0": _vio(5.0, np.zeros(2))}) == ("ugv0",)   # a 5 s gap
    o = fo.offset("ugv0")
    assert (o.known, o.yaw_rad, o.source, o.restarts) == (True, 0.0, "origin", 1)
    # the frame is fixed (oriented: the first update), then the origin restarts again
    fo.update(5.0, {"ugv0": np.zeros(2)}, {"ugv0": _vio(5.0, np.zeros(2))}, None)
    assert fo.watch(9.0, {"ugv0": _vio(9.0, np.zeros(2))}) == ("ugv0",)
    o = fo.offset("ugv0")
    assert not o.known and o.yaw_rad is None and o.restarts == 2
    psi, t0 = 2.1, np.array([0.7, -0.4])
    R = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
    for k in range(40):                       # out 2 m and back, drifting 2 m aside
        t = 9.0 + 0.5 * k
        v = np.array([-min(k, 40 - k) / 10.0, 0.05 * k])
        fo.update(t, {"ugv0": R @ v + t0}, {"ugv0": _vio(t, v)}, {"ugv0": 0.05})
    o = fo.offset("ugv0")
    assert o.known and o.source == "motion" and o.restarts == 2
    assert o.yaw_rad is not None and abs(float(wrap_angle(o.yaw_rad - psi))) < 1e-6
