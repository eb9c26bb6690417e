"""Range ingestion stage of Algorithm 1: correct, project, gate and smooth each range.

Every incoming range is validated, corrected for the configured offset/scale and the
calibrated biases, projected onto the plane with the two antenna heights
(:func:`~covis.localization.projection.project_ranges`) and fed to its pair's filter
(:class:`~covis.localization.smoothing.RangeSmoother`); between ranges the filters are
predicted with the robots' VIO displacements.  Rejections are counted by reason.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from covis.localization.bias import RangeBiases
from covis.localization.config import LocalizerConfig
from covis.localization.projection import project_ranges
from covis.localization.smoothing import EdgeEstimate, RangeSmoother, RejectReason, validate_range
from covis.localization.vio_altitude import VioDelta

__all__ = ["RangeIngest"]

Edge = tuple[int, int]


class RangeIngest:
    """The per-pair range filters of one team (node indices in ``nodes`` order)."""

    def __init__(self, nodes: Sequence[str], config: LocalizerConfig, bias: RangeBiases
                 ) -> None:
        self.nodes = tuple(nodes)
        self.config = config
        self.bias = bias
        self._idx = {n: k for k, n in enumerate(self.nodes)}
        self.smoother = RangeSmoother(config.smoothing)
        self.rejected: Counter[str] = Counter()
        self._sigma_xy: dict[Edge, float] = {}
        self._seen: set[int] = set()

    def correct(self, range_m: float, i: int, j: int) -> float:
        """A raw range with the configured offset/scale and the calibrated biases removed."""
        return self.bias.correct(
            (range_m - self.config.range_offset_m) / self.config.range_scale, i, j)

    def sigma_xy_m(self, edge: Edge) -> float:
        """The planar sigma of the pair's last accepted range (the config's sigma before)."""
        return self._sigma_xy.get(edge, self.config.smoothing.range_sigma_m)

    def active_nodes(self) -> list[int]:
        """Indices of the nodes that have had an accepted range, ascending."""
        return sorted(self._seen)

    def estimates(self, t: float) -> dict[Edge, EdgeEstimate]:
        return self.smoother.estimates(t)

    def predict(self, t: float, deltas: Mapping[str, VioDelta],
                positions_xy: Mapping[int, np.ndarray],
                common: Callable[[np.ndarray], np.ndarray]) -> None:
        """Predict every pair's filter to ``t`` with the VIO displacements: along the pair's
        direction when both are in the common frame, else only their magnitude bounds it."""
        vs = self.config.smoothing.vio_sigma_m
        for i, j in self.smoother.keys():
            ni, nj = self.nodes[i], self.nodes[j]
            di, dj = deltas.get(ni), deltas.get(nj)
            if di is None and dj is None:
                self.smoother.predict((i, j), t)
                continue
            zero = VioDelta(np.zeros(2), True)
            di, dj = di or zero, dj or zero
            var = vs**2 * ((ni in deltas) + (nj in deltas))
            if di.in_common_frame and dj.in_common_frame and i in positions_xy \
                    and j in positions_xy:
                u = common(positions_xy[i]) - common(positions_xy[j])
                u /= max(float(np.linalg.norm(u)), 1e-9)
                self.smoother.predict((i, j), t, float(u @ (di.xy_m - dj.xy_m)), var)
            else:  # direction unknown: only the magnitude bounds the change
                mag = float(np.linalg.norm(di.xy_m) + np.linalg.norm(dj.xy_m))
                self.smoother.predict((i, j), t, 0.0, var + mag**2 / 3.0)

    def ingest(self, t: float, ranges: Sequence[object], heights_m: Mapping[str, float]
               ) -> None:
        """Validate, correct, project and filter each range of the epoch."""
        cfg = self.config
        for m in ranges:
            a, b = str(getattr(m, "a", "")), str(getattr(m, "b", ""))
            if a not in self._idx or b not in self._idx:
                self.rejected[RejectReason.UNKNOWN_NODE.value] += 1
                continue
            if a == b:
                self.rejected[RejectReason.SELF_LOOP.value] += 1
                continue
            z = float(getattr(m, "range_m", math.nan))
            bad = validate_range(z, cfg.smoothing.max_range_m)
            if bad is not None:
                self.rejected[bad.value] += 1
                continue
            i, j = sorted((self._idx[a], self._idx[b]))
            zc = self.correct(z, i, j)
            if zc <= 0:
                self.rejected[RejectReason.NON_POSITIVE.value] += 1
                continue
            dh = heights_m.get(self.nodes[i], 0.0) - heights_m.get(self.nodes[j], 0.0)
            sig = getattr(m, "sigma_m", None) or cfg.smoothing.range_sigma_m
            pr = project_ranges(np.array([zc]), np.array([dh]), sig,
                                ill_conditioned_ratio=cfg.projection.ill_conditioned_ratio)
            if pr.ill_conditioned[0] and cfg.projection.drop_ill_conditioned:
                self.rejected[RejectReason.ILL_CONDITIONED.value] += 1
                continue
            t_m = float(getattr(m, "t_s", 0.0))   # unstamped (no t_ns, t_s 0): the epoch's
            t_m = t if getattr(m, "t_ns", None) is None and not t_m else t_m
            reason = self.smoother.update((i, j), t_m, float(pr.d_xy_m[0]),
                                          float(min(pr.sigma_xy_m[0], 10 * sig)))
            if reason is not None:
                self.rejected[reason.value] += 1
                continue
            self._sigma_xy[(i, j)] = float(min(pr.sigma_xy_m[0], 10 * sig))
            self._seen.update((i, j))

    def shift_filters(self, shift_m: Callable[[Edge], float]) -> None:
        """Move every pair's filter by ``-shift_m(edge)`` (onto newly calibrated biases)."""
        for e in self.smoother.keys():
            self.smoother.shift(e, -shift_m(e))
