"""Load on the DDS bus: 5, 20 and 50 robots ranging at 10 Hz, one team consuming.

Protocol: N static robots at seeded random positions in a 30 x 30 m square; robot i
initiates UWB two-way ranging with robots i+1..i+4 (mod N: a rigid 4-ring graph, 4N
ranges per epoch, the load of a TDMA schedule with 8 neighbours per tag) and publishes
each result (sigma 0.1 m) on ``/uwb/tof/n_{a}/n_{b}/distance`` at 10 Hz, best effort
(the sensor QoS), ``PHASE_S`` (50 ms) into each 0.1 s of the wall clock.  The robots run in ``min(N, 5)`` publisher processes
(``N / P`` robots each); the team runs in this process: :class:`covis.runtime.source.BusSource`
epochs (0.1 s, skipping to the newest when behind) handed to a localizer on a
:class:`covis.runtime.worker.NewestStepper` (which fuses what piles up while it steps),
on a worker thread or in a child process (``/process``: ``ChildStep``, its own
interpreter lock); each estimate is published on ``/tf``.  Localizers (``_make_localizer``):
the range tracker with three surveyed anchors, default motion model (``tracker``), the
same with the big team's configuration (``scaled``: :data:`SCALED_LOCAL_ABOVE`,
:func:`scaled_fuse_epochs`, :func:`scaled_max_epochs` and :func:`scaled_prepare`, see
``docs/runtime.md``) or the parked-team one (``static``);
the gauge-free ``collab`` on request
(``COVIS_BENCH_RUNTIME_LOC``).  Before each row, in this process (and in the child), the
localizer is warmed up on 2 s of synthetic data (its first localized step imports and
loads compiled kernels: about 6 s).
Loopback-only network, a fresh domain/partition per run, ``DURATION_S`` of steady
publishing after every writer matched.

Reported per N: messages sent and received per second, loss (1 - received / sent, where
received = taken off the bus by the team's intake thread within the run; target < 0.1 %),
backlog (taken but not yet assembled into an epoch when the run ends: the team is behind), transport latency (stamp -> taken by the team) and end-to-end latency (stamp ->
the estimate that used the range is published), p50 / p99, also in epochs, and the time
from the end of a step's newest epoch to its estimate (``after_end``: grace, drain barrier,
queue, step, publish), the team's epoch rate (target:
keeps 10 Hz) and step time, CPU (% of one core) and peak RSS per robot (publisher
processes divided by their robots) and of the team.  No ROS 2 installation exists here to
compare against; the baseline is the same team's own work on the same kind of messages
in-process (decode, epoch assembly, localizer step, estimate encoding; no DDS) for
``DURATION_S`` of data, measured in the same run (``_in_process_baseline``: CPU per
second of data, by part): ``bus_over_inproc`` is the team's CPU per second of data over
the bus (every thread of its process: intake, DDS, localizer) divided by that.  ``team_cpu_pct`` is how much of one core the team process got: on a shared
machine it bounds the epoch rate (10 Hz needs 10 x the in-process CPU per epoch).  The
"min_delay_ms" column is the median per-robot clock offset estimate (same host clock, so
it is the minimum transport delay the offset estimator sees).
"""

from __future__ import annotations

import json
import os
import resource
import secrets
import subprocess
import sys
import time

import numpy as np

from benchmarks._common import BenchResult, machine_info

SIZES = (5, 20, 50)
DURATION_S = float(os.environ.get("COVIS_BENCH_RUNTIME_S", "10"))
NEIGHBOURS = 4
PHASE_S = float(os.environ.get("COVIS_BENCH_RUNTIME_PHASE_S", "0.05"))
"""The robots range at this offset into each 0.1 s of the wall clock (the team's epochs end
on that grid): a range waits this long less than an epoch for its epoch's end, the same in
every row (it used to depend on when the run started)."""


def _positions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 30.0, size=(n, 2))


def _ids(n: int) -> list[str]:
    return [f"r{k:02d}" for k in range(n)]


