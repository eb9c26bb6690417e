"""Frame offsets from UWB + VIO motion: closed-form recovery, prior fusion, honest sigma."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from covis.localization import VioSample
from covis.mission.frames import FrameConfig, FrameOffsets
from covis.rotations import wrap_angle, yaw_to_wxyz


def _feed(est: FrameOffsets, robot: str, psi: float, path_odom: np.ndarray,
          noise_m: float, rng: np.random.Generator, crlb_m: float = 0.05,
          t0_s: float = 0.0) -> None:
    """The robot moves along ``path_odom`` (its odometry frame); the localizer reports
    R(psi) v + t plus noise in the common frame."""
    c, s = math.cos(psi), math.sin(psi)
    R = np.array([[c, -s], [s, c]])
    t0 = np.array([2.0, -1.0])
    for k, v in enumerate(path_odom):
        g = R @ v + t0 + rng.normal(0.0, noise_m, 2)
        sample = VioSample(t_s=t0_s + 0.5 * k, position_xyz=np.array([v[0], v[1], 1.0]),
                           orientation_wxyz=yaw_to_wxyz(0.0))
        est.update(t0_s + 0.5 * k, {robot: g}, {robot: sample}, {robot: crlb_m})


def _leg(n: int = 16, length_m: float = 1.5) -> np.ndarray:
    out = np.linspace(0.0, length_m, n // 2)
    back = out[::-1]
    return np.column_stack([np.zeros(n), np.r_[out, back]])


def test_noise_free_motion_recovers_the_offset_exactly() -> None:
    est = FrameOffsets(["ugv0", "mav0"], "ugv0")
    _feed(est, "mav0", 0.7, _leg(), 0.0, np.random.default_rng(0))
    fo = est.offset("mav0")
    assert fo.yaw_rad == pytest.approx(0.7, abs=1e-9)
    assert fo.source == "motion"
    origin = est.offset("ugv0")
    # Zero by definition; its heading drifts with its VIO at the specified rate.
    rate = est.config.vio_yaw_drift_rad_s
    assert origin.yaw_rad == 0.0 and origin.known
    assert origin.sigma_rad == pytest.approx(rate * 0.5 * (len(_leg()) - 1), rel=1e-12)


def test_nothing_known_without_motion_or_prior() -> None:
    est = FrameOffsets(["ugv0", "mav0"], "ugv0")
    fo = est.offset("mav0")
    assert fo.yaw_rad is None and not fo.known and math.isinf(fo.sigma_rad)
    # Hovering in place gives no direction either.
    _feed(est, "mav0", 0.3, np.zeros((10, 2)), 0.0, np.random.default_rng(0))
    assert not est.offset("mav0").known


def test_prior_alone_and_prior_fused_with_motion() -> None:
    sigma0 = math.radians(5.0)
    no_drift = FrameConfig(vio_yaw_drift_rad_s=0.0)
    est = FrameOffsets(["ugv0", "mav0"], "ugv0", priors_rad={"mav0": 0.1},
                       prior_sigma_rad=sigma0, known_sigma_rad=math.radians(6.0),
                       config=no_drift)
    fo = est.offset("mav0")
    assert fo.yaw_rad == pytest.approx(0.1) and fo.sigma_rad == pytest.approx(sigma0)
    assert fo.known and fo.source == "prior"
    _feed(est, "mav0", 0.0, _leg(), 0.02, np.random.default_rng(1))
    fo = est.offset("mav0")
    assert fo.source == "prior+motion"
    # Closed form: inverse-variance weighting of the prior and the motion fit.
    motion = FrameOffsets(["ugv0", "mav0"], "ugv0", config=no_drift)
    _feed(motion, "mav0", 0.0, _leg(), 0.02, np.random.default_rng(1))
    fm = motion.offset("mav0")
    assert fm.yaw_rad is not None
    w = sigma0**2 / (sigma0**2 + fm.sigma_rad**2)
    assert fo.yaw_rad == pytest.approx(0.1 + w * (fm.yaw_rad - 0.1), abs=1e-12)
    assert fo.sigma_rad == pytest.approx(
        math.sqrt(sigma0**2 * fm.sigma_rad**2 / (sigma0**2 + fm.sigma_rad**2)), abs=1e-12)
    assert fo.sigma_rad < min(sigma0, fm.sigma_rad)


def test_reported_sigma_covers_the_true_error() -> None:
    """Over seeded noisy legs (independent noise, 5 cm), the error stays within 3 sigma
    of the reported sigma nearly always and the sigma is not wildly pessimistic."""
    z = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        psi = float(rng.uniform(-math.pi, math.pi))
        est = FrameOffsets(["ugv0", "mav0"], "ugv0",
                           config=FrameConfig(correlation_inflation=1.0, frame_sigma_rad=0.0,
                                              vio_yaw_drift_rad_s=0.0))
        _feed(est, "mav0", psi, _leg(20, 2.0), 0.05, rng)
        fo = est.offset("mav0")
        assert fo.yaw_rad is not None
        z.append(float(wrap_angle(fo.yaw_rad - psi)) / fo.sigma_rad)
    z_arr = np.abs(np.array(z))
    assert np.mean(z_arr < 3.0) >= 0.95
    assert 0.5 < float(np.sqrt(np.mean(np.square(z)))) < 1.6


def test_sigma_adds_the_common_frame_and_the_vio_drift_in_quadrature() -> None:
    """sigma^2 = fit^2 + frame^2 + (rate t)^2: the same noisy leg with and without the
    frame and drift terms (the fit part is identical)."""
    rate, frame = math.radians(0.5) / 60.0, math.radians(0.8)
    bare = FrameOffsets(["ugv0", "mav0"], "ugv0",
                        config=FrameConfig(frame_sigma_rad=0.0, vio_yaw_drift_rad_s=0.0))
    full = FrameOffsets(["ugv0", "mav0"], "ugv0",
                        config=FrameConfig(frame_sigma_rad=0.0, vio_yaw_drift_rad_s=rate))
    full.set_frame_sigma(frame)
    for est in (bare, full):
        _feed(est, "mav0", 0.4, _leg(20, 2.0), 0.03, np.random.default_rng(5))
    t_end = 0.5 * 19
    fb, ff = bare.offset("mav0"), full.offset("mav0")
    assert ff.yaw_rad == fb.yaw_rad
    assert ff.sigma_rad == pytest.approx(
        math.sqrt(fb.sigma_rad**2 + frame**2 + (rate * t_end)**2), rel=1e-12)


def test_vio_drift_counts_from_the_start_not_from_the_stamps_origin() -> None:
    """With a recording's absolute stamps (1.7e9 s) the drift term is r (t - t_start),
    as with stamps from 0; before the fix it was r t, and no offset was ever known."""
    rate = math.radians(0.5) / 60.0
    runs = []
    for t0, start in ((0.0, 0.0), (1.7e9, 1.7e9 - 4.0)):
        est = FrameOffsets(["ugv0", "mav0"], "ugv0",
                           config=FrameConfig(frame_sigma_rad=0.0, vio_yaw_drift_rad_s=rate))
        est.start(start)
        est.start(start + 100.0)          # the first call wins
        _feed(est, "mav0", 0.4, _leg(20, 2.0), 0.03, np.random.default_rng(5), t0_s=t0)
        runs.append(est)
    absolute = runs[1].offset("mav0")
    drift = rate * (0.5 * 19 + 4.0)        # from the start, 4 s before the first sample
    assert runs[1].offset("ugv0").sigma_rad == pytest.approx(drift, rel=1e-9)
    assert absolute.known
    assert absolute.yaw_rad == pytest.approx(runs[0].offset("mav0").yaw_rad, abs=1e-9)
    fit_var = runs[0].offset("mav0").sigma_rad**2 - (rate * 0.5 * 19)**2
    assert absolute.sigma_rad == pytest.approx(math.sqrt(fit_var + drift**2), rel=1e-6)


def test_reported_sigma_is_calibrated_with_frame_error_and_sim_vio_drift() -> None:
    """The honest case over seeds: the simulator's VIO (sim.vio, constant-rate yaw drift of
    a random sign plus a random walk) and a common frame rotated by an error drawn with
    the sigma the mission is told; the heading error (offset + VIO yaw against the true
    yaw, at the end of a 60 s run) over its reported sigma is about unit normal."""
    from covis.sim.vio import VioModel

    frame_sigma = math.radians(0.8)
    z = []
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        psi = float(rng.uniform(-math.pi, math.pi))    # the robot's true launch heading
        eps = float(rng.normal(0.0, frame_sigma))       # the common frame's error
        track = VioModel().start(0.0, np.zeros(3), psi, rng)
        est = FrameOffsets(["ugv0", "mav0"], "ugv0")
        est.set_frame_sigma(frame_sigma)
        ce, se = math.cos(eps), math.sin(eps)
        R_eps = np.array([[ce, -se], [se, ce]])
        reading = None
        for k in range(121):
            t = 0.5 * k
            # out 2 m and back along the robot's launch heading, then hover
            along = 2.0 * min(t / 5.0, max(2.0 - t / 5.0, 0.0))
            p = np.array([math.cos(psi), math.sin(psi), 0.0]) * along + np.array([3.0, 1.0, 1.0])
            reading = track.update(t, p, psi, rng)
            g = R_eps @ p[:2] + rng.normal(0.0, 0.03, 2)
            est.update(t, {"mav0": g}, {"mav0": VioSample(t, reading.position_xyz,
                                                          reading.orientation_wxyz)},
                       {"mav0": 0.03})
        fo = est.offset("mav0")
        assert fo.yaw_rad is not None and reading is not None
        heading_est = fo.yaw_rad + reading.yaw_rad
        z.append(float(wrap_angle(heading_est - psi)) / fo.sigma_rad)
    z_arr = np.abs(np.array(z))
    assert np.mean(z_arr < 3.0) >= 0.95
    assert 0.5 < float(np.sqrt(np.mean(np.square(z)))) < 1.5


def test_orientation_sigma_closed_form() -> None:
    """Two MAVs at 3 m and 4 m from the UGV: sigma^-2 = sum r^2 / (s_m^2 + s_u^2), with the
    per-node sigma floored; a MAV in view of another UGV does not count."""
    from covis.mission import TeamMav, TeamSpec, TeamUgv
    from covis.mission.mission import orientation_sigma_rad

    team = TeamSpec(ugvs=(TeamUgv(id="ugv0"), TeamUgv(id="ugv1")),
                    mavs=(TeamMav(id="mav0", start_in_view_of="ugv0"),
                          TeamMav(id="mav1", start_in_view_of="ugv0"),
                          TeamMav(id="mav2", start_in_view_of="ugv1")),
                    static_nodes=(), origin="ugv0", axis="ugv1")
    pos = {"ugv0": np.zeros(2), "ugv1": np.array([0.0, 50.0]), "mav0": np.array([3.0, 0.0]),
           "mav1": np.array([0.0, -4.0]), "mav2": np.array([0.0, 51.0])}
    crlb = {"ugv0": 0.06, "ugv1": 0.01, "mav0": 0.08, "mav1": 0.02, "mav2": 0.01}
    s0 = 1.0 / math.sqrt(9.0 / (0.08**2 + 0.06**2) + 16.0 / (0.05**2 + 0.06**2))
    s1 = 1.0 / math.sqrt(1.0 / (0.05**2 + 0.05**2))      # mav2 at 1 m, both floored
    got = orientation_sigma_rad(team, pos, crlb, floor_m=0.05)
    assert got == pytest.approx(max(s0, s1), rel=1e-12)
    assert orientation_sigma_rad(team, {"ugv0": np.zeros(2)}, crlb) is None


def _fly_lawnmower(track: Any, ests: list[FrameOffsets], psi: float, pattern_rad: float,
                   legs: int, rng: np.random.Generator) -> Any:
    """Fly ``legs`` legs of 5 m, 1 m apart, at 0.5 m/s (a sample every 0.5 s), the pattern
    turned by ``pattern_rad``, true heading ``psi``: feed every estimator in ``ests`` the
    exact common-frame positions and ``track``'s VIO readings; return the last reading."""
    c, s = math.cos(pattern_rad), math.sin(pattern_rad)
    reading = None
    for k in range(20 * legs + 1):
        t = 0.5 * k
        leg, frac = divmod(t / 10.0, 1.0)
        x = 5.0 * (frac if int(leg) % 2 == 0 else 1.0 - frac)
        p = np.array([c * x - s * leg, s * x + c * leg, 1.5])
        reading = track.update(t, p, psi, rng)
        sample = VioSample(t, reading.position_xyz, reading.orientation_wxyz)
        for est in ests:
            est.update(t, {"mav0": p[:2]}, {"mav0": sample}, {"mav0": 0.05})
    assert reading is not None
    return reading


