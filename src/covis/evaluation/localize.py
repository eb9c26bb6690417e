"""Scoring a ``covis localize`` replay against the recording's ground truth.

Definitions (what each number in the replay's ``metrics.json`` means): per epoch from
LOCALIZED on, the estimated 2D positions of the nodes with truth (truth interpolated in
time, gaps > 1 s skipped) are rigidly aligned onto the truth (``align_2d``; mirror
allowed until the orientation is known), and ``rmse_m`` / ``median_m`` / ``p90_m`` are
the statistics of the per-node errors over all such epochs (``after_bias_calibration``:
only the epochs after the range-bias self-calibration); ``crlb_rmse_m`` the RMS of the
localizer's own predicted accuracy over the same epochs; ``antenna_frame_truth`` the same
against p + R(yaw) l with a fitted lever arm (``fit_lever_arm_alignment``).
"""

from __future__ import annotations

import logging
import math
from collections import Counter, defaultdict
from typing import Any, Literal

import numpy as np

from covis.errors import EvaluationError
from covis.evaluation.alignment import align_2d, error_stats
from covis.evaluation.lever_arm import fit_lever_arm_alignment
from covis.io.localize_config import LocalizeRunConfig
from covis.io.uwb_replay import ReplayRun, TruthSamples
from covis.localization import LocalizerState
from covis.localization.range_survey import pair_key
from covis.stamps import Elapsed, stamp_ns

__all__ = ["format_survey_yaml", "localize_metrics", "survey_range_offsets"]

log = logging.getLogger(__name__)


#: ``localized_fraction`` counts the epochs from this many seconds after the first one
AVAILABILITY_AFTER_S = 2.0
#: ``antenna_frame_truth.loro_rmse_m`` uses the epochs from this many seconds on
LORO_AFTER_S = 5.0
#: an anchor whose survey is off the ranges' solution by more than this many sigma is named
ANCHOR_DISAGREE_SIGMA = 5.0
_LOCALIZED = (LocalizerState.LOCALIZED, LocalizerState.ORIENTED, LocalizerState.TRACKING)


def _truth_at(samples: list[tuple[int, np.ndarray]], t_ns: int, max_gap_s: float = 0.5
              ) -> np.ndarray | None:
    """The truth sample at ``t_ns``, linearly interpolated between its neighbours (None
    beyond ``max_gap_s`` of the nearest one, or across a gap over ``2 max_gap_s``).  The
    stamps are integer ns and the weights come from their integer differences."""
    if not samples:
        return None
    ts = np.array([s[0] for s in samples], dtype=np.int64)
    gap_ns = round(max_gap_s * 1e9)
    k = int(np.searchsorted(ts, t_ns))
    if k == 0 or k == len(ts):
        j = 0 if k == 0 else len(ts) - 1
        return samples[j][1] if abs(int(ts[j]) - t_ns) <= gap_ns else None
    t1, t2 = int(ts[k - 1]), int(ts[k])
    if t2 - t1 > 2 * gap_ns:
        return None
    w = (t_ns - t1) / (t2 - t1) if t2 > t1 else 0.0
    return np.asarray((1 - w) * samples[k - 1][1] + w * samples[k][1])


