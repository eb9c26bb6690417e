"""Realization and health stage of Algorithm 1: positions in the gauge frame, each epoch.

From the smoothed pair ranges of the active nodes: connectivity, generic rigidity, the
realization (warm-started Gauss-Newton, or a cold solve with the previous mirror kept),
the rigidity eigenvalue, infinitesimal rigidity and the anchor-free CRLB.  All graph
health comes from one :class:`~covis.graph.health.HealthAnalyzer` (incremental, the
library functions' values), so the per-epoch cost does not grow with the history.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from covis.errors import LocalizationError
from covis.graph.health import HealthAnalyzer
from covis.localization.config import LocalizerConfig
from covis.localization.realization import realize, realize_scipy
from covis.localization.smoothing import EdgeEstimate
from covis.localization.types import HealthRecord, LocalizerState

__all__ = ["AcceptedRealization", "GaugeEstimate"]

_S = LocalizerState
Edge = tuple[int, int]


@dataclass(frozen=True, eq=False)
class AcceptedRealization:
    """The pair ranges a newly accepted realization was solved from (for the bias stage)."""

    keys: list[Edge]
    ranges_m: np.ndarray


class GaugeEstimate:
    """The gauge-frame realization of one team and its health, epoch by epoch."""

    def __init__(self, nodes: Sequence[str], origin: str, axis: str, config: LocalizerConfig
                 ) -> None:
        self.nodes = tuple(nodes)
        self.config = config
        self._idx = {n: k for k, n in enumerate(self.nodes)}
        self._origin, self._axis = self._idx[origin], self._idx[axis]
        self.health = HealthAnalyzer()
        self.positions_xy: dict[int, np.ndarray] = {}   # gauge frame, by node index
        self.localized = False
        self.sigma_measured_m: float | None = None
        self.crlb_nodes_m: dict[str, float] = {}

    def update(self, t: float, active: list[int], est: Mapping[Edge, EdgeEstimate],
               sigma_of: Callable[[Edge], float], oriented: bool
               ) -> tuple[LocalizerState, HealthRecord, AcceptedRealization | None]:
        """Realize the active nodes from the smoothed ranges; the state and health record.

        The third item is set when a fresh realization was accepted (rigid, not held)."""
        sub = {n: k for k, n in enumerate(active)}
        keys = [e for e in est if e[0] in sub and e[1] in sub]
        edges = np.array([[sub[i], sub[j]] for i, j in keys], dtype=np.int64).reshape(-1, 2)
        ranges = np.array([est[e].range_m for e in keys], dtype=float)
        sigmas = np.array([sigma_of(e) for e in keys])
        n = len(active)
        h = self.health
        connected = n >= 2 and h.is_connected(n, edges)
        lam2 = h.algebraic_connectivity(n, edges) if n >= 2 else 0.0
        gauge_ok = self._origin in sub and self._axis in sub
        generic = connected and gauge_ok and n >= 3 and h.generically_rigid(n, edges)
        pos: np.ndarray | None = None
        if generic:
            pos = self._realize(active, sub, edges, ranges, sigmas)
        held = pos is None
        if held and self.positions_xy and all(k in self.positions_xy for k in active):
            pos = np.stack([self.positions_xy[k] for k in active])
        lam4, inf_rigid = 0.0, False
        if pos is not None and len(edges) and n >= 3:
            lam4 = h.rigidity_eigenvalue(pos, edges)
            inf_rigid = h.is_infinitesimally_rigid(pos, edges)
        rigid = generic and inf_rigid and lam4 > self.config.realization.rigidity_threshold
        crlb: float | None = None
        if rigid and pos is not None:
            per = h.crlb_anchor_free(pos, edges, self._crlb_sigmas(sigmas))
            if np.all(np.isfinite(per)):
                crlb = float(np.sqrt(np.mean(per**2)))
                self.crlb_nodes_m = {self.nodes[k]: float(v)
                                     for k, v in zip(active, per, strict=True)}
        accepted: AcceptedRealization | None = None
        if rigid and pos is not None and not held:
            self.positions_xy = {k: pos[r] for r, k in enumerate(active)}
            self.localized = True
            accepted = AcceptedRealization(keys, ranges)
            state = _S.TRACKING if oriented else _S.LOCALIZED
        elif self.localized:
            state = _S.DEGRADED
        else:
            state = _S.WAIT_CONNECTED if not (connected and gauge_ok) else _S.WAIT_RIGID
        if not rigid:
            self.crlb_nodes_m = {}
        health = HealthRecord(t, n, len(edges), bool(connected), float(lam2), float(lam4),
                              bool(inf_rigid), state, crlb)
        return state, health, accepted

    def replace(self, nodes: list[int], positions_xy: np.ndarray) -> None:
        """Take a re-solved realization (bias calibration), keeping the current mirror."""
        if self.is_mirror_of(positions_xy, nodes):
            positions_xy = positions_xy * np.array([1.0, -1.0])
        self.positions_xy = {k: positions_xy[r] for r, k in enumerate(nodes)}
        self.sigma_measured_m = None  # re-measure on the calibrated ranges

    def is_mirror_of(self, p: np.ndarray, nodes: list[int]) -> bool:
        """Is ``p`` (rows for ``nodes``) closer to the mirror of the current estimate?"""
        prev = np.stack([self.positions_xy[k] for k in nodes])
        return bool(np.sum((p * [1, -1] - prev) ** 2) < np.sum((p - prev) ** 2))

    def _crlb_sigmas(self, sigmas: np.ndarray) -> np.ndarray:
        """Relative weights of the edges, scaled to the sigma measured from the residuals."""
        if self.sigma_measured_m is None:
            return sigmas
        return sigmas * (self.sigma_measured_m / float(np.median(sigmas)))

    def _realize(self, active: list[int], sub: dict[int, int], edges: np.ndarray,
                 ranges: np.ndarray, sigmas: np.ndarray) -> np.ndarray | None:
        cfg = self.config.realization
        n = len(active)
        o, a = sub[self._origin], sub[self._axis]
        warm = bool(self.positions_xy) and all(k in self.positions_xy for k in active)
        try:
            if warm:
                init = np.stack([self.positions_xy[k] for k in active])
                res = realize(n, edges, ranges, sigmas, o, a, init_xy=init, huber_m=cfg.huber_m,
                              max_iterations=cfg.max_iterations, tolerance_m=cfg.tolerance_m)
            elif cfg.cold_solver == "scipy":
                res = realize_scipy(n, edges, ranges, sigmas, o, a, huber_m=cfg.huber_m,
                                    max_nfev=cfg.cold_max_nfev)
            else:
                res = realize(n, edges, ranges, sigmas, o, a, huber_m=cfg.huber_m,
                              max_iterations=cfg.cold_max_nfev, tolerance_m=cfg.tolerance_m)
        except LocalizationError:
            return None
        p = res.positions_xy
        if not warm and self.positions_xy:
            p = self._keep_mirror(active, p)
        if res.sigma_hat_m is not None and math.isfinite(res.sigma_hat_m):
            e = cfg.sigma_ema
            self.sigma_measured_m = (res.sigma_hat_m if self.sigma_measured_m is None
                                     else (1 - e) * self.sigma_measured_m + e * res.sigma_hat_m)
        return np.asarray(p)

    def _keep_mirror(self, active: list[int], p: np.ndarray) -> np.ndarray:
        """A cold solve may come out mirrored: keep the mirror of the previous estimate."""
        common = [r for r, k in enumerate(active) if k in self.positions_xy]
        if len(common) < 3:
            return p
        prev = np.stack([self.positions_xy[active[r]] for r in common])
        flip = np.asarray(p * np.array([1.0, -1.0]))
        if np.sum((flip[common] - prev) ** 2) < np.sum((p[common] - prev) ** 2):
            return flip
        return p
