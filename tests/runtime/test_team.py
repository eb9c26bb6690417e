"""A simulated team as separate processes (`covis team up`): the same run as in process,
faults, standby, Ctrl-C.

Independent truth for the run: the in-process simulator (``run_mission``, what ``covis
demo --quick`` runs) on the same scenario and seed, up to the UGV scan (take-off,
orientation, the calibration legs of every robot: the closed loop on the estimated
poses).  The latencies (lost within 1 s, takeover within 2 s are the targets) are printed
(run with ``-s``), not asserted tightly: the machine running the tests is shared."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.convert import health_fields
from covis.runtime.qos import QosProfile
from covis.runtime.topics import HEALTH

COVIS = (sys.executable, "-c", "from covis.cli import main; main()")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


class HealthLog:
    """Every /team/health message (receive time, team key/values, robot states)."""

    def __init__(self, bus: Bus) -> None:
        self.reader = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE)
        self.rows: list[tuple[int, dict[str, str], dict[str, tuple[int, str]]]] = []

    def pump(self) -> None:
        for rec in self.reader.take():
            team, robots = health_fields(rec.msg)
            team["t_ns"] = str(msgs.ns_from_time(rec.msg.header.stamp))
            self.rows.append((rec.recv_ns, team, robots))

    def wait_for(self, pred, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        start = len(self.rows)
        while time.monotonic() < deadline:
            self.pump()
            for row in self.rows[start:]:
                if pred(row):
                    return row
            start = len(self.rows)
            time.sleep(0.02)
        return None


def _in_process_until(phase: str):
    """The in-process run of ``covis demo --quick`` (default scenario, seed 0), stopped
    when the mission enters ``phase``."""
    from covis.mission import MissionPhase
    from covis.mission.planner import DmtspnPlanner
    from covis.sim.demo_config import QUICK_DRIVER, demo_config
    from covis.sim.mission_driver import run_mission
    from covis.sim.scenario import scenario_by_name

    cfg = demo_config(scenario_by_name("default", 0), seed=0, driver=QUICK_DRIVER.model_copy(
        update={"stop_at_phase": MissionPhase(phase)}))
    planner = DmtspnPlanner(attempts=cfg.planner.attempts, max_drops=cfg.planner.max_drops,
                            options=cfg.planner.options)
    return run_mission(cfg.scenario, rng=np.random.default_rng(cfg.seed),
                       mission_config=cfg.mission, driver=cfg.driver, planner=planner,
                       localizer_config=cfg.localizer)


def _check_same_run(recording, last_ns: int, phase: str, sim) -> None:
    """Every epoch up to ``last_ns`` of the bus run equals the in-process run ``sim``
    (up to ``phase``) within the noise: same phases; estimates and true poses within 2 cm
    (float32 ranges, range finder and points on the wire are the only difference)."""
    from covis.runtime.recording import read_team_recording

    rec = read_team_recording(recording, ["mav0", "mav1"])
    t_ns = np.round(sim.t_s * 1e9).astype(np.int64)
    both = [i for i, t in enumerate(t_ns) if t <= last_ns and int(t) in rec.phases]
    assert len(both) >= 0.9 * min(len(t_ns), last_ns // 100_000_000), (len(both), len(t_ns))
    assert [rec.phases[int(t_ns[i])] for i in both] == [sim.phases[i] for i in both]
    assert sim.phases[-1] == phase and "calibrate" in {sim.phases[i] for i in both}
    worst_est = worst_true = 0.0
    for rid in ("ugv0", "mav0", "mav1"):
        est = rec.series(rec.est_xyz, rid, t_ns[both])
        d_est = np.linalg.norm(est - sim.est_xyz[rid][both], axis=1)
        # an estimate exists in both runs at the same epochs
        assert np.array_equal(np.isnan(d_est), np.isnan(sim.est_xyz[rid][both, 0]))
        worst_est = max(worst_est, float(np.nanmax(d_est, initial=0.0)))
        true = rec.series(rec.true_xyz, rid, t_ns[both])
        worst_true = max(worst_true,
                         float(np.max(np.linalg.norm(true - sim.true_xyz[rid][both], axis=1))))
    # the robots really moved in these epochs (take-off, calibration legs)
    moved = max(float(np.ptp(sim.true_xyz[r][both], axis=0).max()) for r in ("mav0", "ugv0"))
    print(f"bus vs in process over {len(both)} epochs: estimates within {worst_est * 1e3:.3f} "
          f"mm, true poses within {worst_true * 1e3:.3f} mm (robots moved {moved:.2f} m)")
    assert moved > 0.5
    assert worst_est <= 0.02 and worst_true <= 0.02, (worst_est, worst_true)


def _check_one_answer_per_epoch(recording) -> None:
    """Over the whole run (faults, takeovers, hand-back included) every epoch has one
    estimate per robot on ``/tf``: an instance taking over does not answer an epoch
    another instance already answered."""
    from collections import Counter

    from covis.io.bag import iter_messages

    n: Counter[tuple[str, int]] = Counter()
    for m in iter_messages(recording, ["/tf"]):      # only /tf is read and decoded
        if m.topic == "/tf" and m.msg is not None:
            for tf in m.msg.transforms:
                n[(tf.child_frame_id, msgs.ns_from_time(tf.header.stamp))] += 1
    assert n and max(n.values()) == 1, [k for k, v in n.items() if v > 1][:5]


def _check_standby_agrees(trace_dir) -> None:
    """The hot standby's own run is the primary's (the issue: it "holds the same state"):
    over every epoch both instances stepped (up to the team kill, the MAV's kill and
    restart included) the same inputs (digest of every message of the epoch), the same
    phase and the same estimates (target: within 2 cm; measured: equal).  Both write
    their trace (``--trace-dir``) whether active or standing by."""
    import json

    def load(name: str) -> dict[int, dict]:
        with open(trace_dir / f"{name}.jsonl", encoding="utf-8") as fh:
            return {j["t_ns"]: j for j in map(json.loads, fh)}

    team, standby = load("team"), load("standby")
    common = sorted(set(team) & set(standby))
    # the standby may lag the primary at the kill: at least what it stepped by then
    assert len(common) >= 0.5 * len(team), (len(common), len(team))
    assert [standby[t]["inputs"] for t in common] == [team[t]["inputs"] for t in common]
    assert [standby[t]["phase"] for t in common] == [team[t]["phase"] for t in common]
    worst = 0.0
    for t in common:
        assert team[t]["est"].keys() == standby[t]["est"].keys(), t
        for r, p in team[t]["est"].items():
            worst = max(worst, float(np.linalg.norm(np.subtract(p, standby[t]["est"][r]))))
    print(f"standby vs primary over {len(common)} epochs (of the primary's {len(team)}): "
          f"same inputs and phases, estimates within {worst * 1e3:.3f} mm")
    assert worst <= 0.02, worst


def _traced_after(path, installed_s: float, n: int, timeout_s: float) -> bool:
    """Wait until the trace at ``path`` holds ``n`` epochs after ``installed_s``."""
    import json

    after = round(installed_s * 1e9) - 1_000_000
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with open(path, encoding="utf-8") as fh:
            lines = [ln for ln in fh if ln.endswith("\n")]
        if sum(json.loads(ln)["t_ns"] > after for ln in lines) >= n:
            return True
        time.sleep(0.05)
    return False


def _check_handed_over(trace_dir, installed_s: float) -> None:
    """The restarted primary, after installing the standby's mission state, runs the
    standby's mission: over every epoch from the one it installed it at that both stepped
    (until the standby's kill) the same phase and estimates (target: within 2 cm)."""
    import json

    def load(name: str) -> dict[int, dict]:
        with open(trace_dir / f"{name}.jsonl", encoding="utf-8") as fh:
            return {j["t_ns"]: j for j in map(json.loads, fh)}

    standby, restarted = load("standby"), load("restarted")
    after = round(installed_s * 1e9) - 1_000_000          # the log prints milliseconds
    common = sorted(t for t in set(standby) & set(restarted) if t > after)
    assert len(common) >= 3, (len(common), installed_s)
    assert [restarted[t]["phase"] for t in common] == [standby[t]["phase"] for t in common]
    worst = 0.0
    for t in common:
        assert restarted[t]["est"].keys() == standby[t]["est"].keys(), t
        for r, p in standby[t]["est"].items():
            worst = max(worst, float(np.linalg.norm(np.subtract(p, restarted[t]["est"][r]))))
    print(f"restarted primary after the hand-over (installed at {installed_s:.3f} s) vs the "
          f"standby over {len(common)} epochs: same phases, estimates within "
          f"{worst * 1e3:.3f} mm")
    assert worst <= 0.02, worst


def _check_report_from_recording(recording, last_ns: int, out_dir) -> None:
    """The demo's outputs rebuilt from the recording alone: the replayed mission is the
    recorded one (its estimates are the ones the team published on /tf, epoch for epoch),
    the truth it is scored on is the recorded /sim/truth, and the report is written."""
    import json

    from covis.evaluation.demo import compute_metrics
    from covis.report.outputs import write_outputs
    from covis.runs.team_report import replay_team_recording
    from covis.runtime.recording import read_team_recording
    from covis.sim.scenario import scenario_by_name

    rep = replay_team_recording(recording, scenario_by_name("default", 0), 0, until_ns=last_ns)
    rec = read_team_recording(recording, ["mav0", "mav1"])
    t_ns = [t for t in rec.epochs_ns if t <= last_ns]
    assert rep.epochs == len(t_ns) and rep.max_tf_diff_m == 0.0, rep.max_tf_diff_m
    assert list(rep.run.phases) == [rec.phases[t] for t in t_ns]
    for rid in ("ugv0", "mav0", "mav1"):
        np.testing.assert_array_equal(rep.run.true_xyz[rid], rec.series(rec.true_xyz, rid, t_ns))
        np.testing.assert_array_equal(rep.run.est_xyz[rid], rec.series(rec.est_xyz, rid, t_ns))
    metrics = compute_metrics(rep.run)
    files = write_outputs(rep.run, metrics, out_dir, resolved=rep.config.resolved(), log=rep.log,
                          localizer=rep.config.localizer)
    assert {"metrics.json", "report.html", "mission.mcap", "positions.csv"} <= set(files)
    written = json.loads((out_dir / "metrics.json").read_text())
    assert written["localization"]["epochs"] > 0


@pytest.mark.slow
def test_team_up_same_run_faults_standby_takeover_and_ctrl_c(bus_config, tmp_path) -> None:
    args = ["--domain-id", str(bus_config.domain_id), "--network", "loopback",
            "--partition", str(bus_config.partition)]
    recording = tmp_path / "team.mcap"
    compare_until = "ugv_scan"
    # the in-process run first: it also compiles the graph's numba kernels into their
    # cache (in a fresh checkout every team process compiled them at once otherwise: the
    # team's first health came after more than 180 s at load 15)
    sim = _in_process_until(compare_until)
    up = subprocess.Popen([*COVIS, "team", "up", "--scenario", "default", "--standby",
                           "--record", str(recording), "--trace-dir", str(tmp_path / "trace"),
                           *args],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(up.stderr.readline, "")),
                     daemon=True).start()
    pids: dict[str, int] = {}
    revived = restarted = None
    back_lines: list[str] = []      # the restarted team process's stderr

    def stuck() -> str:
        """Every thread's stack of each node still alive (``covis node`` prints them on
        SIGUSR1 to its stderr), then the team's and the restarted node's last lines: a
        wait that timed out shows where each process is."""
        extra = [p.pid for p in (restarted, revived) if p is not None]
        for pid in [pid for name, pid in pids.items() if name != "record"] + extra:
            if _alive(pid):
                os.kill(pid, signal.SIGUSR1)
        time.sleep(3.0)
        return ("covis team up:\n" + "".join(lines[-400:]) + "\nrestarted team node:\n"
                + "".join(back_lines[-200:]))

    try:
        with Bus(bus_config) as bus:
            health = HealthLog(bus)
            # generous: 8 Python processes start on a shared 2-core machine (a bound that
            # only catches a team that never comes up)
            first = health.wait_for(lambda r: r[1].get("instance") == "team", 180.0)
            assert first is not None, stuck()
            head = next(x for x in lines if x.startswith("covis team up:"))
            pids = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", head)}
            assert set(pids) == {"record", "clock", "team", "standby", "ugv0", "mav0", "mav1",
                                 "uwb0", "uwb1"}
            # every robot OK while all run
            ok = health.wait_for(lambda r: all(v[1] == "OK" for v in r[2].values()), 20.0)
            assert ok is not None, stuck()
            # 0. the run as in process up to the UGV scan (lock-step: however slow)
            scan = health.wait_for(lambda r: r[1].get("phase") == compare_until, 600.0)
            assert scan is not None, stuck()
            last_ns = max(int(r[1]["t_ns"]) for r in health.rows if "t_ns" in r[1])

            # 1. the team process killed: the standby publishes within 2 s
            t_kill = time.time_ns()
            os.kill(pids["team"], signal.SIGKILL)
            took = health.wait_for(lambda r: r[1].get("instance") == "standby", 10.0)
            assert took is not None, stuck()
            print(f"standby published {(took[0] - t_kill) * 1e-9:.3f} s after the team kill")
            assert (took[0] - t_kill) * 1e-9 < 6.0, (took[0] - t_kill) * 1e-9

            # 2. hand-back: the team process restarted stands by (the standby stays active)
            #    and installs the standby's mission state.  Before any MAV fault: the
            #    standby's plan must not depend on where a revived MAV is when the UGV scan
            #    ends (a revived MAV starts over at its start pose with a fresh VIO frame;
            #    a plan from its estimate then can fail, and a failed mission is not
            #    handed over)
            t_back = time.time_ns()
            restarted = subprocess.Popen([*COVIS, "node", "--role", "team", "--sim", "default",
                                          "--clock", "sim", "--trace",
                                          str(tmp_path / "trace" / "restarted.jsonl"), *args],
                                         stderr=subprocess.PIPE, text=True)
            threading.Thread(target=lambda: back_lines.extend(
                iter(restarted.stderr.readline, "")), daemon=True).start()
            deadline = time.monotonic() + 180.0
            while (not any("standing by" in x for x in back_lines)
                   and time.monotonic() < deadline and restarted.poll() is None):
                time.sleep(0.05)
            assert any("standing by" in x for x in back_lines), stuck()
            # the hand-over: it asks for the standby's mission state and installs it; the
            # standby answers after its current step (the UGV survey's blind spots or the
            # planner: minutes under load), so the bound only catches a hand-over that hangs
            deadline = time.monotonic() + 600.0
            while (not any("installed the team's mission state" in x for x in back_lines)
                   and time.monotonic() < deadline and restarted.poll() is None):
                time.sleep(0.05)
            installed = [x for x in back_lines if "installed the team's mission state" in x]
            assert installed, stuck()
            print("restarted primary:", "".join(x for x in back_lines if "covis node" in x))
            # the epoch it stepped first with the installed mission
            installed_s = float(installed[0].split(" at epoch ")[1].split(" s")[0])
            # the check of the hand-over compares at least 3 epochs the restarted primary
            # stepped with the installed mission: let them happen before the faults below
            # (with mav0 dead the clock waits for it, so few epochs pass until the standby
            # is killed: once only 1 did)
            assert _traced_after(tmp_path / "trace" / "restarted.jsonl", installed_s, 3,
                                 120.0), stuck()

            # 3. a MAV process killed: marked lost within 1 s, the team keeps publishing
            t_kill = time.time_ns()
            os.kill(pids["mav0"], signal.SIGKILL)
            lost = health.wait_for(lambda r: r[2].get("mav0", (0, ""))[1] == "LOST", 10.0)
            assert lost is not None, stuck()
            # the 1 s target is measured and reported, not asserted (no timing assertions on
            # a shared machine); this bound only catches a detector that is stuck
            print(f"mav0 marked lost {(lost[0] - t_kill) * 1e-9:.3f} s after the kill")
            assert (lost[0] - t_kill) * 1e-9 < 5.0, (lost[0] - t_kill) * 1e-9
            # on a starved machine other robots may flap to LOST for an epoch: the record
            # must settle on exactly mav0 lost, the others OK
            only = health.wait_for(lambda r: r[1]["lost"] == "mav0", 10.0)
            assert only is not None, stuck()
            assert all(v[1] == "OK" for k, v in only[2].items() if k != "mav0")
            health.pump()
            assert not [r for r in health.rows
                        if r[0] > t_back and r[1].get("instance") == "team"]
            # ... and recovers when it comes back: the MAV restarts now and, while it
            # starts, the standby is killed (two faults overlap: the team keeps stepping in
            # lock-step all that while, so every second of wall time costs CPU)
            revived = subprocess.Popen([*COVIS, "node", "--role", "mav", "--id", "mav0",
                                        "--sim", "default", "--clock", "sim", *args])
            t_kill = time.time_ns()
            os.kill(pids["standby"], signal.SIGKILL)
            # warmed up and a hot standby by now: 1.01-1.03 s measured at load 16-22 (a cold
            # one took 7-13 s); the bound only catches a node that never takes over
            again = health.wait_for(lambda r: r[1].get("instance") == "team", 180.0)
            assert again is not None, stuck()
            print(f"restarted team took over {(again[0] - t_kill) * 1e-9:.3f} s after the "
                  "standby kill")
            # the revived MAV is back OK (in the restarted team's health record)
            back = health.wait_for(lambda r: r[1].get("instance") == "team"
                                   and r[2].get("mav0", (0, ""))[1] == "OK", 120.0)
            assert back is not None, stuck()

        # 4. Ctrl-C: exit 130, every child gone
        up.send_signal(signal.SIGINT)
        up.wait(timeout=60)
        assert up.returncode == 130
        assert not [name for name, pid in pids.items() if _alive(pid)]
        _check_same_run(recording, last_ns, compare_until, sim)
        _check_one_answer_per_epoch(recording)
        _check_standby_agrees(tmp_path / "trace")
        _check_handed_over(tmp_path / "trace", installed_s)
        _check_report_from_recording(recording, last_ns, tmp_path / "report")
    finally:
        for extra in (revived, restarted):
            if extra is not None and extra.poll() is None:
                extra.kill()
                extra.wait()
        if up.poll() is None:            # team up stops its own children on Ctrl-C
            up.send_signal(signal.SIGINT)
            try:
                up.wait(timeout=30)
            except subprocess.TimeoutExpired:
                up.kill()
                up.wait()
        head = next((x for x in lines if x.startswith("covis team up:")), "")
        pids.update({k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", head)})
        for pid in pids.values():
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