def localize_metrics(run: ReplayRun, *, lever_arm: bool = False) -> dict[str, Any]:
    """metrics.json of a replay (JSON-safe: non-finite numbers become None).

    ``lever_arm`` adds the ``antenna_frame_truth`` block (evaluation only).
    """
    results, truth, nodes = run.results, run.truth, run.nodes
    last = results[-1] if results else None
    rej = Counter(run.rejected_ranges)
    if last is not None:
        rej.update(last.rejected_ranges)
    # evaluation against truth
    errs: list[float] = []
    errs_cal: list[float] = []
    crlb_cal: list[float] = []
    per_node_cal: dict[str, list[float]] = defaultdict(list)
    per_node: dict[str, list[float]] = defaultdict(list)
    crlb_sq: list[float] = []
    eval_epochs = 0
    truth_nodes = [n for n in nodes if n in truth]
    lever_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]] = []
    lever_t: list[float] = []
    pair_err_cm: list[float] = []
    unaligned: list[float] = []
    unaligned_node: dict[str, list[float]] = defaultdict(list)
    unaligned_epochs = 0
    ambiguous: set[str] = set()
    off_prior: set[str] = set()
    traded: set[str] = set()
    # Seconds since the first epoch, from the integer stamps (absolute stamps, 1.7e9 s,
    # lose precision as float differences).
    elapsed = Elapsed()
    since_s = [elapsed.s(stamp_ns(r.t_ns, r.t_s)) for r in results]
    for res, t_rel_s in zip(results, since_s, strict=True):
        off_prior.update(res.offsets_off_prior)
        traded.update(res.offset_traded_nodes)
        if res.state is LocalizerState.AMBIGUOUS:
            ambiguous.update(res.ambiguous_nodes)
        if res.state is LocalizerState.WAIT_CONNECTED or res.state is LocalizerState.WAIT_RIGID:
            continue
        names = [n for n in res.positions_xy if n in truth]
        tp = {n: _truth_at(truth[n], stamp_ns(res.t_ns, res.t_s)) for n in names}
        names = [n for n in names if tp[n] is not None]
        if not names:
            continue
        est = np.stack([res.positions_xy[n] for n in names])
        tru = np.stack([np.asarray(tp[n])[:2] for n in names])
        if res.anchored:     # positions in the anchors' (= truth's) frame: no alignment
            e_un = np.linalg.norm(est - tru, axis=1)
            unaligned.extend(e_un.tolist())
            unaligned_epochs += 1
            for n, e in zip(names, e_un, strict=True):
                unaligned_node[n].append(float(e))
        if len(names) >= 2:  # pair-distance errors (no alignment needed)
            iu, ju = np.triu_indices(len(names), 1)
            d_est = np.linalg.norm(est[iu] - est[ju], axis=1)
            d_tru = np.linalg.norm(tru[iu] - tru[ju], axis=1)
            pair_err_cm.extend((100.0 * np.abs(d_est - d_tru)).tolist())
        if len(names) < 3:
            continue
        al = align_2d(est, tru, allow_reflection=res.orientation_rad is None)
        eval_epochs += 1
        if lever_arm:
            e_row = np.full((len(truth_nodes), 2), np.nan)
            t_row = np.full((len(truth_nodes), 2), np.nan)
            y_row = np.full(len(truth_nodes), np.nan)
            for n, pe in zip(names, est, strict=True):
                j = truth_nodes.index(n)
                tpn = np.asarray(tp[n])
                e_row[j], t_row[j] = pe, tpn[:2]
                y_row[j] = math.atan2(tpn[4], tpn[3])
            lever_rows.append((e_row, t_row, y_row, res.orientation_rad is None,
                               res.bias_calibrated))
            lever_t.append(t_rel_s)
        for n, e in zip(names, al.errors_m, strict=True):
            errs.append(float(e))
            per_node[n].append(float(e))
            if res.bias_calibrated:
                errs_cal.append(float(e))
                per_node_cal[n].append(float(e))
        cr = [res.crlb_m[n] for n in names if n in res.crlb_m]
        if len(cr) == len(names):
            crlb_sq.append(float(np.mean(np.square(cr))))
            if res.bias_calibrated:
                crlb_cal.append(crlb_sq[-1])
    metrics: dict[str, Any] = {
        "epochs": len(results),
        # epochs scored against the truth: aligned (>= 3 nodes with truth) or, anchored,
        # unaligned; aligned_epochs counts the first kind alone
        "evaluated_epochs": max(eval_epochs, unaligned_epochs),
        "aligned_epochs": eval_epochs,
        "localized_epochs": sum(1 for r in results if r.positions_xy),
        "states": dict(run.states),
        "rejected_ranges": dict(sorted(rej.items())),
        "missing_nodes": run.missing_nodes,
        "nodes": nodes,
    }
    if errs:
        st = error_stats(np.array(errs))
        metrics.update(rmse_m=st.rmse_m, median_m=st.median_m, p90_m=st.p90_m)
        metrics["per_node_rmse_m"] = {n: float(np.sqrt(np.mean(np.square(v))))
                                      for n, v in sorted(per_node.items())}
    if errs_cal:   # the epochs after the range-bias self-calibration
        metrics["after_bias_calibration"] = {
            "epochs": len(crlb_cal) or None,
            "rmse_m": error_stats(np.array(errs_cal)).rmse_m,
            "per_node_rmse_m": {n: float(np.sqrt(np.mean(np.square(v))))
                                for n, v in sorted(per_node_cal.items())},
            "crlb_rmse_m": float(np.sqrt(np.mean(crlb_cal))) if crlb_cal else None,
        }
    if crlb_sq:
        metrics["crlb_rmse_m"] = float(np.sqrt(np.mean(crlb_sq)))
        if errs:
            metrics["rmse_over_crlb"] = metrics["rmse_m"] / metrics["crlb_rmse_m"]
    if lever_rows:
        metrics["antenna_frame_truth"] = _antenna_frame_block(lever_rows, truth_nodes,
                                                              crlb_sq, crlb_cal)
        late = [r for r, t in zip(lever_rows, lever_t, strict=True) if t >= LORO_AFTER_S]
        if late and "error" not in metrics["antenna_frame_truth"]:
            metrics["antenna_frame_truth"].update(_loro_block(late, truth_nodes))
    after = [r for r, t in zip(results, since_s, strict=True) if t >= AVAILABILITY_AFTER_S]
    metrics["localized_fraction"] = (
        sum(r.state in _LOCALIZED for r in after) / len(after) if after else None)
    if pair_err_cm:
        s50, s75, s90 = np.percentile(np.array(pair_err_cm), [50, 75, 90])
        metrics["pair_error_cm"] = {"s50": float(s50), "s75": float(s75), "s90": float(s90),
                                    "pairs": len(pair_err_cm)}
    if unaligned:
        st_un = error_stats(np.array(unaligned))
        metrics["rmse_unaligned_m"] = st_un.rmse_m
        metrics["unaligned"] = {   # anchored: the anchors' frame is the truth's
            "epochs": unaligned_epochs, "rmse_m": st_un.rmse_m, "median_m": st_un.median_m,
            "p90_m": st_un.p90_m,
            "per_node_rmse_m": {n: float(np.sqrt(np.mean(np.square(v))))
                                for n, v in sorted(unaligned_node.items())}}
    metrics["ambiguous_nodes"] = sorted(ambiguous)
    metrics["offsets_off_prior"] = sorted(off_prior)
    metrics["offset_traded_nodes"] = sorted(traded)
    if last is not None:
        metrics["anchored"] = bool(last.anchored)
        metrics["nlos_rejected"] = last.nlos_rejected
        metrics["anchor_residual_sigma"] = dict(last.anchor_residual_sigma)
        bad = [a for a, v in last.anchor_residual_sigma.items() if v > ANCHOR_DISAGREE_SIGMA]
        if bad:
            log.warning("surveyed anchor(s) %s disagree with the ranges by more than %.0f "
                        "sigma", ", ".join(bad), ANCHOR_DISAGREE_SIGMA)
        metrics["anchors_disagreeing"] = bad
        metrics["sigma_measured_m"] = last.sigma_measured_m
        metrics["range_bias_common_m"] = last.range_bias_common_m
        metrics["range_bias_per_node_m"] = dict(last.range_bias_per_node_m)
        metrics["bias_calibrated"] = last.bias_calibrated
    clean: dict[str, Any] = _finite(metrics)
    return clean