def _pairs(n: int) -> list[tuple[int, int]]:
    return [(i, (i + d) % n) for i in range(n) for d in range(1, min(NEIGHBOURS, n - 1) + 1)
            if (i + d) % n != i]


def publisher_main() -> None:
    """Subprocess: publish the ranges and odometry of robots argv[4:] of an N-robot team."""
    from covis.runtime import msgs
    from covis.runtime.bus import Bus, BusConfig
    from covis.runtime.convert import range_msg
    from covis.runtime.topics import range_topic

    domain, partition, n, duration = (int(sys.argv[1]), sys.argv[2], int(sys.argv[3]),
                                      float(sys.argv[4]))
    mine = [int(x) for x in sys.argv[5].split(",")]
    ids, pos = _ids(n), _positions(n)
    rng = np.random.default_rng(mine[0] + 1)
    with Bus(BusConfig(domain_id=domain, network="loopback", partition=partition)) as bus:
        rw = {(i, j): bus.writer(range_topic(ids[i], ids[j]), msgs.Range)
              for i, j in _pairs(n) if i in mine}
        deadline = time.monotonic() + 60.0
        while (any(w.matched() == 0 for w in rw.values())
               and time.monotonic() < deadline):
            time.sleep(0.05)
        print("ready", flush=True)
        sys.stdin.readline()                     # start together
        cpu0 = time.process_time()
        sent = 0
        # every 0.1 s at PHASE_S into the wall clock's 0.1 s grid (the team's epoch ends)
        next_ns = (time.time_ns() // 100_000_000 + 1) * 100_000_000 + round(PHASE_S * 1e9)
        t_end = next_ns + round(duration * 1e9)
        while next_ns < t_end:
            time.sleep(max(next_ns - time.time_ns(), 0) * 1e-9)
            now_ns = time.time_ns()
            for (i, j), w in rw.items():
                d = float(np.hypot(*(pos[i] - pos[j]))) + float(rng.normal(0.0, 0.1))
                w.write(range_msg(ids[i], ids[j], d, now_ns))
                sent += 1
            next_ns += 100_000_000
        cpu = time.process_time() - cpu0
        time.sleep(0.5)                          # let the last samples drain
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"sent": sent, "cpu_s": cpu, "rss_mb": rss_kb / 1024,
                      "robots": len(mine)}), flush=True)


ANCHORS = 3
"""Robots r00..r02 are surveyed anchors for the range tracker (the anchored deployment
of the TIERS recordings); the gauge-free localizer ignores the survey."""


SCALED_LOCAL_ABOVE = 16
"""``scaled``: the tracker's ``local_update_above_nodes`` (its default, 64, runs the dense
filter for a team of 50)."""


def scaled_fuse_epochs(n: int) -> int:
    """``scaled``: epochs per localizer step (``NewestStepper(fuse_epochs=...)``): 1, an
    estimate per epoch (the team's rate is 10 Hz; fusing two epochs per step halved it)."""
    return 1


def scaled_max_epochs(n: int) -> int | None:
    """``scaled``: at most this many epochs per step (``NewestStepper(max_epochs=...)``):
    None, every epoch fused (the step's work is bounded by :func:`scaled_prepare`)."""
    return None


def scaled_prepare(n: int):  # type: ignore[no-untyped-def]
    """``scaled``: what the localizer steps on, from the (fused) epoch: above 20 robots
    the newest range per pair only (``covis.runtime.worker.newest_per_pair``: after a
    stall the source and the stepper hand over every range since, and a step's cost
    grows with them: the next one then is further behind), else the epoch as it is."""
    from covis.runtime.worker import newest_per_pair

    return newest_per_pair if n > 20 else (lambda ep: ep)


def _localizers() -> tuple[str, ...]:
    """``KIND`` steps the localizer on a worker thread of the team process, ``KIND/process``
    in a child process of its own (``covis.runtime.worker.ChildStep``: its own interpreter
    lock)."""
    return tuple(os.environ.get("COVIS_BENCH_RUNTIME_LOC",
                                "tracker,scaled").split(","))


