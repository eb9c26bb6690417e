"""DTSPN on the 600 shared Behdani instances against the best known tour lengths.

Protocol: every instance of ``dtspn-behdani/instances`` (n = 6..30 regions, delta in
{0.25, 0.5, 1.0}, uniform (V=1) or variable (V=0) radii), rho = delta as in
``summary.csv``; ``solve_dtspn`` with a 1 s time limit and seed 0, one process, one
core, instances run one after the other. The limit is CPU time of the process
(``time.process_time``, what a quiet core would give in 1 s of wall-clock; on a loaded
machine wall-clock seconds are worth less) unless ``COVIS_BENCH_DTSPN_CLOCK=wall``;
both the CPU and the wall-clock time of every instance are reported, with the load
average. The gap is ``length / UB - 1`` with UB the
best known length of the branch-and-bound reference (one hour per instance); a
negative gap means a shorter tour than the reference. Every tour is checked: each
region exactly once, every point in its disk, the length equal to the sum of the
shortest Dubins legs. ``COVIS_BENCH_QUICK=1`` runs a stratified subset (instance
number 1 of each n / delta / V stratum: 60 instances).

The instances are split once into a tuning half and a held-out half
(``benchmarks/dtspn_split.json``: 5 of the 10 instances of every stratum, seeded);
search settings (``DtspnSettings``) are chosen on the tuning half only and the summary
reports both halves and all 600. ``COVIS_BENCH_DTSPN_HALF=tune|held_out`` runs one half;
``COVIS_BENCH_DTSPN_NUMBERS=1,2`` only those instance numbers (of 1..10 per stratum).

Every instance's record is appended to ``out/bench/NAME_progress.jsonl`` as soon as it
is solved; with ``COVIS_BENCH_DTSPN_RESUME=1`` the instances recorded there are not run
again and the summary covers them all (a long run survives an interruption).
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import OUT_DIR, SHARED_DATA, BenchResult
from covis.io.atomic import write_atomic
from covis.planning.dtspn import parse_disk_instance, solve_dtspn
from covis.planning.dubins import dubins_lengths

TIME_LIMIT_S = 1.0
SEED = 0


def _references(folder: Path) -> dict[tuple[int, int, int, int], dict[str, float]]:
    refs: dict[tuple[int, int, int, int], dict[str, float]] = {}
    with (folder / "summary.csv").open() as fh:
        for row in csv.DictReader(fh):
            v = 1 if row["Type"] == "Uniform" else 0
            key = (int(row["n"]), int(row["Number"]), round(float(row["delta"]) * 100), v)
            refs[key] = {"ub": float(row["UB"]), "lb": float(row["LB"]), "rho": float(row["rho"])}
    return refs


def _check(tour_len: float, order: list[int], q: np.ndarray, centers: np.ndarray,
           radii: np.ndarray, rho: float) -> None:
    if sorted(order) != list(range(centers.shape[0])):
        raise AssertionError("a region is missing or repeated")
    if np.any(np.hypot(*(q[:, :2] - centers[order]).T) > radii[order]):
        raise AssertionError("a visit point lies outside its disk")
    legs, _ = dubins_lengths(q, np.roll(q, -1, axis=0), rho)
    if abs(float(legs.sum()) - tour_len) > 1e-9 * max(1.0, tour_len):
        raise AssertionError("reported length differs from the sum of Dubins legs")


def run() -> BenchResult:
    folder = SHARED_DATA / "dtspn-behdani"
    refs = _references(folder)
    quick = os.environ.get("COVIS_BENCH_QUICK", "") not in ("", "0")
    # instance number first (all strata of number 1, then 2, ...): a partial run covers
    # every stratum alike
    files = sorted((folder / "instances").glob("dtspn-*.txt"),
                   key=lambda p: (p.stem.split("-")[2], p.stem))
    split = json.loads((Path(__file__).with_name("dtspn_split.json")).read_text())
    half_of = {n: "tune" for n in split["tune"]} | {n: "held_out" for n in split["held_out"]}
    only = os.environ.get("COVIS_BENCH_DTSPN_HALF", "")
    clock_name = os.environ.get("COVIS_BENCH_DTSPN_CLOCK", "cpu")
    clock = time.perf_counter if clock_name == "wall" else time.process_time
    load_before = os.getloadavg()
    # compile the Dubins kernels and the pass-through test (overlapping disks along a
    # line) before the first timed instance: a compile inside it would eat its budget
    warm = np.array([[0.0, 0.0], [3.0, 0.4], [6.0, -0.3], [9.0, 0.2], [12.0, 0.0], [6.0, 4.0]])
    solve_dtspn(warm, np.array([0.5, 0.8, 0.8, 0.6, 0.5, 0.5]), 1.0, time_limit_s=2.0,
                rng=np.random.default_rng(SEED), clock=time.process_time)
    # and a larger random one (every kernel of the local search, at the sizes it meets):
    # one full round whatever the compiling costs (a time limit alone ends the warm-up
    # inside the starts when the numba cache is empty, and the first timed instances
    # then compile the local search's kernels: 4-18 s of CPU each)
    warm_rng = np.random.default_rng(5)
    solve_dtspn(warm_rng.uniform(0.0, 20.0, size=(14, 2)), np.ones(14), 1.0, time_limit_s=600.0,
                max_rounds=1, rng=np.random.default_rng(SEED), clock=time.process_time)
    numbers = {int(v) for v in os.environ.get("COVIS_BENCH_DTSPN_NUMBERS", "").split(",") if v}
    if quick:
        numbers = {1}
    name = "dtspn_quick" if quick else "dtspn"
    progress = OUT_DIR / f"{name}_progress.jsonl"
    records: list[dict[str, Any]] = []
    if os.environ.get("COVIS_BENCH_DTSPN_RESUME", "") not in ("", "0") and progress.exists():
        records = [json.loads(line) for line in progress.read_text().splitlines() if line.strip()]
    elif progress.exists():
        progress.unlink()
    done = {r["instance"] for r in records}
    progress.parent.mkdir(parents=True, exist_ok=True)
    for path in files:
        if (only and half_of[path.stem] != only) or path.stem in done:
            continue
        _, n_s, num_s, delta_s, v_s = path.stem.split("-")
        key = (int(n_s), int(num_s), int(delta_s), int(v_s))
        if numbers and key[1] not in numbers:
            continue
        ref = refs[key]
        centers, radii = parse_disk_instance(path.read_text(), source=str(path))
        t0, c0 = time.perf_counter(), time.process_time()
        tour = solve_dtspn(centers, radii, ref["rho"], time_limit_s=TIME_LIMIT_S,
                           rng=np.random.default_rng(SEED), clock=clock)
        elapsed = time.perf_counter() - t0
        cpu = time.process_time() - c0
        _check(tour.length, tour.order, tour.configs, centers, radii, ref["rho"])
        records.append({"instance": path.stem, "half": half_of[path.stem], "n": key[0], "delta": key[2] / 100, "V": key[3],
                        "length": tour.length, "ub": ref["ub"], "lb": ref["lb"],
                        "gap_pct": 100.0 * (tour.length / ref["ub"] - 1.0), "time_s": elapsed,
                        "cpu_s": cpu, "load_1min": os.getloadavg()[0]})
        with progress.open("a") as fh:  # appended line by line: survives an interruption
            fh.write(json.dumps(records[-1]) + "\n")

    groups: dict[tuple[int, float, int], list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        groups[(r["n"], r["delta"], r["V"])].append(r)
    rows = []
    for (n, delta, v), rs in sorted(groups.items()):
        gaps = np.array([r["gap_pct"] for r in rs])
        times = np.array([r["time_s"] for r in rs])
        rows.append({"n": n, "delta": delta, "V": v, "count": len(rs),
                     "mean_gap_pct": float(gaps.mean()), "worst_gap_pct": float(gaps.max()),
                     "best_gap_pct": float(gaps.min()), "mean_time_s": float(times.mean()),
                     "max_time_s": float(times.max())})
    by_n = []
    for n in sorted({r["n"] for r in records}):
        gaps = np.array([r["gap_pct"] for r in records if r["n"] == n])
        by_n.append({"n": n, "mean_gap_pct": round(float(gaps.mean()), 3),
                     "worst_gap_pct": round(float(gaps.max()), 3)})
    by_delta = []
    for d in sorted({r["delta"] for r in records}):
        gaps = np.array([r["gap_pct"] for r in records if r["delta"] == d])
        by_delta.append({"delta": d, "mean_gap_pct": round(float(gaps.mean()), 3),
                         "worst_gap_pct": round(float(gaps.max()), 3)})
    per_instance_path = OUT_DIR / f"{name}_instances.json"
    write_atomic(per_instance_path, json.dumps(records, indent=1))
    all_gaps = np.array([r["gap_pct"] for r in records])
    all_times = np.array([r["time_s"] for r in records])
    all_cpu = np.array([r["cpu_s"] for r in records])
    loads = [r["load_1min"] for r in records if "load_1min" in r]
    worst = max(records, key=lambda r: r["gap_pct"])
    worst5 = sorted(records, key=lambda r: -r["gap_pct"])[:5]
    return BenchResult(
        name=name,
        columns=["n", "delta", "V", "count", "mean_gap_pct", "worst_gap_pct", "best_gap_pct",
                 "mean_time_s", "max_time_s"],
        rows=rows,
        summary={
            "instances": len(records),
            "time_limit_s": TIME_LIMIT_S,
            "mean_gap_pct": float(all_gaps.mean()),
            "median_gap_pct": float(np.median(all_gaps)),
            "worst_gap_pct": float(all_gaps.max()),
            "worst_instance": worst["instance"],
            "worst_5": [(r["instance"], round(r["gap_pct"], 3)) for r in worst5],
            "clock": "wall" if clock_name == "wall" else "cpu (process_time)",
            "load_average_before_after": [list(load_before), list(os.getloadavg())],
            "load_1min_median_min_max": [float(np.median(loads)), float(np.min(loads)),
                                         float(np.max(loads))] if loads else None,
            "mean_cpu_s": float(all_cpu.mean()),
            "max_cpu_s": float(all_cpu.max()),
            "instances_below_ub": int(np.sum(all_gaps < 0)),
            "fraction_gap_below_1pct": float(np.mean(all_gaps < 1.0)),
            "mean_time_s": float(all_times.mean()),
            "max_time_s": float(all_times.max()),
            "target_mean_gap_below_0_5pct": bool(all_gaps.mean() < 0.5),
            "target_worst_gap_below_5pct": bool(all_gaps.max() < 5.0),
            "halves": {h: {"instances": len(rs), "mean_gap_pct": float(np.mean([r["gap_pct"] for r in rs])),
                           "worst_gap_pct": float(np.max([r["gap_pct"] for r in rs])),
                           "worst_5": [(r["instance"], round(r["gap_pct"], 3))
                                       for r in sorted(rs, key=lambda r: -r["gap_pct"])[:5]]}
                       for h in ("tune", "held_out")
                       if (rs := [r for r in records if r["half"] == h])},
            "target": "worst gap < 5 %, mean < 0.5 %, <= 1 s per instance (both halves)",
            "by_n": by_n,
            "by_delta": by_delta,
            "per_instance_file": str(per_instance_path),
        },
        protocol=__doc__ or "",
    )