def test_vio_translation_drift_is_not_read_as_a_rotation() -> None:
    """A 40 m flight under the simulator's VIO (1% translation drift along a slowly
    wandering direction, no yaw drift), exact common-frame positions: the fit with the
    drift term recovers the true offset to a few hundredths of a degree; the rigid fit
    (``vio_drift_fraction`` 0) reads the drift as a rotation of tenths of a degree."""
    from covis.sim.vio import VioModel

    err_drift, err_rigid = [], []
    for seed in range(8):
        rng = np.random.default_rng(200 + seed)
        psi = float(rng.uniform(-math.pi, math.pi))
        track = VioModel(yaw_drift_deg_per_min=0.0, yaw_noise_rad_per_sqrt_s=0.0).start(
            0.0, np.zeros(3), psi, rng)
        ests = [FrameOffsets(["ugv0", "mav0"], "ugv0",
                             config=FrameConfig(vio_drift_fraction=f, vio_yaw_drift_rad_s=0.0,
                                                vio_yaw_rate_sigma_rad_s=0.0))
                for f in (0.02, 0.0)]
        _fly_lawnmower(track, ests, psi, 0.0, 8, rng)  # 80 s: 8 legs of 5 m
        got = [est.offset("mav0").yaw_rad for est in ests]
        assert got[0] is not None and got[1] is not None
        err_drift.append(abs(float(wrap_angle(got[0] - psi))))
        err_rigid.append(abs(float(wrap_angle(got[1] - psi))))
    assert max(err_drift) < math.radians(0.05)
    assert np.mean(err_rigid) > math.radians(0.1)
    assert np.mean(err_drift) < 0.25 * np.mean(err_rigid)