def _warm_step(kind: str, n: int):  # type: ignore[no-untyped-def]
    """Child-process factory: warm up (lazy imports, compiled kernels) on 2 s of synthetic
    data, then a fresh localizer's step."""
    _in_process_baseline(kind, n, 2.0)
    return _make_localizer(kind, n).step


def _tracker_overrides() -> dict[str, int]:
    """``COVIS_BENCH_RUNTIME_LOCAL_ABOVE=K``: the tracker's ``local_update_above_nodes``
    (default: the tracker's own, 64: the 50-robot team runs the dense filter)."""
    raw = os.environ.get("COVIS_BENCH_RUNTIME_LOCAL_ABOVE", "").strip()
    return {"local_update_above_nodes": int(raw)} if raw else {}


def _make_localizer(kind: str, n: int):  # type: ignore[no-untyped-def]
    """``tracker``: the range tracker (EKF over the ranges at their own stamps, cost per
    range, no realization from scratch) with three surveyed anchors, its default (adaptive)
    motion model; ``static``: the same with the parked-team motion model (this benchmark's
    robots do not move; a team that drives needs ``tracker``); ``collab``: the gauge-free
    ``CollaborativeLocalizer`` (its per-epoch realization)."""
    from covis.localization import CollaborativeLocalizer
    from covis.localization.tracker import TrackerConfig, TrackerNode
    from covis.localization.tracker_localizer import TrackerLocalizer

    ids, pos = _ids(n), _positions(n)
    if kind in ("tracker", "static", "scaled"):
        nodes = [TrackerNode(r, (float(pos[k, 0]), float(pos[k, 1]), 0.0))
                 if k < ANCHORS else TrackerNode(r) for k, r in enumerate(ids)]
        # static: a parked team's configuration (no velocity states, no motion detection)
        over: dict[str, int] = ({"local_update_above_nodes": SCALED_LOCAL_ABOVE}
                                if kind == "scaled" else {})
        over.update(_tracker_overrides())
        cfg = TrackerConfig(range_sigma_m=0.1, motion="static" if kind == "static" else
                            "adaptive", **over)
        return TrackerLocalizer(nodes, cfg)
    if kind == "collab":
        return CollaborativeLocalizer(ids, ids[0], ids[1])
    raise ValueError(f"COVIS_BENCH_RUNTIME_LOC: unknown localizer {kind!r}")


def _rmse_m(kind: str, positions_xy, n: int) -> float:  # type: ignore[no-untyped-def]
    """Estimate error against the true positions: directly in the anchors' frame
    (tracker), after the best rigid alignment, reflection allowed (gauge-free)."""
    ids, pos = _ids(n), _positions(n)
    have = [k for k, r in enumerate(ids) if r in positions_xy]
    if len(have) < n:
        return float("nan")
    est = np.array([positions_xy[ids[k]][:2] for k in have])
    true = pos[have]
    if kind not in ("tracker", "static", "scaled"):
        ec, tc = est - est.mean(0), true - true.mean(0)
        u, _, vt = np.linalg.svd(ec.T @ tc)
        est = ec @ (u @ vt) + true.mean(0)
    return float(np.sqrt(np.mean(np.sum((est - true) ** 2, axis=1))))


def _team_objects(kind: str, n: int, bus):  # type: ignore[no-untyped-def]
    from covis.runtime import msgs
    from covis.runtime.source import BusSource, SourceConfig, TeamLayout
    from covis.runtime.topics import TF

    ids = _ids(n)
    src = BusSource(bus, TeamLayout(dict.fromkeys(ids, "anchor")), SourceConfig(epoch_s=0.1))
    return src, _make_localizer(kind, n), bus.writer(TF, msgs.TFMessage)


def _estimate_msg(res):  # type: ignore[no-untyped-def]
    from covis.runtime import msgs

    return msgs.TFMessage(transforms=[
        msgs.TransformStamped(header=msgs.header(time.time_ns(), "common"), child_frame_id=r,
                              transform=msgs.Transform(translation=msgs.Vector3(
                                  x=float(p[0]), y=float(p[1]))))
        for r, p in res.positions_xy.items()])


