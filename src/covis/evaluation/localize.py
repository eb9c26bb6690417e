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
from typing import Any

import numpy as np

from covis.errors import EvaluationError
from covis.evaluation.alignment import align_2d, error_stats
from covis.evaluation.lever_arm import fit_lever_arm_alignment
from covis.io.uwb_replay import ReplayRun
from covis.localization import LocalizerState
from covis.stamps import Elapsed, stamp_ns

__all__ = ["localize_metrics"]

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
    ambiguous: set[str] = set()
    off_prior: set[str] = set()
    # Seconds since the first epoch, from the integer stamps (absolute stamps, 1.7e9 s,
    # lose precision as float differences).
    elapsed = Elapsed()
    since_s = [elapsed.s(stamp_ns(r.t_ns, r.t_s)) for r in results]
    for res, t_rel_s in zip(results, since_s, strict=True):
        off_prior.update(res.offsets_off_prior)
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
            unaligned.extend(np.linalg.norm(est - tru, axis=1).tolist())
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
        "evaluated_epochs": eval_epochs,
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
        metrics["rmse_unaligned_m"] = error_stats(np.array(unaligned)).rmse_m
    metrics["ambiguous_nodes"] = sorted(ambiguous)
    metrics["offsets_off_prior"] = sorted(off_prior)
    if last is not None:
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