def _antenna_frame_block(rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]],
                         truth_nodes: list[str], crlb_sq: list[float], crlb_cal: list[float]
                         ) -> dict[str, Any]:
    """metrics.json ``antenna_frame_truth``: evaluation against p + R(yaw) l, l fitted.

    Evaluation only (the estimate is not touched); the headline ``rmse_m`` stays the
    body-origin truth.  l is fitted over all evaluated epochs; the after-calibration
    numbers use the same l.
    """
    try:
        ev = fit_lever_arm_alignment(
            np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]),
            np.stack([r[2] for r in rows]), truth_nodes,
            allow_reflection=np.array([r[3] for r in rows]))
    except EvaluationError as exc:   # e.g. all yaws equal: l is not observable
        log.warning("antenna_frame_truth: %s", exc)
        return {"error": str(exc)}
    crlb = float(np.sqrt(np.mean(crlb_sq))) if crlb_sq else None
    block: dict[str, Any] = {
        "note": "evaluation only: truth = mocap origin + R(yaw) lever_arm_m, one body-frame "
                "lever arm fitted jointly with the per-epoch rigid alignments; never fed to "
                "the estimator; the headline rmse_m uses the body-origin truth",
        "lever_arm_m": [float(v) for v in ev.lever_arm_m],
        "rmse_m": ev.rmse_m,
        "per_node_rmse_m": ev.per_node_rmse_m,
        "crlb_rmse_m": crlb,
        "rmse_over_crlb": ev.rmse_m / crlb if crlb else None,
        "heldout_rmse_m": ev.heldout_rmse_m,
        "heldout_lever_arm_m": {n: [float(v) for v in l_m]
                                for n, l_m in ev.heldout_lever_arm_m.items()},
    }
    cal = np.array([r[4] for r in rows])
    if np.any(cal):
        e = ev.errors_m[cal]
        c_cal = float(np.sqrt(np.mean(crlb_cal))) if crlb_cal else None
        r_cal = float(np.sqrt(np.nanmean(e**2)))
        block["after_bias_calibration"] = {
            "rmse_m": r_cal,
            "per_node_rmse_m": {n: float(np.sqrt(np.nanmean(e[:, j] ** 2)))
                                for j, n in enumerate(truth_nodes)
                                if np.any(np.isfinite(e[:, j]))},
            "crlb_rmse_m": c_cal,
            "rmse_over_crlb": r_cal / c_cal if c_cal else None,
        }
    return block