def _thread_cpu_s(th) -> float:  # type: ignore[no-untyped-def]
    """CPU seconds of another thread of this process (Linux: its pthread CPU clock)."""
    try:
        return time.clock_gettime(time.pthread_getcpuclockid(th.ident))
    except (OSError, AttributeError, TypeError):
        return float("nan")


def _run_team(kind: str, n: int, src, loc_step, tf_w, duration: float,  # type: ignore[no-untyped-def]
              child=None) -> dict:
    """The bus loop assembles the epochs; the localizer steps on a worker thread (in the
    ``child`` process when given) on the newest (fused) epochs and publishes each
    estimate as it is done."""
    from covis.runtime.worker import NewestStepper, fuse_localization_epochs

    e2e: list[float] = []
    after_end: list[float] = []     # estimate published minus the end of its (newest) epoch
    steps: list[float] = []
    ranges_per_step: list[int] = []

    def step(ep):  # type: ignore[no-untyped-def]
        s0 = time.perf_counter()
        res = loc_step(ep)
        steps.append(time.perf_counter() - s0)
        return res

    def publish(ep, res) -> None:  # type: ignore[no-untyped-def]
        tf_w.write(_estimate_msg(res))
        t_pub = time.time_ns() * 1e-9
        e2e.extend(t_pub - m.t_s for m in ep.ranges)
        after_end.append(t_pub - ep.t_s)
        ranges_per_step.append(len(ep.ranges))

    scaled = kind == "scaled"
    prepare = scaled_prepare(n) if scaled else (lambda ep: ep)
    stepper = NewestStepper(step, lambda a, b: prepare(fuse_localization_epochs(a, b)),
                            publish, name="covis-localizer",
                            fuse_epochs=scaled_fuse_epochs(n) if scaled else 1,
                            max_epochs=scaled_max_epochs(n) if scaled else None)
    cpu0, t0 = time.process_time(), time.monotonic()
    main0, intake0 = time.thread_time(), _thread_cpu_s(src._thread)
    loc0 = _thread_cpu_s(stepper._thread) if child is None else child.cpu_s
    skipped0 = src.stats.skipped
    ends: list[int] = []
    while time.monotonic() < t0 + duration + 0.6:
        ep = src.next_epoch()
        stepper.submit(prepare(ep.localization))
        ends.append(ep.t_ns)
    main_cpu = time.thread_time() - main0
    stepper.idle(30.0)                       # the last submitted epoch is stepped too
    wall = time.monotonic() - t0
    loc_cpu = (_thread_cpu_s(stepper._thread) if child is None else child.cpu_s) - loc0
    stepper.close()
    if stepper.error is not None:
        raise stepper.error
    res = stepper.latest[1] if stepper.latest is not None else None
    st = src.stats
    gaps_ms = np.diff(ends) * 1e-6 if len(ends) > 1 else np.array([np.nan])
    # the team's CPU: this process, and the localizer's child when it has one
    cpu = time.process_time() - cpu0 + (loc_cpu if child is not None else 0.0)
    return {"cpu_s": cpu, "wall_s": wall, "epochs": len(ends),
            "skipped": st.skipped - skipped0, "steps": stepper.steps, "fused": stepper.fused,
            "stepper_dropped": stepper.dropped,
            "main_cpu_s": main_cpu, "localizer_cpu_s": loc_cpu,
            "intake_cpu_s": _thread_cpu_s(src._thread) - intake0,
            "received": src.taken,
            "assembled": sum(st.accepted.values()) + sum(st.dropped.values()),
            "e2e": e2e, "after_end": after_end, "step_s": steps, "ranges_per_step": ranges_per_step,
            "dropped": dict(st.dropped),
            "max_gap_ms": float(np.max(gaps_ms)),
            "state": res.state.value if res is not None else "",
            "rmse_m": _rmse_m(kind, res.positions_xy, n) if res is not None else float("nan"),
            "offsets_s": list(src.assembler.clock.offsets_s().values())}


