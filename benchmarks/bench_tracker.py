"""Range tracker (covis.localization.tracker) against plain per-epoch solvers, same run.

Protocol.
1. TIERS case 2 (``../shared/data/tiers-uwb-case2``, both recordings), configs
   configs/tiers-uwb-case2-{outside,inside}.yaml: platforms are anchors (surveyed from
   the first 3 s of their mocap, written in the config), the two tags tracked; error =
   horizontal distance to the tag's mocap position in the mocap frame (no alignment),
   every epoch after the first 2 s.  Baseline: per-epoch multilateration (latest range
   of each pair within 0.2 s, Gauss-Newton) with the same survey, the known carrier
   height and a fixed 0.4 m offset.  Targets: RMSE < 0.10 m outside, < 0.12 m inside, and
   <= 0.7x the baseline; localized fraction >= 0.9.  Diagnostics in the summary
   (evaluation only): per tag-anchor pair the residual against the truth split into a
   constant, a function of the along-track position and a fast part
   (``pair_residuals``), and baseline variants (window, solver, free height, the other
   node 3/4 mapping, offsets, and the per-pair offsets read off the truth as a ceiling:
   ``baseline_variants_rmse_m``).
2. TIERS case 4 test 1 (parked robots) with configs/tiers-uwb-case4.yaml unchanged:
   antenna-frame evaluation (one lever arm fitted jointly with per-epoch alignments,
   leave-one-robot-out figures; evaluation only), epochs after the first 5 s.  Baseline:
   per-epoch classical MDS + Huber least squares on the latest range of each pair within
   0.2 s, one common offset calibrated from the ranges of the first 5 s
   (``calibrate_biases``).  Target: LORO RMSE < 0.06 m.
3. Synthetic driving team (covis.sim.uwb_bag.driving_team, seeds 0-2, written as a TIERS
   bag and read back): case-4 layout, five robots driving 0.30-0.40 m/s circles after 5 s,
   14 cm lever arm, noise measured on case 4; the case-4 config unchanged; per-epoch
   aligned RMSE against the antenna truth after the first 5 s.  Target: below the same
   baseline.
4. Synthetic static layouts: seeds 0..23, N = 6 + seed % 7 nodes in a 10 m square, all
   pairs at 7 Hz staggered, sigma 0.1 m, 20 s, with and without 5 % NLOS
   (+0.75-2.25 m).  Per-epoch aligned RMSE after the first 1 s over the single-epoch
   anchor-free CRLB (all pairs, sigma 0.1).  Targets: every layout <= 0.5x (clean), <= 1.0x
   (NLOS); no LOCALIZED epoch with RMSE > 5x CRLB; localized fraction after 2 s >= 0.9.
   Baseline: the per-epoch MDS + Huber solver (offset 0) on the same epochs.
5. Speed (CPU time, one BLAS thread): 60 s of a 20-node all-pairs team at 7 Hz (target
   < 10 s); 200 nodes with their 10 nearest neighbours at 10 Hz, 3 s and 10 s of ranges
   (the first seconds have every node in the driving model; target: processing time <=
   recording time).  Baseline: the per-epoch solver on the same ranges (20 nodes); for
   200 nodes the tracker's default local (Schmidt) update against the dense filter on the
   same ranges (time and aligned RMSE after 1 s); the one-off load of the local update's
   and the motion switch's compiled kernels is done before the 200-node runs and reported
   apart (the 20-node runs pay the motion switch's in their first run).  50 nodes with
   their 8 nearest neighbours at 10 Hz, 5 s, through the localizer's ``step`` (what a team
   process runs: range conversion, tracker, health record) in 0.1 s epochs: CPU per
   epoch after the first 1 s (target <= 100 ms, real time); baseline the local update
   on the same epochs.  Load average reported with the numbers.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial import cKDTree

from benchmarks._common import ROOT, SHARED_DATA, BenchResult
from covis.evaluation import align_2d, fit_lever_arm_alignment
from covis.graph import crlb_anchor_free
from covis.graph.measurements import RangeMeasurement
from covis.localization.realization import calibrate_biases, classical_mds, realize
from covis.localization.tracker import (
    RangeSample,
    TrackerConfig,
    TrackerEstimate,
    TrackerNode,
    TrackerState,
    track,
)
from covis.localization.tracker_init import multilaterate
from covis.localization.tracker_localizer import TrackerLocalizer
from covis.localization.types import LocalizationEpoch
from covis.sim.uwb_bag import SyntheticTeam, driving_team, static_layout, write_tiers_bag

NS = 1_000_000_000
EPOCH_NS = NS // 10
BAG_T0_NS = 1_700_000_000 * NS    # write_tiers_bag's default start stamp


# ---- inputs -------------------------------------------------------------------------
def read_bag(bag: Path, pattern: str = r"/uwb/tof/n_(\w+)/n_(\w+)/distance$",
             truth_topics: Sequence[str] = ()) -> tuple[list[RangeSample],
                                                        dict[str, np.ndarray]]:
    """Ranges at their bag receive time (the duplicate n_b/n_a copy dropped) and truth.

    Truth: topic -> (T, 5) rows (t_ns, x, y, z, yaw).
    """
    from covis.io.bag import iter_messages

    rx = re.compile(pattern)
    ranges: list[RangeSample] = []
    last: dict[tuple[str, str], tuple[int, float]] = {}
    truth: dict[str, list[tuple[float, ...]]] = {t: [] for t in truth_topics}
    for m in iter_messages(bag):
        g = rx.match(m.topic)
        msg: Any = m.msg
        if g and msg is not None:
            a, b = sorted((g[1], g[2]))
            r = float(msg.range)
            prev = last.get((a, b))
            if prev is not None and prev[1] == r and m.t_ns - prev[0] < 5_000_000:
                continue
            last[(a, b)] = (m.t_ns, r)
            ranges.append(RangeSample(m.t_ns, a, b, r))
        elif m.topic in truth and msg is not None:
            p, q = msg.pose.position, msg.pose.orientation
            yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
            truth[m.topic].append((m.t_ns, p.x, p.y, p.z, yaw))
    return ranges, {k: np.array(v) for k, v in truth.items()}


def load_tracker_setup(path: Path) -> tuple[list[TrackerNode], TrackerConfig,
                                            dict[str, str], dict[str, Any]]:
    """Nodes, tracker config and truth topics from a ``covis localize`` YAML.

    Node keys used: ``position``, ``position_sigma_m``, ``antenna_m``, ``height_m``,
    ``truth``; tracker tuning under ``localizer.tracker`` (unknown keys are errors).
    """
    raw = yaml.safe_load(Path(path).read_text())
    nodes: list[TrackerNode] = []
    truth: dict[str, str] = {}
    for name, spec in raw["nodes"].items():
        spec = spec or {}
        pos = spec.get("position")
        nodes.append(TrackerNode(
            str(name), tuple(float(v) for v in pos) if pos is not None else None,  # type: ignore[arg-type]
            float(spec.get("position_sigma_m", 0.05)), float(spec.get("height_m", 0.0)),
            tuple(float(v) for v in spec.get("antenna_m", (0.0, 0.0, 0.0)))))  # type: ignore[arg-type]
        if spec.get("truth"):
            truth[str(name)] = spec["truth"]
    cfg = TrackerConfig(**((raw.get("localizer") or {}).get("tracker") or {}))
    return nodes, cfg, truth, raw


def _interp_truth(tr: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """(len(t), 3) x, y, yaw of truth rows (t_ns, x, y, z, yaw); NaN outside its span."""
    out = np.stack([np.interp(t_ns, tr[:, 0], tr[:, 1]), np.interp(t_ns, tr[:, 0], tr[:, 2]),
                    np.interp(t_ns, tr[:, 0], np.unwrap(tr[:, 4]))], axis=1)
    out[(t_ns < tr[0, 0]) | (t_ns > tr[-1, 0])] = np.nan
    return out


# ---- baselines ----------------------------------------------------------------------
def _latest_per_epoch(ranges: Sequence[RangeSample], window_ns: int
                      ) -> list[tuple[int, dict[tuple[str, str], float]]]:
    """(epoch end, {pair: latest range within the window}) every EPOCH_NS."""
    out: list[tuple[int, dict[tuple[str, str], float]]] = []
    latest: dict[tuple[str, str], tuple[int, float]] = {}
    t = ranges[0].t_ns + EPOCH_NS
    k = 0
    while k < len(ranges):
        while k < len(ranges) and ranges[k].t_ns < t:
            r = ranges[k]
            latest[(r.a, r.b)] = (r.t_ns, r.range_m)
            k += 1
        out.append((t, {p: v[1] for p, v in latest.items() if t - v[0] <= window_ns}))
        t += EPOCH_NS
    return out


def baseline_multilateration(ranges: Sequence[RangeSample], nodes: Sequence[TrackerNode],
                             offset_m: float = 0.4, *, window_ns: int = NS // 5,
                             solver: str = "gauss_newton",
                             pair_offsets_m: dict[tuple[str, str], float] | None = None
                             ) -> list[tuple[int, dict[str, np.ndarray]]]:
    """Per epoch: each free node multilaterated from its anchors (survey, fixed offset).

    ``solver``: ``gauss_newton`` (planar, known height: the baseline), ``linear`` (the
    linearized least squares alone) or ``free_height`` (3D Gauss-Newton, height free,
    horizontal part kept).  ``pair_offsets_m`` (node, anchor) -> offset replaces the fixed
    offset (a diagnostic: the per-pair offsets read off the truth are a ceiling, not a
    method)."""
    anchors = {n.name: n for n in nodes if n.position_xyz is not None}
    free = [n for n in nodes if n.position_xyz is None]
    out = []
    for t, latest in _latest_per_epoch(ranges, window_ns):
        est = {}
        for f in free:
            ref, rr, r3 = [], [], []
            for a, an in anchors.items():
                r = latest.get((min(a, f.name), max(a, f.name)))
                if r is None:
                    continue
                assert an.position_xyz is not None
                dz = f.height_m - an.position_xyz[2]
                rc = r - (pair_offsets_m[(f.name, a)] if pair_offsets_m else offset_m)
                ref.append(an.position_xyz)
                r3.append(rc)
                rr.append(math.sqrt(max(rc * rc - dz * dz, 1e-6)))
            if len(ref) < 3:
                continue
            ref_a = np.array(ref)
            if solver == "linear":
                a_m = 2.0 * (ref_a[1:, :2] - ref_a[0, :2])
                b_v = (rr[0] ** 2 - np.array(rr[1:]) ** 2 + np.sum(ref_a[1:, :2] ** 2, axis=1)
                       - np.sum(ref_a[0, :2] ** 2))
                est[f.name] = np.linalg.lstsq(a_m, b_v, rcond=None)[0]
            elif solver == "free_height":
                from scipy.optimize import least_squares

                r3_a = np.array(r3)
                x = least_squares(lambda x, ref_a=ref_a, r3_a=r3_a:
                                  np.linalg.norm(ref_a - x, axis=1) - r3_a,
                                  np.r_[ref_a[:, :2].mean(axis=0), f.height_m + 0.5]).x
                est[f.name] = x[:2]
            else:
                p = multilaterate(ref_a[:, :2], np.array(rr))
                if p is not None:
                    est[f.name] = p
        out.append((t, est))
    return out


def baseline_mds(ranges: Sequence[RangeSample], names: Sequence[str], *,
                 calibration_s: float = 5.0, estimate_offset: bool = True
                 ) -> tuple[list[tuple[int, dict[str, np.ndarray]]], float]:
    """Per epoch: classical MDS + Huber LS on the latest range per pair (0.2 s window).

    One common offset, calibrated from the ranges of the first ``calibration_s``
    (``calibrate_biases``, snapshots every 0.5 s), subtracted from every range.
    """
    idx = {n: i for i, n in enumerate(names)}
    n = len(names)
    epochs = _latest_per_epoch(ranges, NS // 5)

    def arrays(latest: dict[tuple[str, str], float]) -> tuple[np.ndarray, np.ndarray]:
        keys = sorted(latest)
        e = np.array([[idx[a], idx[b]] for a, b in keys], dtype=np.int64).reshape(-1, 2)
        return e, np.array([latest[k] for k in keys])

    offset = 0.0
    if estimate_offset:
        t0 = epochs[0][0]
        snaps = [lt for t, lt in epochs if t - t0 <= calibration_s * NS][4::5]
        full = [s for s in snaps if len(s) == n * (n - 1) // 2]
        if full:
            e, _ = arrays(full[0])
            rr = np.stack([arrays(s)[1] for s in full])
            init = np.stack([realize(n, e, r, None, 0, 1, huber_m=0.2).positions_xy for r in rr])
            offset = calibrate_biases(n, e, rr, None, 0, 1, init_xy=init).common_m
    out = []
    for t, latest in epochs:
        e, r = arrays(latest)
        if len(e) < 2 * n - 3:
            out.append((t, {}))
            continue
        try:
            real = realize(n, e, r - offset, None, 0, 1, huber_m=0.2,
                           init_xy=classical_mds(n, e, r - offset))
        except Exception:
            out.append((t, {}))
            continue
        out.append((t, {names[i]: real.positions_xy[i] for i in range(n)}))
    return out, offset


# ---- evaluation helpers -------------------------------------------------------------
def _rms(v: Sequence[float] | np.ndarray) -> float:
    a = np.asarray(v, dtype=float)
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def _localized_fraction(est: Sequence[TrackerEstimate], t0_ns: int, after_s: float) -> float:
    use = [e for e in est if e.t_ns - t0_ns >= after_s * NS]
    return sum(e.state is TrackerState.LOCALIZED for e in use) / max(len(use), 1)


def _aligned_rmse(rows: Sequence[tuple[int, dict[str, np.ndarray]]], truth_of: Any,
                  names: Sequence[str], t_min_ns: int) -> float:
    errs: list[float] = []
    for t, est in rows:
        if t < t_min_ns or not all(n in est for n in names):
            continue
        tru = np.stack([truth_of(n, t) for n in names])
        if not np.all(np.isfinite(tru)):
            continue
        errs.extend(align_2d(np.stack([est[n] for n in names]), tru[:, :2]).errors_m.tolist())
    return _rms(errs)


def _est_rows(est: Sequence[TrackerEstimate]) -> list[tuple[int, dict[str, np.ndarray]]]:
    return [(e.t_ns, e.positions_xy) for e in est if e.positions_xy]


# ---- 1. case 2 -----------------------------------------------------------------------
def pair_residuals(ranges: Sequence[RangeSample], nodes: Sequence[TrackerNode],
                   truth: dict[str, np.ndarray], truth_topics: dict[str, str],
                   bin_m: float = 0.5) -> dict[str, dict[str, float]]:
    """Per tag-anchor pair, range - |tag (mocap, 3D) - anchor (survey)| (evaluation only).

    Split into: the pair's median (a constant offset), the spread of the medians of
    ``bin_m`` bins of the tag's along-track coordinate (a function of where the tag is),
    how well that function repeats between the two directions of travel (RMS of the
    outbound minus the return median of a bin: small when the error is a function of
    position, not of time), and the RMS around the bin medians (the fast part)."""
    anchors = {n.name: n for n in nodes if n.position_xyz is not None}
    out: dict[str, dict[str, float]] = {}
    for tag, topic in truth_topics.items():
        tr = truth[topic]
        tr = tr[np.r_[True, np.diff(tr[:, 0]) > 0]]    # (repeated mocap stamps)
        xy = tr[:, 1:3] - tr[:, 1:3].mean(axis=0)
        axis = np.linalg.svd(xy, full_matrices=False)[2][0]
        along = xy @ axis
        vel = np.gradient(along, tr[:, 0] / NS)
        for a, an in anchors.items():
            rs = [r for r in ranges if {r.a, r.b} == {tag, a}
                  and tr[0, 0] <= r.t_ns <= tr[-1, 0]]
            if len(rs) < 20:
                continue
            assert an.position_xyz is not None
            t = np.array([r.t_ns for r in rs], dtype=float)
            p = np.stack([np.interp(t, tr[:, 0], tr[:, k]) for k in (1, 2, 3)], axis=1)
            res = np.array([r.range_m for r in rs]) - np.linalg.norm(
                p - np.asarray(an.position_xyz), axis=1)
            s_along = np.interp(t, tr[:, 0], along)
            direction = np.interp(t, tr[:, 0], vel)
            moving = np.abs(direction) > 0.05
            b = np.floor(s_along / bin_m).astype(np.int64)
            med = float(np.median(res))
            bin_med, fast, repeat = [], [], []
            for k in np.unique(b[moving]):
                m = moving & (b == k)
                bm = float(np.median(res[m]))
                bin_med.append(bm)
                fast.extend((res[m] - bm).tolist())
                fw, bw = m & (direction > 0), m & (direction < 0)
                if fw.sum() >= 10 and bw.sum() >= 10:
                    repeat.append(float(np.median(res[fw]) - np.median(res[bw])))
            out[f"{tag}-{a}"] = {
                "median_m": med, "rms_around_median_m": _rms(res - med),
                "position_part_std_m": float(np.std(bin_med)) if bin_med else math.nan,
                "pass_repeat_rms_m": _rms(repeat), "fast_rms_m": _rms(fast)}
    return out


def bench_case2(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    for folder, layout, target in (("outside-line_2", "outside", 0.10),
                                   ("inside-over_parallel_2", "inside", 0.12)):
        bag = SHARED_DATA / "tiers-uwb-case2" / folder
        nodes, cfg, truth_topics, _ = load_tracker_setup(
            ROOT / "configs" / f"tiers-uwb-case2-{layout}.yaml")
        ranges, truth = read_bag(bag, truth_topics=list(truth_topics.values()))
        t0 = ranges[0].t_ns
        tic = time.process_time()
        est = track(nodes, ranges, EPOCH_NS, config=cfg)
        cpu = time.process_time() - tic
        base = baseline_multilateration(ranges, nodes, 0.4)

        def errors(rows_: Sequence[tuple[int, dict[str, np.ndarray]]], t0: int = t0,
                   truth_topics: dict[str, str] = truth_topics,
                   truth: dict[str, np.ndarray] = truth) -> list[float]:
            out = []
            for t, e in rows_:
                if t - t0 < 2 * NS:
                    continue
                for n, topic in truth_topics.items():
                    if n in e:
                        tp = _interp_truth(truth[topic], np.array([t]))[0]
                        if np.all(np.isfinite(tp)):
                            out.append(float(np.hypot(*(e[n] - tp[:2]))))
            return out

        r_tr, r_base = _rms(errors(_est_rows(est))), _rms(errors(base))
        # why the quoted baseline figure is (not) reproduced, and the per-pair error
        # budget: baseline variants and the truth-read per-pair offsets (a ceiling)
        resid = pair_residuals(ranges, nodes, truth, truth_topics)
        swapped = [dataclasses.replace(n, position_xyz=next(
            m.position_xyz for m in nodes if m.name == {"3": "4", "4": "3"}[n.name]))
            if n.name in ("3", "4") else n for n in nodes]
        oracle = {(k.split("-")[0], k.split("-")[1]): v["median_m"] for k, v in resid.items()}
        variants = {
            "window_0.1s": baseline_multilateration(ranges, nodes, 0.4, window_ns=NS // 10),
            "linearized_ls": baseline_multilateration(ranges, nodes, 0.4, solver="linear"),
            "free_height_3d": baseline_multilateration(ranges, nodes, 0.4,
                                                       solver="free_height"),
            "nodes_3_4_swapped": baseline_multilateration(ranges, swapped, 0.4),
            "offset_0.3": baseline_multilateration(ranges, nodes, 0.3),
            "offset_0.5": baseline_multilateration(ranges, nodes, 0.5),
            "ceiling_truth_pair_offsets": baseline_multilateration(
                ranges, nodes, pair_offsets_m=oracle),
        }
        variant_rmse = {k: _rms(errors(v)) for k, v in variants.items()}
        variant_rmse["from_t0"] = _rms(errors(base, t0 - 10 * NS))
        loc = [(e.t_ns, e.positions_xy) for e in est if e.state is TrackerState.LOCALIZED]
        frac = _localized_fraction(est, t0, 2.0)
        ratio = r_tr / r_base
        rows.append({"task": f"case2 {layout} tracker", "value": r_tr, "unit": "m RMSE",
                     "baseline": r_base, "ratio": ratio,
                     "target": f"< {target} and ratio <= 0.7",
                     "pass": r_tr < target and ratio <= 0.7})
        rows.append({"task": f"case2 {layout} localized fraction", "value": frac,
                     "unit": "", "target": ">= 0.9", "pass": frac >= 0.9})
        # the same config with the parked/driving switch (the library default) instead of
        # ``motion: moving``: does the switch still cost accuracy on slow-driving tags?
        est_ad = track(nodes, ranges, EPOCH_NS, config=cfg.model_copy(
            update={"motion": "adaptive"}))
        r_ad = _rms(errors(_est_rows(est_ad)))
        parked = sum(not e.moving.get(n, True) for e in est_ad for n in truth_topics)
        rows.append({"task": f"case2 {layout} tracker, motion: adaptive", "value": r_ad,
                     "unit": "m RMSE", "baseline": r_tr, "ratio": r_ad / r_tr,
                     "target": "~ motion: moving", "pass": r_ad <= 1.05 * r_tr})
        last = est[-1]
        summary[f"case2_{layout}"] = {
            "rmse_m": r_tr, "baseline_multilateration_rmse_m": r_base,
            "rmse_localized_epochs_m": _rms(errors(loc)), "localized_fraction": frac,
            "states": {s.value: sum(e.state is s for e in est) for s in TrackerState},
            "nlos_rejected": last.nlos_rejected, "range_sigma_m": last.range_sigma_m,
            "anchor_residual_sigma": last.anchor_residual_sigma, "cpu_s": cpu,
            "ranges": len(ranges),
            "baseline_quoted_m": 0.21 if layout == "outside" else 0.18,
            "baseline_variants_rmse_m": variant_rmse, "pair_residuals": resid,
            "adaptive_rmse_m": r_ad, "adaptive_tag_epochs_parked": parked,
        }


# ---- 2. case 4 static ---------------------------------------------------------------
def _lever_eval(rows_: Sequence[tuple[int, dict[str, np.ndarray]]],
                truth_of: Any, names: Sequence[str], t_min_ns: int) -> dict[str, Any]:
    est, pos, yaw = [], [], []
    for t, e in rows_:
        if t < t_min_ns or not all(n in e for n in names):
            continue
        tr = np.stack([truth_of(n, t) for n in names])
        if not np.all(np.isfinite(tr)):
            continue
        est.append(np.stack([e[n] for n in names]))
        pos.append(tr[:, :2])
        yaw.append(tr[:, 2])
    ev = fit_lever_arm_alignment(np.stack(est), np.stack(pos), np.stack(yaw), list(names))
    loro = _rms(list(ev.heldout_rmse_m.values()))
    return {"rmse_m": ev.rmse_m, "loro_rmse_m": loro, "lever_arm_m": ev.lever_arm_m.tolist(),
            "heldout_rmse_m": ev.heldout_rmse_m, "epochs": len(est)}


def bench_case4(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    bag = SHARED_DATA / "tiers-uwb-case4-test1"
    nodes, cfg, truth_topics, _ = load_tracker_setup(ROOT / "configs" / "tiers-uwb-case4.yaml")
    ranges, truth = read_bag(bag, truth_topics=list(truth_topics.values()))
    t0 = ranges[0].t_ns
    tic = time.process_time()
    est = track(nodes, ranges, EPOCH_NS, config=cfg)
    cpu = time.process_time() - tic
    names = [n.name for n in nodes]
    base, offset = baseline_mds(ranges, names)

    def truth_of(n: str, t: int) -> np.ndarray:
        return _interp_truth(truth[truth_topics[n]], np.array([t]))[0]

    evaluated = sorted(truth_topics)
    tr_ev = _lever_eval(_est_rows(est), truth_of, evaluated, t0 + 5 * NS)
    b_ev = _lever_eval(base, truth_of, evaluated, t0 + 5 * NS)
    body_tr = _aligned_rmse(_est_rows(est), truth_of, evaluated, t0 + 5 * NS)
    body_b = _aligned_rmse(base, truth_of, evaluated, t0 + 5 * NS)
    frac = _localized_fraction(est, t0, 2.0)
    rows.append({"task": "case4 static LORO antenna frame", "value": tr_ev["loro_rmse_m"],
                 "unit": "m RMSE", "baseline": b_ev["loro_rmse_m"],
                 "ratio": tr_ev["loro_rmse_m"] / b_ev["loro_rmse_m"], "target": "< 0.06",
                 "pass": tr_ev["loro_rmse_m"] < 0.06})
    rows.append({"task": "case4 static antenna frame (l fitted)", "value": tr_ev["rmse_m"],
                 "unit": "m RMSE", "baseline": b_ev["rmse_m"],
                 "ratio": tr_ev["rmse_m"] / b_ev["rmse_m"], "target": "(quoted base 0.071)",
                 "pass": ""})
    rows.append({"task": "case4 static body frame", "value": body_tr, "unit": "m RMSE",
                 "baseline": body_b, "ratio": body_tr / body_b, "target": "report",
                 "pass": ""})
    rows.append({"task": "case4 static localized fraction", "value": frac, "unit": "",
                 "target": ">= 0.9", "pass": frac >= 0.9})
    summary["case4_static"] = {"tracker": tr_ev, "baseline": b_ev, "baseline_offset_m": offset,
                               "body_rmse_m": body_tr, "baseline_body_rmse_m": body_b,
                               "localized_fraction": frac, "cpu_s": cpu,
                               "range_bias_m": est[-1].range_bias_m,
                               "range_sigma_m": est[-1].range_sigma_m,
                               "nlos_rejected": est[-1].nlos_rejected,
                               "states": {s.value: sum(e.state is s for e in est)
                                          for s in TrackerState}}


# ---- 3. synthetic driving -----------------------------------------------------------
def bench_driving(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    nodes, cfg, truth_topics, _ = load_tracker_setup(ROOT / "configs" / "tiers-uwb-case4.yaml")
    names = [n.name for n in nodes]
    out: list[dict[str, float]] = []
    for seed in range(3):
        team = driving_team(np.random.default_rng(seed))
        with tempfile.TemporaryDirectory() as tmp:
            bag = write_tiers_bag(team, Path(tmp) / "drive")
            ranges, _ = read_bag(bag)
        t0 = ranges[0].t_ns
        est = track(nodes, ranges, EPOCH_NS, config=cfg)
        base, _ = baseline_mds(ranges, names)
        ant = {k: team.antenna_xy(k) for k in truth_topics}
        tt = team.truth_t_ns

        def truth_of(n: str, t: int, ant: dict[str, np.ndarray] = ant,
                     tt: np.ndarray = tt) -> np.ndarray:
            s = t - BAG_T0_NS
            return np.array([np.interp(s, tt, ant[n][:, 0]), np.interp(s, tt, ant[n][:, 1])])

        evaluated = sorted(truth_topics)
        r_tr = _aligned_rmse(_est_rows(est), truth_of, evaluated, t0 + 5 * NS)
        r_b = _aligned_rmse(base, truth_of, evaluated, t0 + 5 * NS)
        out.append({"seed": seed, "rmse_m": r_tr, "baseline_rmse_m": r_b,
                    "localized_fraction": _localized_fraction(est, t0, 2.0),
                    "nlos_rejected": est[-1].nlos_rejected,
                    "nlos_in_data": int(team.nlos.sum())})
    r_tr = _rms([o["rmse_m"] for o in out])
    r_b = _rms([o["baseline_rmse_m"] for o in out])
    frac = min(o["localized_fraction"] for o in out)
    rows.append({"task": "synthetic driving (case-4 config)", "value": r_tr, "unit": "m RMSE",
                 "baseline": r_b, "ratio": r_tr / r_b, "target": "ratio < 1",
                 "pass": r_tr < r_b})
    rows.append({"task": "synthetic driving localized fraction (min)", "value": frac,
                 "unit": "", "target": ">= 0.9", "pass": frac >= 0.9})
    summary["synthetic_driving"] = out


# ---- 4. synthetic static ------------------------------------------------------------
def _static_run(team: SyntheticTeam, n: int) -> dict[str, float]:
    names = [str(i) for i in range(n)]
    nodes = [TrackerNode(k) for k in names]
    ranges = [RangeSample(*r) for r in team.ranges]
    est = track(nodes, ranges, EPOCH_NS, t_start_ns=0)
    base, _ = baseline_mds(ranges, names, estimate_offset=False)
    p = np.stack([team.truth_xy_yaw[k][0, :2] for k in names])
    e = np.array(np.triu_indices(n, 1)).T
    crlb = _rms(crlb_anchor_free(p, e, np.full(len(e), team.sigma_m)))
    sq, sq_b, over = [], [], 0
    for es in est:
        if es.t_ns < NS or not es.positions_xy:
            continue
        err = _rms(align_2d(np.stack([es.positions_xy[k] for k in names]), p).errors_m)
        sq.append(err)
        if es.state is TrackerState.LOCALIZED and err > 5 * crlb:
            over += 1
    for t, b in base:
        if t >= NS and b:
            sq_b.append(_rms(align_2d(np.stack([b[k] for k in names]), p).errors_m))
    return {"n": n, "ratio": _rms(sq) / crlb, "baseline_ratio": _rms(sq_b) / crlb,
            "over_5x": over, "localized_fraction": _localized_fraction(est, 0, 2.0),
            "crlb_m": crlb}


def bench_static(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    for nlos, target in ((0.0, 0.5), (0.05, 1.0)):
        runs = []
        for seed in range(24):
            n = 6 + seed % 7
            team = static_layout(np.random.default_rng(seed), n, nlos_rate=nlos)
            runs.append({"seed": seed, **_static_run(team, n)})
        worst = max(r["ratio"] for r in runs)
        worst_b = max(r["baseline_ratio"] for r in runs)
        over = sum(r["over_5x"] for r in runs)
        frac = min(r["localized_fraction"] for r in runs)
        tag = "NLOS 5%" if nlos else "clean"
        rows.append({"task": f"static 24 layouts {tag}: worst RMSE/CRLB", "value": worst,
                     "unit": "x CRLB", "baseline": worst_b, "ratio": worst / worst_b,
                     "target": f"<= {target}", "pass": worst <= target})
        rows.append({"task": f"static {tag}: LOCALIZED epochs > 5x CRLB", "value": over,
                     "unit": "epochs", "target": "0", "pass": over == 0})
        rows.append({"task": f"static {tag}: localized fraction (min)", "value": frac,
                     "unit": "", "target": ">= 0.9", "pass": frac >= 0.9})
        summary[f"static_{tag.replace(' ', '_').replace('%', 'pct')}"] = runs


# ---- 5. speed -----------------------------------------------------------------------
def _knn_ranges(rng: np.random.Generator, n: int, k: int, rate_hz: float, duration_s: float
                ) -> tuple[np.ndarray, list[RangeSample]]:
    """A static layout of n nodes (truth, (n, 2)) and ranges to each one's k nearest."""
    p = rng.uniform(0, math.sqrt(n) * 3, (n, 2))
    _, nb = cKDTree(p).query(p, k + 1)
    pairs = np.unique(np.sort(np.stack([np.repeat(np.arange(n), k), nb[:, 1:].ravel()], 1),
                              axis=1), axis=0)
    rows = []
    for a, b in pairs:
        ts = np.arange(rng.uniform(0, 1 / rate_hz), duration_s, 1 / rate_hz)
        d = np.linalg.norm(p[a] - p[b]) + rng.normal(0, 0.1, len(ts))
        rows += [(int(t * NS), str(a), str(b), float(v)) for t, v in zip(ts, d, strict=True)]
    rows.sort()
    return p, [RangeSample(*r) for r in rows]