def _loro_block(rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]],
                truth_nodes: list[str]) -> dict[str, Any]:
    """Leave-one-robot-out antenna-frame figures over the epochs after ``LORO_AFTER_S``:
    l fitted on the other robots, the held-out robot's RMSE, RMS over robots; the
    body-frame (l = 0) RMSE of the same epochs beside it."""
    try:
        ev = fit_lever_arm_alignment(
            np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]),
            np.stack([r[2] for r in rows]), truth_nodes,
            allow_reflection=np.array([r[3] for r in rows]))
    except EvaluationError as exc:
        log.warning("antenna_frame_truth.loro_rmse_m: %s", exc)
        return {"loro_error": str(exc)}
    held = list(ev.heldout_rmse_m.values())
    return {
        "loro_after_s": LORO_AFTER_S,
        "loro_rmse_m": float(np.sqrt(np.mean(np.square(held)))) if held else None,
        "rmse_after_s_m": ev.rmse_m,
        "body_rmse_after_s_m": ev.body_rmse_m,
    }


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


# ---------------------------------------------------------------------- offset survey
#: a range is compared with the truth only within this many seconds of a truth sample
SURVEY_MAX_GAP_S = 0.5


def _antenna_track(samples: list[tuple[int, np.ndarray]], antenna_m: tuple[float, float, float]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (T,), antenna positions (T, 3)) of a truth topic: p + R(yaw) l (l applied
    only where the truth has a yaw)."""
    ts = np.array([s[0] for s in samples], dtype=np.int64)
    v = np.stack([np.asarray(s[1], dtype=float) for s in samples])
    c, s = v[:, 3], v[:, 4]
    ok = np.isfinite(c) & np.isfinite(s)
    c, s = np.where(ok, c, 1.0), np.where(ok, s, 0.0)
    lx, ly, lz = antenna_m
    xyz = v[:, :3] + np.stack([c * lx - s * ly, s * lx + c * ly, np.full(len(v), lz)], axis=1)
    return ts, xyz


def _track_at(ts: np.ndarray, xyz: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """Positions (m, 3) at ``t_ns``, linear between truth samples; NaN beyond
    ``SURVEY_MAX_GAP_S`` of the nearest sample."""
    t = (t_ns - ts[0]).astype(float)
    tt = (ts - ts[0]).astype(float)
    out = np.stack([np.interp(t, tt, xyz[:, k]) for k in range(3)], axis=1)
    k = np.clip(np.searchsorted(ts, t_ns), 1, max(len(ts) - 1, 1))
    near = np.minimum(np.abs(t_ns - ts[k - 1]), np.abs(ts[np.minimum(k, len(ts) - 1)] - t_ns))
    out[near > SURVEY_MAX_GAP_S * 1e9] = np.nan
    return out


def survey_range_offsets(ranges: list[tuple[int, str, str, float]], truth: TruthSamples,
                         cfg: LocalizeRunConfig, *, per: Literal["pair", "node"] = "pair"
                         ) -> dict[str, Any]:
    """A range-offset survey from a calibration recording with truth (truth used here only).

    Each range ``(t_ns, a, b, raw)`` is corrected as the localizer corrects it without a
    survey, ``(raw - ranges.offset_m) / ranges.scale``, and compared with the distance of
    the two antennas at its stamp: a node's truth topic (its position plus R(yaw)
    ``antenna_m``; the yaw from the truth), or the surveyed ``position`` of an anchor.
    ``per="pair"``: each pair's offset is the median of its residuals; ``per="node"``: one
    offset per node, the least-squares fit of o_a + o_b to the pair medians (minimum norm
    where the pair graph leaves a direction free, e.g. bipartite).  The sigma is the
    split-half spread: half the RMS over the offsets of (first half - second half of the
    recording), the error of the whole recording's value if the offsets were stable.

    Returns ``{"ranges": {...config keys...}, "pairs": {key: {median_m, mad_sigma_m,
    count, first_half_m, second_half_m}}, "unsurveyed": [nodes without truth or
    position]}``; the ``ranges`` block declares the survey in a config of other recordings
    of the same module set / layout.
    """
    tracks: dict[str, tuple[np.ndarray, np.ndarray] | np.ndarray] = {}
    for n, c in cfg.nodes.items():
        if truth.get(n):
            tracks[n] = _antenna_track(list(truth[n]), c.antenna_m)
        elif c.position is not None:
            tracks[n] = np.asarray(c.position, dtype=float)
    by_pair: dict[tuple[str, str], list[tuple[int, float]]] = defaultdict(list)
    for t_ns, a, b, r in ranges:
        if a != b and a in tracks and b in tracks and math.isfinite(r):
            by_pair[pair_key(a, b)].append((t_ns, r))
    stats: dict[str, dict[str, Any]] = {}
    halves: dict[tuple[str, str], tuple[float, float, float]] = {}
    off, scale = cfg.ranges.offset_m, cfg.ranges.scale
    for (a, b), rows in sorted(by_pair.items()):
        t = np.array([x[0] for x in rows], dtype=np.int64)
        z = (np.array([x[1] for x in rows]) - off) / scale
        pa, pb = (_at(tracks[n], t) for n in (a, b))
        res = z - np.linalg.norm(pa - pb, axis=1)
        keep = np.isfinite(res)
        t, res = t[keep], res[keep]
        if len(res) < 2:
            continue
        order = np.argsort(t, kind="stable")
        first, second = np.array_split(res[order], 2)
        med = float(np.median(res))
        halves[(a, b)] = (med, float(np.median(first)), float(np.median(second)))
        stats[f"{a}-{b}"] = {
            "median_m": med, "count": len(res),
            "mad_sigma_m": float(1.4826 * np.median(np.abs(res - med))),
            "first_half_m": halves[(a, b)][1], "second_half_m": halves[(a, b)][2]}
    if not halves:
        raise EvaluationError("no range could be compared with the truth: the survey needs "
                              "truth topics or surveyed positions at both ends of a pair")
    pairs = sorted(halves)
    h = np.array([halves[p] for p in pairs])        # (pairs, 3): whole, first, second
    block: dict[str, Any]
    if per == "pair":
        spread = h[:, 1] - h[:, 2]
        block = {"pair_offsets_m": {f"{a}-{b}": round(float(v), 4)
                                    for (a, b), v in zip(pairs, h[:, 0], strict=True)},
                 "pair_offsets_sigma_m": round(float(np.sqrt(np.mean(spread**2))) / 2, 4)}
    else:
        nodes = sorted({n for p in pairs for n in p})
        col = {n: k for k, n in enumerate(nodes)}
        A = np.zeros((len(pairs), len(nodes)))
        for r, (a, b) in enumerate(pairs):
            A[r, col[a]] = A[r, col[b]] = 1.0
        sol = np.linalg.lstsq(A, h, rcond=None)[0]   # (nodes, 3)
        spread = sol[:, 1] - sol[:, 2]
        block = {"node_offsets_m": {n: round(float(v), 4)
                                    for n, v in zip(nodes, sol[:, 0], strict=True)},
                 "node_offsets_sigma_m": round(float(np.sqrt(np.mean(spread**2))) / 2, 4)}
        left = h[:, 0] - A @ sol[:, 0]
        for (a, b), v in zip(pairs, left, strict=True):
            stats[f"{a}-{b}"]["after_node_offsets_m"] = float(v)
    return {"ranges": block, "pairs": stats,
            "unsurveyed": sorted(n for n in cfg.nodes if n not in tracks)}


def _at(track: tuple[np.ndarray, np.ndarray] | np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    if isinstance(track, tuple):
        return _track_at(track[0], track[1], t_ns)
    return np.broadcast_to(track, (len(t_ns), 3))


def format_survey_yaml(survey: dict[str, Any], *, source: str) -> str:
    """The survey as a config fragment (``ranges:`` keys), its statistics as comments."""
    import yaml

    lines = [f"# Range-offset survey of {source} (covis localize --survey-offsets).",
             "# A CALIBRATION step: each offset is read off the recording's truth (its truth",
             "# topics / surveyed anchor positions); declare it in the configs of OTHER",
             "# recordings of the same module set / layout (merge into their ranges: block).",
             "# The offsets are the whole offset beyond ranges.offset_m: with them declared,",
             "# the tracker's fixed offset (bias: none, bias_prior_m) or the prior of its",
             "# offset state is 0.",
             "# Per pair: median, robust sigma, ranges, first / second half (m):"]
    for key, s in survey["pairs"].items():
        extra = (f", after node offsets {s['after_node_offsets_m']:+.3f}"
                 if "after_node_offsets_m" in s else "")
        lines.append(f"#   {key}: {s['median_m']:.3f}, {s['mad_sigma_m']:.3f}, {s['count']}, "
                     f"{s['first_half_m']:.3f} / {s['second_half_m']:.3f}{extra}")
    if survey["unsurveyed"]:
        lines.append("# not surveyed (no truth topic, no position): "
                     + ", ".join(survey["unsurveyed"]))
    return "\n".join(lines) + "\n" + yaml.safe_dump({"ranges": survey["ranges"]},
                                                   sort_keys=False)