def _in_process_baseline(kind: str, n: int, duration: float) -> dict:
    """The team's own work on the same kind of messages, no DDS: for ``duration`` seconds
    of data (0.1 s epochs; ``scaled``: one step per :func:`scaled_fuse_epochs` epochs,
    fused) the ranges' CDR bytes are made first (the robots' work, not timed), then timed
    by CPU: decoding them (the bus reader's range-field decoder) and assembling the epochs
    (``intake``), the localizer's steps, and encoding each estimate as the bus writer
    does (``tf``, the hand encoder; ``tf_generic``: cyclonedds' codec on the same
    messages, what the writer ran before, not part of the sum).  ``cpu_per_data_s``:
    the sum per second of data, what 10 Hz needs of one core."""
    from covis.runtime.cdr import decode_range_fields, encode_tf
    from covis.runtime.convert import range_msg
    from covis.runtime.source import EpochAssembler, SourceConfig, TeamLayout
    from covis.runtime.topics import range_topic
    from covis.runtime.worker import fuse_localization_epochs

    ids, pos = _ids(n), _positions(n)
    rng = np.random.default_rng(1)
    asm = EpochAssembler(TeamLayout(dict.fromkeys(ids, "anchor")), SourceConfig(epoch_s=0.1))
    loc = _make_localizer(kind, n)
    t0 = time.time_ns()
    epochs = max(round(duration / 0.1), 5)
    topics = {(i, j): range_topic(ids[i], ids[j]) for i, j in _pairs(n)}
    wire = [[(topics[i, j], range_msg(ids[i], ids[j], float(np.hypot(*(pos[i] - pos[j])))
                                      + float(rng.normal(0.0, 0.1)),
                                      t0 + k * 100_000_000).serialize())
             for i, j in _pairs(n)] for k in range(epochs)]
    per_step = scaled_fuse_epochs(n) if kind == "scaled" else 1
    prepare = scaled_prepare(n) if kind == "scaled" else (lambda ep: ep)
    res = pending = None
    intake = step = tf = tf_generic = 0.0
    clock = time.thread_time
    for k in range(epochs):
        t = t0 + k * 100_000_000
        c0 = clock()
        for topic, data in wire[k]:
            asm.add(topic, decode_range_fields(data), t + 10**6)
        ep = prepare(asm.flush(t + 100_000_000).localization)
        pending = ep if pending is None else prepare(fuse_localization_epochs(pending, ep))
        c1 = clock()
        intake += c1 - c0
        if (k + 1) % per_step == 0 or k == epochs - 1:
            res = loc.step(pending)
            pending = None
            c2 = clock()
            est = _estimate_msg(res)
            encode_tf(est)
            c3 = clock()
            est.serialize()
            step, tf, tf_generic = (step + c2 - c1, tf + c3 - c2,
                                    tf_generic + clock() - c3)
    data_s = epochs * 0.1
    cpu = intake + step + tf
    return {"cpu_per_data_s": cpu / data_s, "cpu_per_epoch_ms": 1e3 * cpu / epochs,
            "intake_per_data_s": intake / data_s, "step_per_data_s": step / data_s,
            "tf_per_data_s": tf / data_s, "tf_generic_per_data_s": tf_generic / data_s,
            "rmse_m": _rmse_m(kind, res.positions_xy, n) if res is not None else float("nan")}