def test_vio_heading_drift_is_tracked_by_the_yaw_rate_term() -> None:
    """A 120 s lawnmower flight under the simulator's VIO with its yaw drift (0.5 degrees
    per minute, the positions integrated along the drifting heading; no translation
    drift), exact common-frame positions. The truth is the offset that maps the VIO's yaw
    onto the true yaw at the end (launch heading minus the VIO's yaw error then): the fit
    with the yaw-rate term finds it to a few hundredths of a degree; without the term
    (a constant offset over the window) it is off by a good part of the drift."""
    from covis.sim.vio import VioModel

    err_spin, err_const = [], []
    for seed in range(5):
        rng = np.random.default_rng(300 + seed)
        psi = float(rng.uniform(-math.pi, math.pi))
        track = VioModel(drift_fraction=0.0, noise_m_per_sqrt_m=0.0).start(
            0.0, np.zeros(3), psi, rng)
        ests = [FrameOffsets(["ugv0", "mav0"], "ugv0",
                             config=FrameConfig(vio_drift_fraction=0.0,
                                                vio_yaw_rate_sigma_rad_s=s))
                for s in (math.radians(1.0) / 60.0, 0.0)]
        # 12 legs of 5 m, 1 m apart, in the robot's start frame
        reading = _fly_lawnmower(track, ests, psi, psi, 12, rng)
        truth = float(wrap_angle(psi - reading.yaw_rad))   # true yaw (psi) - VIO yaw
        got = [est.offset("mav0").yaw_rad for est in ests]
        assert got[0] is not None and got[1] is not None
        err_spin.append(abs(float(wrap_angle(got[0] - truth))))
        err_const.append(abs(float(wrap_angle(got[1] - truth))))
    # the yaw random walk (2e-4 rad/sqrt(s), about 0.1 degrees over the flight) is not a rate
    assert max(err_spin) < math.radians(0.15)
    assert np.mean(err_const) > math.radians(0.3)
    assert np.mean(err_spin) < 0.25 * np.mean(err_const)