def bench_speed(rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    rng = np.random.default_rng(7)
    team = static_layout(rng, 20, duration_s=60.0)
    names = [str(i) for i in range(20)]
    ranges = [RangeSample(*r) for r in team.ranges]
    nodes = [TrackerNode(k) for k in names]
    times_t, times_b = [], []
    for _ in range(2):   # interleaved
        tic = time.process_time()
        track(nodes, ranges, EPOCH_NS)
        times_t.append(time.process_time() - tic)
        tic = time.process_time()
        baseline_mds(ranges, names, estimate_offset=False)
        times_b.append(time.process_time() - tic)
    t_tr, t_b = float(np.median(times_t)), float(np.median(times_b))
    rows.append({"task": f"speed 20 nodes 60 s all pairs ({len(ranges)} ranges)",
                 "value": t_tr, "unit": "s CPU", "baseline": t_b, "ratio": t_tr / t_b,
                 "target": "< 10", "pass": t_tr < 10})
    # 3 s: mostly the start, every node in the driving model (800 states) until it is
    # seen parked; 10 s: the parked team's steady state (400 active states) as well.
    # 200 nodes take the local (Schmidt) update by default; the dense filter (every
    # state updated by every range) runs on the same ranges, interleaved, for its
    # accuracy and time
    speed200: dict[str, Any] = {}
    # the local update's compiled kernels load (or compile) once per process: outside
    # the timed runs, reported apart
    tic = time.process_time()
    from covis.localization._schmidt_jit import warm_up
    from covis.localization._velocity_jit import warm_up as warm_up_velocity

    warm_up()
    warm_up_velocity()
    speed200["kernel_warm_up_cpu_s"] = time.process_time() - tic
    for duration in (3.0, 10.0):
        p200, big = _knn_ranges(rng, 200, 10, 10.0, duration)
        names200 = [str(i) for i in range(200)]
        nodes200 = [TrackerNode(k) for k in names200]
        res: dict[str, dict[str, float]] = {}
        for label, above in (("local", TrackerConfig().local_update_above_nodes),
                             ("dense", 10**6)):
            tic = time.process_time()
            est200 = track(nodes200, big, EPOCH_NS,
                           config=TrackerConfig(init_s=0.5, local_update_above_nodes=above))
            cpu = time.process_time() - tic
            errs = [_rms(align_2d(np.stack([e.positions_xy[k] for k in names200]),
                                  p200).errors_m)
                    for e in est200 if e.positions_xy and e.t_ns >= NS]
            res[label] = {"cpu_s": cpu, "x_real_time": cpu / duration,
                          "rmse_after_1s_m": _rms(errs), "rmse_last_m": errs[-1],
                          "localized_fraction": _localized_fraction(est200, 0, 2.0)}
        speed200[f"{duration:.0f}s"] = res
        loc, den = res["local"], res["dense"]
        rows.append({"task": f"speed 200 nodes kNN10 10 Hz, {duration:.0f} s "
                             f"({len(big)} ranges), local update",
                     "value": loc["x_real_time"], "unit": "x real time",
                     "baseline": den["x_real_time"],
                     "ratio": loc["x_real_time"] / den["x_real_time"], "target": "<= 1",
                     "pass": loc["x_real_time"] <= 1})
        rows.append({"task": f"200 nodes {duration:.0f} s: RMSE after 1 s, local vs dense",
                     "value": loc["rmse_after_1s_m"], "unit": "m RMSE",
                     "baseline": den["rmse_after_1s_m"],
                     "ratio": loc["rmse_after_1s_m"] / den["rmse_after_1s_m"],
                     "target": "ratio <= 1.1", "pass":
                     loc["rmse_after_1s_m"] <= 1.1 * den["rmse_after_1s_m"]})
    speed50 = _speed_50(rng)
    rows.append({"task": "speed 50 nodes kNN8 10 Hz, localizer step per 0.1 s epoch",
                 "value": speed50["dense_ms"], "unit": "ms CPU",
                 "baseline": speed50["local_ms"],
                 "ratio": speed50["dense_ms"] / speed50["local_ms"], "target": "<= 100",
                 "pass": speed50["dense_ms"] <= 100})
    summary.update(speed_20_cpu_s=t_tr, speed_20_baseline_cpu_s=t_b,
                   speed_200_cpu_s=speed200, speed_50_ms_per_epoch=speed50)


def _speed_50(rng: np.random.Generator) -> dict[str, float]:
    """CPU per 0.1 s localizer epoch of a 50-node kNN8 team (after the first 1 s), the
    default (dense) update and the local one on the same epochs, interleaved."""
    _, rs = _knn_ranges(rng, 50, 8, 10.0, 5.0)
    epochs, k = [], 0
    for e in range(1, 51):
        t_end = e * NS // 10
        batch = []
        while k < len(rs) and rs[k].t_ns < t_end:
            r = rs[k]
            batch.append(RangeMeasurement(r.a, r.b, r.range_m, t_ns=r.t_ns))
            k += 1
        epochs.append(LocalizationEpoch(t_s=t_end / NS, ranges=tuple(batch), t_ns=t_end))
    nodes = [TrackerNode(str(i)) for i in range(50)]
    times: dict[str, list[float]] = {"dense": [], "local": []}
    for _ in range(2):
        for label, above in (("dense", TrackerConfig().local_update_above_nodes),
                             ("local", 2)):
            loc = TrackerLocalizer(nodes, TrackerConfig(local_update_above_nodes=above))
            for ep in epochs[:10]:
                loc.step(ep)
            tic = time.process_time()
            for ep in epochs[10:]:
                loc.step(ep)
            times[label].append(1e3 * (time.process_time() - tic) / (len(epochs) - 10))
    return {"dense_ms": float(np.median(times["dense"])),
            "local_ms": float(np.median(times["local"])), "ranges": len(rs)}


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "(unset)"),
        "load_avg_1min_start": os.getloadavg()[0],
    }
    only = set(filter(None, os.environ.get("COVIS_BENCH_TRACKER_ONLY", "").split(",")))
    parts = {"case2": bench_case2, "case4": bench_case4, "driving": bench_driving,
             "static": bench_static, "speed": bench_speed}
    for name, fn in parts.items():
        if only and name not in only:
            continue
        if name in ("case2", "case4") and not SHARED_DATA.is_dir():
            summary[name] = f"skipped: no data at {SHARED_DATA}"
            continue
        fn(rows, summary)
    summary["load_avg_1min_end"] = os.getloadavg()[0]
    return BenchResult(name="tracker",
                       columns=["task", "value", "unit", "baseline", "ratio", "target", "pass"],
                       rows=rows, summary=summary, protocol=__doc__ or "")
