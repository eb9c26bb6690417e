"""A hardware-style recording of a simulated mission replays through ``covis localize`` and
through the whole mission, scored against the simulator's truth.

The recording (``hw_recording``) holds what the real drivers publish (Livox ``CustomMsg`` in
an upside-down lidar's frame, RealSense 16UC1 depth in the optical frame of a camera pitched
20 deg down, a VIO ``Odometry`` of a sensor mounted ahead of and yawed against the base, a
range finder tilted 20 deg behind the base, UWB ``Range`` as ``covis driver uwb`` records
it), the relay's base-frame topics made from them, merged by ``covis driver merge``.  The
localize config is ``covis driver topics``' and the mission's team ``team_spec`` of the
same hardware config.  Truth (the simulator's poses and camera poses) is only used here,
for scoring; each score is compared with the live simulated mission's in the same run.
The team's shared camera mount is left at its default (36 deg down): the replay must use
each MAV's own 20 deg extrinsic to place the depth frames.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import yaml

from covis.mission import MissionEpoch, MissionOutput, MissionPhase

pytestmark = pytest.mark.slow

PITCH_RAD = math.radians(20.0)


def _planner() -> Any:
    from covis.mission.messages import PlanOutcome
    from covis.mission.planner import DmtspnPlanner
    from covis.planning.checker import check_plan
    from covis.planning.dmtspn import plan_mission
    from covis.planning.scenario import PlannerOptions, PlanningScenario

    class OursOnly(DmtspnPlanner):
        """The mission's planner without the unconstrained baseline (a comparison this
        test does not score): half the planning time."""

        def _plan_scenario(self, scn: PlanningScenario, rng: np.random.Generator,
                           t_start_s: float) -> PlanOutcome:
            ours = plan_mission(scn, rng=rng, constrained=True)
            return PlanOutcome(ours=ours, baseline=None, ours_report=check_plan(ours, scn),
                               baseline_report=None, t_start_s=t_start_s,
                               baseline_error="not planned")

    # the round budget binds (not the time limit): the same plan under any load
    return OursOnly(attempts=1, max_drops=1,
                    options=PlannerOptions(dtspn_time_limit_s=5.0, max_iterations=2))


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from hw_recording import sim_team_hardware, write_hardware_recording

    from covis.drivers.mission_replay import replay_mission
    from covis.drivers.team import team_spec
    from covis.drivers.topics import localize_config
    from covis.io.localize_config import load_run_config
    from covis.io.uwb_replay import replay_bag
    from covis.sim.demo_config import QUICK_DRIVER
    from covis.sim.mission_driver import mission_config_for, run_mission
    from covis.sim.scenario import scenario_by_name

    work = tmp_path_factory.mktemp("hw_replay")
    scn = scenario_by_name("default", 0)
    scn = scn.model_copy(update={"mavs": tuple(
        m.model_copy(update={"camera_pitch_down_deg": math.degrees(PITCH_RAD)})
        for m in scn.mavs)})
    # the simulated team hovers 3 s after its plan: the replay's own plan may differ a little
    mcfg = mission_config_for(scn, refine=False, hover_after_plan_s=3.0)
    epochs: list[MissionEpoch] = []
    live: list[MissionOutput] = []
    run = run_mission(scn, rng=np.random.default_rng(0), mission_config=mcfg,
                      driver=QUICK_DRIVER.model_copy(update={"lidar_points": 2000}),
                      planner=_planner(), on_epoch=lambda e, o: (epochs.append(e), live.append(o)))
    assert live[-1].phase is MissionPhase.DONE

    hw = sim_team_hardware(scn, camera_pitch_rad=PITCH_RAD)
    bag = write_hardware_recording(work / "team.mcap", epochs, hw, work)
    (work / "team-localize.yaml").write_text(
        yaml.safe_dump(localize_config(hw, origin="ugv0", axis="uwb0"), sort_keys=False))
    cfg = load_run_config(work / "team-localize.yaml")
    localized = replay_bag(bag, cfg, work / "localize")             # covis localize

    # the operator's knowledge of the run (field of view, surveyed launch headings)
    fields = {"fov_h_rad": scn.lidar.fov_h_rad, "fov_v_rad": scn.lidar.fov_v_rad,
              "lidar_max_range_m": min(scn.lidar.max_range_m, 40.0),
              "launch_heading_prior_rad": run.team.launch_heading_prior_rad,
              "launch_heading_sigma_rad": run.team.launch_heading_sigma_rad}
    launch = {m.id: m.start_in_view_of for m in scn.mavs if m.start_in_view_of}
    team = team_spec(hw, origin="ugv0", axis="uwb0", start_in_view_of=launch, **fields)
    assert team.camera.pitch_down_rad == pytest.approx(math.radians(36.0))  # not the MAVs'
    outs: list[MissionOutput] = []
    replay = replay_mission(bag, hw, cfg, origin="ugv0", axis="uwb0", start_in_view_of=launch,
                            mission=mcfg.model_copy(update={"hover_after_plan_s": 0.5}),
                            seed=1, planner=_planner(), team=fields, on_output=outs.append)
    return {"run": run, "live": live, "epochs": epochs, "localized": localized,
            "outs": outs, "result": replay.result, "team": team, "hw": hw,
            "rejected": dict(replay.rejected), "bag": bag, "replay": replay, "work": work,
            "localize_config": work / "team-localize.yaml"}


def _align_rmse(est: dict[str, np.ndarray], true: dict[str, np.ndarray]) -> float:
    """RMSE after the best 2D rigid alignment (rotation or reflection, translation)."""
    ids = sorted(est)
    A = np.array([est[i][:2] for i in ids])
    B = np.array([true[i][:2] for i in ids])
    A0, B0 = A - A.mean(0), B - B.mean(0)
    best = math.inf
    for flip in (1.0, -1.0):
        Af = A0 * np.array([1.0, flip])
        U, _, Vt = np.linalg.svd(Af.T @ B0)
        R = U @ Vt
        if np.linalg.det(R) < 0:
            U[:, -1] *= -1
            R = U @ Vt
        best = min(best, float(np.sqrt(np.mean(np.sum((Af @ R - B0) ** 2, axis=1)))))
    return best


def _world(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.asarray(T[:3, :3] @ np.asarray(p, dtype=np.float64)[:3] + T[:3, 3])


def _median_nn_m(cloud: np.ndarray, truth: np.ndarray, n: int = 20000) -> float:
    from scipy.spatial import cKDTree

    step = max(1, len(cloud) // n)
    d, _ = cKDTree(truth).query(cloud[::step])
    return float(np.median(d))


def test_custom_msg_bytes_equal_rosbags_cdr() -> None:
    """The recording's fast ``CustomMsg`` serializer writes rosbags' bytes exactly."""
    from hw_recording import _typestore, custom_msg_cdr, custom_msg_points

    from covis.drivers.relay import livox_points_xyz

    ts = _typestore()
    P = ts.types["livox_interfaces/msg/CustomPoint"]
    M = ts.types["livox_interfaces/msg/CustomMsg"]
    for frame in ("", "ab", "ugv0_livox_frame"):
        for n in (0, 1, 3):
            pts = np.random.default_rng(n).normal(size=(n, 3))
            data = custom_msg_cdr(1_748_736_000_123_456_789, frame, 77, pts)
            msg = ts.deserialize_cdr(data, "livox_interfaces/msg/CustomMsg")
            ref = ts.serialize_cdr(M(
                header=msg.header, timebase=77, point_num=n, lidar_id=0,
                rsvd=np.zeros(3, dtype=np.uint8),
                points=[P(offset_time=0, x=float(a), y=float(b), z=float(c), reflectivity=100,
                          tag=0, line=i % 6) for i, (a, b, c) in enumerate(pts)]),
                "livox_interfaces/msg/CustomMsg")
            assert bytes(ref) == data
            assert msg.header.frame_id == frame and msg.point_num == n
            np.testing.assert_array_equal(livox_points_xyz(msg), custom_msg_points(data))


def test_the_recording_holds_the_drivers_topics_and_frames(replayed: dict[str, Any]) -> None:
    from covis.io.bag import BagReader

    with BagReader(replayed["bag"]) as reader:
        topics = reader.info.topics
    assert topics["/ugv0/livox/lidar"] == "livox_interfaces/msg/CustomMsg"
    assert topics["/ugv0/lidar/points"] == "sensor_msgs/msg/PointCloud2"
    for m in ("mav0", "mav1"):
        assert topics[f"/{m}/camera/depth/image_rect_raw"] == "sensor_msgs/msg/Image"
        assert topics[f"/{m}/camera/depth/camera_info"] == "sensor_msgs/msg/CameraInfo"
        assert topics[f"/{m}/vio/odom"] == topics[f"/{m}/odom"] == "nav_msgs/msg/Odometry"
        assert topics[f"/{m}/rangefinder/range"] == "sensor_msgs/msg/Range"
        assert topics[f"/{m}/rangefinder"] == "sensor_msgs/msg/Range"
    assert topics["/uwb/tof/n_ugv0/n_uwb0/distance"] == "sensor_msgs/msg/Range"
    assert topics["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert replayed["rejected"] == {}


def test_covis_localize_replay_against_truth(replayed: dict[str, Any]) -> None:
    run, live, loc = replayed["run"], replayed["live"], replayed["localized"]
    assert loc.complete and not loc.missing_nodes
    assert len(loc.results) == len(live)          # one replay epoch per simulated epoch
    ours, base = [], []
    for k, (res, out) in enumerate(zip(loc.results, live, strict=True)):
        raw = out.localization_raw.positions_xy
        if res.state.value != "LOCALIZED" or len(raw) < len(res.positions_xy):
            continue
        true = {n: run.true_xyz[n][k] for n in res.positions_xy}
        ours.append(_align_rmse(dict(res.positions_xy), true))
        base.append(_align_rmse({n: raw[n] for n in res.positions_xy}, true))
    assert len(ours) > 0.9 * len(live)
    rmse, rmse_live = float(np.sqrt(np.mean(np.square(ours)))), \
        float(np.sqrt(np.mean(np.square(base))))
    print(f"covis localize on the hardware recording: RMSE {rmse:.3f} m over {len(ours)} "
          f"epochs; the live simulated mission's localizer {rmse_live:.3f} m")
    assert rmse < 0.25
    assert rmse <= rmse_live + 0.05


def test_mission_replay_phases_and_poses_against_truth(replayed: dict[str, Any]) -> None:
    run, outs, live = replayed["run"], replayed["outs"], replayed["live"]
    seen = {o.phase for o in outs}
    assert seen >= {MissionPhase.ORIENT, MissionPhase.CALIBRATE, MissionPhase.UGV_SCAN,
                    MissionPhase.FLY, MissionPhase.DONE}
    assert outs[-1].phase is MissionPhase.DONE
    assert any(o.plan is not None for o in outs)
    # the recording's absolute stamps (1.7e9 s) change nothing: each phase the robots
    # acted out live starts at the same epoch in the replay (integer-ns durations)
    def starts(seq: list[MissionOutput]) -> dict[MissionPhase, int]:
        first: dict[MissionPhase, int] = {}
        for k, o in enumerate(seq):
            first.setdefault(o.phase, k)
        return first

    live_starts, replay_starts = starts(live), starts(outs)
    acted = (MissionPhase.WAIT_RIGID, MissionPhase.LOCALIZE, MissionPhase.TAKE_OFF,
             MissionPhase.ORIENT, MissionPhase.CALIBRATE, MissionPhase.UGV_SCAN)
    print("phase starts (epoch) live / replay:",
          {p.value: (live_starts.get(p), replay_starts.get(p)) for p in acted})
    assert [replay_starts.get(p) for p in acted] == [live_starts.get(p) for p in acted]
    # each plan starts at the stamp of the epoch that made it, to the nanosecond (live
    # zero-based, replayed at the recording's absolute clock)
    for seq in (live, outs):
        made = [o for k, o in enumerate(seq) if o.plan is not None
                and (k == 0 or seq[k - 1].plan is not o.plan)]
        assert made and all(o.plan is not None and o.plan.t_start_ns == o.t_ns for o in made)
    T = run.T_world_common
    err: dict[str, list[float]] = {}
    err_live: dict[str, list[float]] = {}
    dz: list[float] = []
    for k, (o, lo) in enumerate(zip(outs, live, strict=False)):
        for r, pose in o.localization.poses.items():
            lp = lo.localization.poses.get(r)
            if lp is None:
                continue
            p = _world(T, pose.position_xyz)
            err.setdefault(r, []).append(float(np.linalg.norm(p - run.true_xyz[r][k])))
            err_live.setdefault(r, []).append(float(np.linalg.norm(
                _world(T, lp.position_xyz) - run.true_xyz[r][k])))
            if r.startswith("mav") and o.phase in (MissionPhase.FLY, MissionPhase.UGV_SCAN):
                dz.append(float(p[2] - run.true_xyz[r][k][2]))
    assert set(err) == {"ugv0", "mav0", "mav1"}
    for r in err:
        rmse = float(np.sqrt(np.mean(np.square(err[r]))))
        rmse_live = float(np.sqrt(np.mean(np.square(err_live[r]))))
        print(f"{r}: pose RMSE {rmse:.3f} m (live {rmse_live:.3f} m) over {len(err[r])} epochs")
        assert rmse < 0.3
        assert rmse <= 1.5 * rmse_live + 0.05
    # the MAVs' heights come through the tilted range finder: read as the base's height
    # without its mount, a 20 deg tilt and 3 cm offset would put them 0.06 h + 0.03 m high
    med_dz = float(np.median(np.abs(dz)))
    print(f"MAV height error (flight): median {med_dz:.3f} m over {len(dz)} samples")
    assert med_dz < 0.05


def test_mission_replay_clouds_against_truth(replayed: dict[str, Any]) -> None:
    from hw_recording import T0_NS

    from covis.reconstruction import transform_points
    from covis.sim.camera import pose_matrix

    run, res, epochs = replayed["run"], replayed["result"], replayed["epochs"]
    T = run.T_world_common
    # the UGV sweep: every recorded scan placed with the true pose of its epoch
    truth_ugv = np.concatenate([
        transform_points(pose_matrix(run.true_xyz[s.ugv][k], run.true_yaw[s.ugv][k]),
                         np.asarray(s.points_xyz))
        for k, e in enumerate(epochs) for s in e.localization.lidar])
    ugv = _median_nn_m(transform_points(T, res.ugv_cloud_world), truth_ugv)
    ugv_live = _median_nn_m(transform_points(T, run.result.ugv_cloud_world), truth_ugv)
    print(f"UGV sweep cloud: median distance to truth {ugv:.3f} m (live {ugv_live:.3f} m)")
    assert ugv < 0.1 and ugv <= ugv_live + 0.03

    # the depth frames: camera poses against the simulator's true camera poses
    frames = res.frames
    assert len(frames) >= 10 and {f.mav for f in frames} == {"mav0", "mav1"}
    shared = replayed["team"].camera.T_body_cam()
    own = {m.id: np.asarray(m.T_body_cam) for m in replayed["team"].mavs}
    ang, ang_shared, pos, truth_depth = [], [], [], []
    for f in frames:
        k = int((f.t_s - T0_NS * 1e-9) / 0.1)       # received mid-epoch k
        T_true = run.T_world_cam_true[(f.mav, round(k * 0.1, 9))]
        T_est = T @ f.T_world_cam_est
        T_alt = T_est @ np.linalg.inv(own[f.mav]) @ shared     # the shared mount instead
        for Te, out in ((T_est, ang), (T_alt, ang_shared)):
            c = (np.trace(Te[:3, :3].T @ T_true[:3, :3]) - 1.0) / 2.0
            out.append(math.degrees(math.acos(float(np.clip(c, -1.0, 1.0)))))
        pos.append(float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])))
        truth_depth.append(transform_points(T_true, f.points_cam))
    print(f"depth camera poses: rotation error median {np.median(ang):.2f} deg with each "
          f"MAV's extrinsic, {np.median(ang_shared):.2f} deg with the shared mount; position "
          f"error median {np.median(pos):.3f} m")
    assert np.median(ang) < 3.0 and np.median(ang_shared) > 12.0
    assert np.median(pos) < 0.25
    merged = _median_nn_m(transform_points(T, res.merged_cloud), np.concatenate(truth_depth))
    merged_live = _median_nn_m(transform_points(T, run.result.merged_cloud),
                               np.concatenate(truth_depth))
    print(f"merged cloud: median distance to truth {merged:.3f} m (live {merged_live:.3f} m)")
    assert len(res.merged_cloud) > 1000
    assert merged < 0.15 and merged <= merged_live + 0.03


def test_recorded_heights_through_the_relay_match_the_simulated_ones(
        replayed: dict[str, Any]) -> None:
    """The relay's base height from the tilted range finder's raw reading: what the
    simulator measured (float32 on the wire), while the raw reading is not."""
    from covis.io.bag import BagReader

    epochs = replayed["epochs"]
    with BagReader(replayed["bag"]) as reader:
        got = {t: [float(m.msg.range) for m in reader.messages({t})]
               for t in ("/mav0/rangefinder", "/mav0/rangefinder/range")}
    want = np.array([e.localization.rangefinder_m.get("mav0") for e in epochs], dtype=float)
    relayed, raw = np.array(got["/mav0/rangefinder"]), np.array(got["/mav0/rangefinder/range"])
    ok = np.isfinite(want)
    np.testing.assert_allclose(relayed[ok], want[ok], atol=1e-5)
    flying = ok & (want > 0.5)
    assert np.all(raw[flying] - want[flying] > 0.05)                # the mount matters


def test_cli_mission_replays_a_slice_and_writes_its_outputs(replayed: dict[str, Any]) -> None:
    import json

    from typer.testing import CliRunner

    from covis.cli import app

    hwcfg = replayed["work"] / "team.yaml"
    hwcfg.write_text(yaml.safe_dump(replayed["hw"].model_dump(mode="json"), sort_keys=False))
    out = replayed["work"] / "cli"
    args = ["driver", "mission", str(replayed["bag"]), "--config", str(hwcfg),
            "--localize-config", str(replayed["localize_config"]), "--origin", "ugv0",
            "--axis", "uwb0", "--launch", "mav0=ugv0", "--launch", "mav1=ugv0",
            "--max-duration-s", "3", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["phase"] == "take_off"         # the MAVs take off 1 s after LOCALIZE
    assert summary["phase_starts_s"]["localize"] < 0.5
    assert 28 <= summary["epochs"] <= 31 and summary["merged_points"] == 0
    assert json.loads(result.stdout)["phase"] == "take_off"
    bad = CliRunner().invoke(app, [*args[:-2], "--launch", "mav0", "--out", str(out)])
    assert bad.exit_code == 2
    assert [x for x in bad.output.splitlines() if x.strip()] == [
        "covis: error: --launch 'mav0': expected MAV=UGV"]