def test_a_rotated_common_frame_turns_every_offset_at_once() -> None:
    # The localizer re-orients the common frame by delta about a pivot: the samples
    # taken so far move with it, so the offset is psi + delta at once (noise-free: exact),
    # and the following samples (in the rotated frame) agree with them.
    delta, pivot = math.radians(0.8), np.array([0.3, -0.2])
    est = FrameOffsets(["ugv0", "mav0"], "ugv0", config=FrameConfig(vio_drift_fraction=0.0))
    _feed(est, "mav0", 0.7, _leg(), 0.0, np.random.default_rng(0))
    est.rotate_frame(delta, pivot)
    assert est.offset("mav0").yaw_rad == pytest.approx(0.7 + delta, abs=1e-9)
    c, s = math.cos(delta), math.sin(delta)
    R = np.array([[c, -s], [s, c]])
    t0 = R @ (np.array([2.0, -1.0]) - pivot) + pivot
    for k, v in enumerate(_leg()[::-1], start=len(_leg())):
        g = R @ (np.array([[math.cos(0.7), -math.sin(0.7)], [math.sin(0.7), math.cos(0.7)]])
                 @ v) + t0
        sample = VioSample(t_s=0.5 * k, position_xyz=np.array([v[0], v[1], 1.0]),
                           orientation_wxyz=yaw_to_wxyz(0.0))
        est.update(0.5 * k, {"mav0": g}, {"mav0": sample}, {"mav0": 0.05})
    assert est.offset("mav0").yaw_rad == pytest.approx(0.7 + delta, abs=1e-9)


