"""The range tracker behind the localizer contract: ``step(LocalizationEpoch) -> LocalizationResult``.

:class:`TrackerLocalizer` feeds each epoch's ranges to a
:class:`~covis.localization.tracker.RangeTracker` at their own stamps (integer
nanoseconds), sets the headings of nodes whose odometry yaw is known in the anchor frame,
and reports the tracker's estimate at the epoch's time in the
:class:`~covis.localization.types.LocalizationResult` the mission and the writers read:
per-node 1-sigma, the output frame of each node (``antenna`` or ``body``), the AMBIGUOUS /
INCONSISTENT states with their nodes, and the graph health of the window's pairs from one
:class:`~covis.graph.health.HealthAnalyzer`.

With at least three non-collinear anchors the positions are in the anchors' frame
(``anchored``); otherwise they are in the tracker's own gauge (an evaluation aligns them).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from covis.graph.health import HealthAnalyzer
from covis.localization.range_survey import RangeSurvey
from covis.localization.tracker import (
    RangeTracker,
    TrackerConfig,
    TrackerEstimate,
    TrackerNode,
    TrackerState,
)
from covis.localization.types import (
    HealthRecord,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerState,
)
from covis.rotations import wxyz_to_yaw
from covis.stamps import stamp_ns

__all__ = ["TrackerLocalizer", "anchors_span_plane"]

_STATE = {
    TrackerState.WAIT_CONNECTED: LocalizerState.WAIT_CONNECTED,
    TrackerState.WAIT_RIGID: LocalizerState.WAIT_RIGID,
    TrackerState.AMBIGUOUS: LocalizerState.AMBIGUOUS,
    TrackerState.INCONSISTENT: LocalizerState.INCONSISTENT,
    TrackerState.LOCALIZED: LocalizerState.LOCALIZED,
}


def anchors_span_plane(anchors_xy: Sequence[Sequence[float]]) -> bool:
    """Three or more anchors whose second principal spread is at least 5 cm (a frame)."""
    a = np.asarray(anchors_xy, dtype=float).reshape(-1, 2)
    return len(a) >= 3 and bool(
        np.linalg.svd(a - a.mean(axis=0), compute_uv=False)[1] >= 0.05)


class TrackerLocalizer:
    """Range tracker adapter with the :class:`CollaborativeLocalizer` ``step`` contract.

    ``heading_yaw_offsets_rad``: for nodes whose odometry/VIO orientation is known in the
    anchor frame up to a constant yaw, that yaw (``heading_sigmas_rad`` its 1-sigma);
    their heading is then fed to the tracker (antenna lever arm applied, body-origin
    output).  Other nodes' outputs are their
    antenna positions.  Raw ranges are corrected to ``(r - range_offset_m) / range_scale``
    (an external calibration; the tracker's own bias states come on top); ranges beyond
    ``max_range_m`` are rejected.  A declared offset ``survey`` is subtracted from each
    range too, ``(r - range_offset_m) / range_scale - survey.offset_m(a, b)``, and the
    variance it leaves per pair goes to the tracker
    (:meth:`~covis.localization.tracker.RangeTracker.set_pair_offset_variance`).
    """

    def __init__(self, nodes: Sequence[TrackerNode], config: TrackerConfig | None = None, *,
                 heading_yaw_offsets_rad: Mapping[str, float] | None = None,
                 heading_sigmas_rad: Mapping[str, float] | None = None,
                 range_offset_m: float = 0.0, range_scale: float = 1.0,
                 max_range_m: float = math.inf, survey: RangeSurvey | None = None) -> None:
        self.tracker = RangeTracker(nodes, config)
        self._survey = survey if survey else None
        if self._survey is not None:
            names = [n.name for n in nodes]
            self.tracker.set_pair_offset_variance(
                {(a, b): self._survey.pair_variance(a, b)
                 for k, a in enumerate(names) for b in names[k + 1:]})
        self._offset_m, self._scale, self._max_range_m = range_offset_m, range_scale, max_range_m
        self.nodes = tuple(n.name for n in nodes)
        self._heading_off = dict(heading_yaw_offsets_rad or {})
        self._heading_sigma = dict(heading_sigmas_rad or {})
        self._health = HealthAnalyzer()
        self._state = LocalizerState.WAIT_CONNECTED
        self._rejected: Counter[str] = Counter()
        self._last_t_ns: int | None = None
        self._last_t_s = 0.0
        self.anchored = anchors_span_plane(
            [n.position_xyz[:2] for n in nodes if n.position_xyz is not None])

    @property
    def state(self) -> LocalizerState:
        return self._state

    def step(self, epoch: LocalizationEpoch) -> LocalizationResult:
        """Feed the epoch's ranges at their own stamps; the estimate at the epoch's time."""
        t_ns = stamp_ns(epoch.t_ns, epoch.t_s)
        t_s = float(epoch.t_s)
        if self._last_t_ns is not None and t_ns < self._last_t_ns:
            t_ns = self._last_t_ns   # an epoch from the past: report at the latest time
            t_s = self._last_t_s
        for name, s in epoch.vio.items():
            off = self._heading_off.get(name)
            if off is not None and name in self.tracker.index:
                self.tracker.set_heading(name, off + wxyz_to_yaw(np.asarray(s.orientation_wxyz)),
                                         self._heading_sigma.get(name, 0.0))
        index = self.tracker.index
        t_l: list[int] = []
        a_l: list[int] = []
        b_l: list[int] = []
        r_l: list[float] = []
        for m in epoch.ranges:
            r = float(m.range_m)
            if m.a not in index or m.b not in index:
                self._rejected["unknown_node"] += 1
                continue
            if m.a == m.b:
                self._rejected["self_loop"] += 1
                continue
            if not math.isfinite(r):
                self._rejected["non_finite"] += 1
                continue
            if r > self._max_range_m:
                self._rejected["beyond_max"] += 1
                continue
            r = (r - self._offset_m) / self._scale
            if self._survey is not None:
                r -= self._survey.offset_m(m.a, m.b)
            if r <= 0.0:
                self._rejected["non_positive"] += 1
                continue
            t_m = t_ns if m.t_ns is None and not m.t_s else stamp_ns(m.t_ns, m.t_s)
            t_l.append(min(t_m, t_ns))
            a_l.append(index[m.a])
            b_l.append(index[m.b])
            r_l.append(r)
        # in stamp order (a stable sort, as of RangeSamples by stamp)
        order = np.argsort(np.array(t_l, dtype=np.int64), kind="stable")
        self.tracker.add_range_arrays(np.array(t_l, dtype=np.int64)[order],
                                      np.array(a_l, dtype=np.int64)[order],
                                      np.array(b_l, dtype=np.int64)[order],
                                      np.array(r_l, dtype=float)[order])
        est = self.tracker.estimate(t_ns)
        self._state = _STATE[est.state]
        self._last_t_ns, self._last_t_s = t_ns, t_s
        return replace(self._result(t_s, est), t_ns=t_ns)

    # ---------------------------------------------------------------------- output
    def _health_record(self, t_s: float, est: TrackerEstimate, state: LocalizerState
                       ) -> tuple[HealthRecord, dict[str, float]]:
        """Graph health of the window's pairs (anchor pairs joined: their distances are
        surveyed) at the estimate, and the per-node single-epoch anchor-free CRLB of that
        graph at the tracker's range sigma (the library's quantities, one analyzer)."""
        # the pairs (i < j) as codes i N + j: sorted and unique like the pairs themselves
        size = len(self.nodes)
        anchors = np.flatnonzero(self.tracker.anchor)
        ai, aj = np.triu_indices(len(anchors), 1)
        pairs = self.tracker.window_pair_array()
        codes = np.unique(np.concatenate([pairs[:, 0] * size + pairs[:, 1],
                                          anchors[ai] * size + anchors[aj]]))
        ends = np.stack([codes // size, codes % size], axis=1)
        used_arr, inv = np.unique(ends, return_inverse=True)
        used = used_arr.tolist()
        n = len(used)
        edges = inv.reshape(-1, 2).astype(np.int64)
        h = self._health
        connected = n >= 2 and h.is_connected(n, edges)
        lam2 = h.algebraic_connectivity(n, edges) if n >= 2 else 0.0
        lam4, inf_rigid = 0.0, False
        crlb: float | None = None
        per_node: dict[str, float] = {}
        if est.positions_xy and n >= 3 and len(edges):
            pos = np.stack([est.positions_xy[self.nodes[i]] for i in used])
            lam4 = h.rigidity_eigenvalue(pos, edges)
            inf_rigid = h.is_infinitesimally_rigid(pos, edges)
            sigma = float(est.range_sigma_m)
            if inf_rigid and math.isfinite(sigma) and sigma > 0:
                per = h.crlb_anchor_free(pos, edges, np.full(len(edges), sigma))
                if np.all(np.isfinite(per)):
                    crlb = float(np.sqrt(np.mean(per**2)))
                    per_node = {self.nodes[i]: float(v) for i, v in zip(used, per, strict=True)}
        record = HealthRecord(t_s, n, len(edges), bool(connected), float(lam2), float(lam4),
                              bool(inf_rigid), state, crlb)
        return record, per_node

    def _result(self, t_s: float, est: TrackerEstimate) -> LocalizationResult:
        state = self._state
        health, crlb_nodes = self._health_record(t_s, est, state)
        bias = est.range_bias_m
        common = float(bias.get("common", 0.0)) if bias else 0.0
        per_node = {k: float(v) for k, v in bias.items() if k in self.nodes}
        sig = {k: np.asarray(v, dtype=float).copy() for k, v in est.sigma_xy_m.items()}
        return LocalizationResult(
            t_s=t_s, state=state, health=health,
            positions_xy={k: np.asarray(v, dtype=float).copy()
                          for k, v in est.positions_xy.items()},
            poses={}, orientation_rad=0.0 if self.anchored else None,
            mirrored=False if self.anchored else None,
            rejected_ranges={**self._rejected, **({"nlos_gated": est.nlos_rejected}
                                                  if est.nlos_rejected else {})},
            sigma_measured_m=float(est.range_sigma_m),
            crlb_m=crlb_nodes,
            range_bias_common_m=common, range_bias_per_node_m=per_node,
            bias_calibrated=self.tracker.cfg.bias != "none",
            sigma_xy_m=sig, frame=dict(est.frame), anchored=self.anchored,
            ambiguous_nodes=tuple(est.ambiguous_nodes),
            inconsistent_nodes=tuple(est.inconsistent_nodes),
            offsets_off_prior=tuple(est.offsets_off_prior),
            offset_traded_nodes=tuple(est.offset_traded_nodes),
            nlos_rejected=int(est.nlos_rejected),
            anchor_residual_sigma=dict(est.anchor_residual_sigma),
        )