def _one(kind: str, n: int) -> dict:
    from functools import partial

    from covis.runtime.bus import Bus, BusConfig
    from covis.runtime.worker import ChildStep

    kind, _, where = kind.partition("/")
    domain = 100 + secrets.randbelow(130)
    partition = "covis-bench-" + secrets.token_hex(4)
    n_proc = min(n, 5)
    groups = [list(range(n))[k::n_proc] for k in range(n_proc)]
    cmd = [sys.executable, "-c",
           "from benchmarks.bench_runtime import publisher_main; publisher_main()"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    # like for like: the same seconds of data, every 0.1 s epoch, no bus; run first, in
    # this process, so the localizer's lazy imports and compiled-kernel loads (about 6 s on
    # its first LOCALIZED step) are paid before the bus run, as a team node pays them once
    # at start-up (the warm-up), not in the middle of its first epochs
    _in_process_baseline(kind, n, 2.0)                 # the warm-up
    base = _in_process_baseline(kind, n, DURATION_S)
    load = os.getloadavg()[0]
    with Bus(BusConfig(domain_id=domain, network="loopback", partition=partition)) as bus:
        src, loc, tf_w = _team_objects(kind, n, bus)  # readers exist before publishers start
        child = (ChildStep(partial(_warm_step, kind, n), name="covis-bench-localizer")
                 if where == "process" else None)
        procs = [subprocess.Popen([*cmd, str(domain), partition, str(n), str(DURATION_S),
                                   ",".join(map(str, g))], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True, env=env, cwd=root)
                 for g in groups]
        try:
            for p in procs:
                assert p.stdout is not None and p.stdout.readline().strip() == "ready"
            for p in procs:
                assert p.stdin is not None
                p.stdin.write("go\n")
                p.stdin.flush()
            stats = _run_team(kind, n, src, loc.step if child is None else child, tf_w,
                              DURATION_S, child)
            outs = [json.loads(p.stdout.readline()) for p in procs if p.stdout is not None]
            for p in procs:
                p.wait(timeout=30)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
            if child is not None:
                child.close()
    sent = sum(o["sent"] for o in outs)
    e2e = np.array(stats["e2e"]) * 1e3
    steps = np.array(stats["step_s"]) * 1e3
    wall = stats["wall_s"]
    slots = stats["epochs"] + stats["skipped"]
    return {
        "localizer": kind + ("/process" if where else ""),
        "robots": n,
        "processes": n_proc,
        "load_1min": load,
        "sent_per_s": sent / DURATION_S,
        "received_per_s": stats["received"] / DURATION_S,
        "loss_pct": 100.0 * (1.0 - stats["received"] / sent) if sent else float("nan"),
        "backlog_pct": 100.0 * (1.0 - stats["assembled"] / stats["received"])
        if stats["received"] else float("nan"),
        "e2e_p50_ms": float(np.percentile(e2e, 50)) if len(e2e) else float("nan"),
        "e2e_p99_ms": float(np.percentile(e2e, 99)) if len(e2e) else float("nan"),
        # in epochs (0.1 s): a range waits for its epoch's end (0-1 epoch, by when in the
        # epoch it was sent), then the grace, the drain, the step and the publish
        "e2e_p50_epochs": float(np.percentile(e2e, 50)) / 100.0 if len(e2e) else float("nan"),
        "e2e_p99_epochs": float(np.percentile(e2e, 99)) / 100.0 if len(e2e) else float("nan"),
        "after_end_p50_ms": _pct_ms(stats["after_end"], 50),
        "after_end_p99_ms": _pct_ms(stats["after_end"], 99),
        "min_delay_ms": 1e3 * float(np.median(stats["offsets_s"])),
        "epoch_clock_hz": slots / wall,
        "estimates_hz": stats["steps"] / wall,
        "skipped_pct": 100.0 * stats["skipped"] / slots if slots else float("nan"),
        "fused_pct": 100.0 * stats["fused"] / max(stats["epochs"], 1),
        "stale_dropped_pct": 100.0 * stats["stepper_dropped"] / max(stats["epochs"], 1),
        "epochs_per_step": float(np.mean(stats["ranges_per_step"])) / len(_pairs(n))
        if stats["ranges_per_step"] else float("nan"),
        "max_gap_ms": stats["max_gap_ms"],
        "team_step_p50_ms": float(np.percentile(steps, 50)),
        "team_step_p99_ms": float(np.percentile(steps, 99)),
        "team_cpu_pct": 100.0 * stats["cpu_s"] / wall,
        "localizer_cpu_pct": 100.0 * stats["localizer_cpu_s"] / wall,
        "loop_cpu_pct": 100.0 * stats["main_cpu_s"] / wall,
        "intake_us_per_msg": 1e6 * stats["intake_cpu_s"] / max(stats["received"], 1),
        "team_cpu_per_data_s": stats["cpu_s"] / DURATION_S,
        # per 0.1 s epoch of data: what the team spent (every thread; the load slows it
        # down, it does not take it away), the intake's and the localizer's (per step)
        "team_cpu_ms_per_epoch": 1e3 * stats["cpu_s"] / (DURATION_S / 0.1),
        "intake_cpu_ms_per_epoch": 1e3 * stats["intake_cpu_s"] / (DURATION_S / 0.1),
        "localizer_cpu_ms_per_step": 1e3 * stats["localizer_cpu_s"] / max(stats["steps"], 1),
        "inproc_cpu_per_data_s": base["cpu_per_data_s"],
        "inproc_cpu_ms_per_epoch": base["cpu_per_epoch_ms"],
        "inproc_intake_per_data_s": base["intake_per_data_s"],
        "inproc_step_per_data_s": base["step_per_data_s"],
        "inproc_tf_per_data_s": base["tf_per_data_s"],
        "inproc_tf_generic_per_data_s": base["tf_generic_per_data_s"],
        "bus_over_inproc": (stats["cpu_s"] / DURATION_S) / base["cpu_per_data_s"],
        "state": stats["state"],
        "rmse_m": stats["rmse_m"],
        "inproc_rmse_m": base["rmse_m"],
        "cpu_pct_per_robot": 100.0 * sum(o["cpu_s"] for o in outs) / DURATION_S / n,
        "rss_mb_per_robot": sum(o["rss_mb"] for o in outs) / n,
        "team_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "dropped": stats["dropped"],
    }


def _pct_ms(seconds: list[float], q: float) -> float:
    return 1e3 * float(np.percentile(seconds, q)) if seconds else float("nan")


def _sizes() -> tuple[int, ...]:
    return tuple(int(x) for x in os.environ.get("COVIS_BENCH_RUNTIME_N", "5,20,50").split(","))


def run() -> BenchResult:
    load_before = os.getloadavg()
    rows = [_one(kind, n) for n in _sizes() for kind in _localizers()]   # interleaved
    cols = ["localizer", "robots", "processes", "load_1min", "sent_per_s", "received_per_s",
            "loss_pct", "backlog_pct", "e2e_p50_ms", "e2e_p99_ms", "e2e_p50_epochs",
            "e2e_p99_epochs", "after_end_p50_ms", "after_end_p99_ms", "min_delay_ms",
            "epoch_clock_hz", "estimates_hz", "skipped_pct", "fused_pct", "stale_dropped_pct",
            "epochs_per_step",
            "max_gap_ms", "team_step_p50_ms", "team_step_p99_ms", "team_cpu_pct",
            "localizer_cpu_pct", "loop_cpu_pct",
            "intake_us_per_msg", "team_cpu_per_data_s", "team_cpu_ms_per_epoch",
            "intake_cpu_ms_per_epoch", "localizer_cpu_ms_per_step", "inproc_cpu_per_data_s",
            "inproc_cpu_ms_per_epoch", "inproc_intake_per_data_s", "inproc_step_per_data_s",
            "inproc_tf_per_data_s", "inproc_tf_generic_per_data_s", "bus_over_inproc", "state", "rmse_m", "inproc_rmse_m",
            "cpu_pct_per_robot", "rss_mb_per_robot", "team_rss_mb"]
    return BenchResult(
        name="runtime",
        columns=cols,
        rows=rows,
        summary={"targets": {"loss_pct": "< 0.1", "epoch_clock_hz": "10",
                             "e2e_p99_ms": "< one epoch + one step"},
                 "loss_ok": all(r["loss_pct"] < 0.1 for r in rows),
                 "load_avg_before": load_before, "load_avg_after": os.getloadavg(),
                 "duration_s": DURATION_S, **machine_info()},
        protocol=__doc__ or "",
    )