def _fly_watched(est: FrameOffsets, robot: str, psi: float, t_xy: np.ndarray,
                 path_odom: np.ndarray, t0_s: float) -> float:
    """As the mission steps (``watch`` every epoch, then ``update``): the robot moves
    along ``path_odom`` in an odometry frame at yaw ``psi`` and origin ``t_xy`` of the
    common frame; exact positions. Returns the time after the last sample."""
    c, s = math.cos(psi), math.sin(psi)
    R = np.array([[c, -s], [s, c]])
    t = t0_s
    for v in path_odom:
        sample = VioSample(t_s=t, position_xyz=np.array([v[0], v[1], 1.0]),
                           orientation_wxyz=yaw_to_wxyz(0.0))
        est.watch(t, {robot: sample})
        est.update(t, {robot: R @ v + t_xy}, {robot: sample}, {robot: 0.05})
        t += 0.5
    return t


def test_a_restarted_odometry_is_estimated_anew() -> None:
    """A robot's odometry that resumes after more than ``restart_gap_s`` restarted at a
    new origin (a process killed and started again): the old offset is dropped, nothing
    is known until its motion gives the new one, which is then recovered exactly."""
    no_drift = FrameConfig(vio_yaw_drift_rad_s=0.0)
    psi1, psi2 = 0.7, -1.2            # the first and the restarted odometry frame's yaw
    est = FrameOffsets(["ugv0", "mav0"], "ugv0", priors_rad={"mav0": psi1},
                       config=no_drift)
    t = _fly_watched(est, "mav0", psi1, np.array([2.0, -1.0]), _leg(), 0.0)
    before = est.offset("mav0")
    assert before.known and before.yaw_rad == pytest.approx(psi1, abs=1e-6)
    assert before.restarts == 0
    # a gap shorter than restart_gap_s is an outage of the stream, not a restart
    t = _fly_watched(est, "mav0", psi1, np.array([2.0, -1.0]), _leg()[:2],
                     t + no_drift.restart_gap_s - 0.5)
    assert est.offset("mav0").known and est.offset("mav0").restarts == 0
    # killed; 3 s later its odometry starts again at a new origin and heading
    t_back = t + 3.0
    sample = VioSample(t_s=t_back, position_xyz=np.zeros(3), orientation_wxyz=yaw_to_wxyz(0.0))
    assert est.watch(t_back, {"mav0": sample}) == ("mav0",)
    gone = est.offset("mav0")
    assert not gone.known and gone.yaw_rad is None and gone.restarts == 1
    assert gone.source == "none"      # the launch-heading prior was the first start's
    # the restarted robot's motion: the new offset, exactly, and known again
    _fly_watched(est, "mav0", psi2, np.array([-4.0, 3.0]), _leg(), t_back + 0.5)
    after = est.offset("mav0")
    assert after.known and after.yaw_rad == pytest.approx(psi2, abs=1e-6)
    assert after.restarts == 1 and after.t_known_s is not None and after.t_known_s > t_back
    # without the rule (a gap it never takes for a restart) the old frame's samples stay
    # and the fit mixes the two frames: the estimate is off by far more than the
    # known-sigma, still reported known
    blind = FrameOffsets(["ugv0", "mav0"], "ugv0", priors_rad={"mav0": psi1},
                         config=no_drift.model_copy(update={"restart_gap_s": 1e9}))
    t = _fly_watched(blind, "mav0", psi1, np.array([2.0, -1.0]), _leg(), 0.0)
    _fly_watched(blind, "mav0", psi2, np.array([-4.0, 3.0]), _leg(), t + 3.0)
    stale = blind.offset("mav0")
    assert stale.known and stale.yaw_rad is not None
    assert abs(float(wrap_angle(stale.yaw_rad - psi2))) > math.radians(10.0)


def test_restart_is_judged_on_every_epoch_not_only_oriented_ones() -> None:
    """``watch`` sees the VIO every epoch; a pause in ``update`` (the localizer not
    oriented for a while) with the VIO flowing is no restart."""
    est = FrameOffsets(["ugv0", "mav0"], "ugv0", config=FrameConfig(vio_yaw_drift_rad_s=0.0))
    t = _fly_watched(est, "mav0", 0.3, np.zeros(2), _leg(), 0.0)
    for k in range(20):               # 10 s of VIO without any update
        est.watch(t + 0.5 * k, {"mav0": VioSample(t_s=t + 0.5 * k, position_xyz=np.zeros(3),
                                                  orientation_wxyz=yaw_to_wxyz(0.0))})
    fo = est.offset("mav0")
    assert fo.known and fo.restarts == 0 and fo.yaw_rad == pytest.approx(0.3, abs=1e-6)


def test_a_restart_within_the_gap_shows_as_a_jump_of_the_odometry() -> None:
    """A restart faster than ``restart_gap_s`` (the process back within a second): the
    VIO reading jumps back to its new origin, further than the robot moves in that time,
    or its heading turns faster than it can; motion within those bounds is no restart."""
    cfg = FrameConfig()
    est = FrameOffsets(["ugv0", "mav0"], "ugv0", config=cfg)

    def at(t: float, x: float, y: float, yaw: float = 0.0) -> tuple[str, ...]:
        return est.watch(t, {"mav0": VioSample(t_s=t, position_xyz=np.array([x, y, 1.0]),
                                               orientation_wxyz=yaw_to_wxyz(yaw))})

    assert at(0.0, 0.0, 0.0) == ()
    # as fast as the bound allows, less a centimetre: no restart
    assert at(0.5, 0.0, cfg.restart_jump_m + 0.5 * cfg.restart_speed_m_s - 0.01) == ()
    assert at(1.0, 0.0, 8.0) == ("mav0",)          # 4.5 m in 0.5 s: restarted
    turn = cfg.restart_yaw_jump_rad + 0.1 * cfg.restart_yaw_rate_rad_s
    assert at(1.1, 0.0, 8.0, turn - 0.01) == ()
    assert at(1.2, 0.0, 8.0, 2 * turn) == ("mav0",)
    assert est.offset("mav0").restarts == 2
