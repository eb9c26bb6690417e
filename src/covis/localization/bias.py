"""Constant UWB range biases: the values in force and their self-calibration (Algorithm 1).

``RangeBiases`` holds the common, per-node and per-edge biases subtracted from every
range (``correct``), collects snapshots of the smoothed ranges and positions during the
first ``calibration_s`` after LOCALIZED, and once it has them solves the biases jointly
with the positions of every snapshot (``calibrate_biases``).  The localizer moves its
range filters and its estimate onto the result.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from covis.errors import LocalizationError
from covis.localization.config import BiasConfig
from covis.localization.range_survey import parse_pair_key
from covis.localization.realization import calibrate_biases

__all__ = ["BiasUpdate", "RangeBiases"]

Edge = tuple[int, int]


@dataclass(frozen=True)
class BiasUpdate:
    """One calibration's result: the bias added per filtered edge and the positions."""

    nodes: list[int]                 # node indices of the calibrated estimate
    positions_xy: np.ndarray         # (len(nodes), 2) gauge frame, last snapshot
    shift_m: Callable[[Edge], float]  # bias added on an edge (its filter moves by minus it)
    common_m: float
    per_node_m: np.ndarray           # (all nodes,)


class RangeBiases:
    """The biases in force and the snapshots that calibrate them."""

    def __init__(self, config: BiasConfig, nodes: Sequence[str]) -> None:
        self.config = config
        self.node_m = np.array([config.per_node_m.get(n, 0.0) for n in nodes], dtype=float)
        self.common_m = 0.0
        idx = {n: k for k, n in enumerate(nodes)}
        self.edge_m: dict[Edge, float] = {}
        for key, v in config.per_pair_m.items():
            try:
                a, b = parse_pair_key(key, nodes)
            except ValueError as exc:
                raise LocalizationError(f"bias.per_pair_m: pair {key!r}: {exc}") from None
            i, j = sorted((idx[a], idx[b]))
            self.edge_m[(i, j)] = self.edge_m.get((i, j), 0.0) + float(v)
        self.calibrated = config.mode == "none"
        self.t0: float | None = None
        self.snapshots: list[tuple[dict[Edge, float], dict[int, np.ndarray]]] = []

    def correct(self, range_m: float, i: int, j: int) -> float:
        """A range (offset and scale already removed) minus the biases of its edge."""
        return float(range_m - self.common_m - self.node_m[i] - self.node_m[j]
                     - self.edge_m.get((min(i, j), max(i, j)), 0.0))

    def localized(self, t: float, keys: list[Edge], ranges: np.ndarray,
                  positions: dict[int, np.ndarray]) -> None:
        """A new rigid estimate at ``t``: start the window, take a snapshot when due."""
        if self.t0 is None:
            self.t0 = t
        if self.calibrated:
            return
        b = self.config
        due = self.t0 + b.calibration_s * (len(self.snapshots) + 1) / b.snapshots
        if t + 1e-9 >= due and len(self.snapshots) < b.snapshots:
            self.snapshots.append((dict(zip(keys, ranges.tolist(), strict=True)),
                                   dict(positions)))

    def ready(self) -> bool:
        return not self.calibrated and len(self.snapshots) >= self.config.snapshots

    def calibrate(self, sigma_of: Callable[[Edge], float], origin: int, axis: int, *,
                  huber_m: float) -> BiasUpdate:
        """Solve the biases on the snapshots (once; ``LocalizationError`` / ``ValueError``
        propagate, the calibration is then not retried) and add them to those in force."""
        self.calibrated = True
        b = self.config
        nodes = sorted(set().union(*(s[1].keys() for s in self.snapshots)))
        sub = {k: r for r, k in enumerate(nodes)}
        keys = sorted(set().union(*(s[0].keys() for s in self.snapshots)))
        keys = [e for e in keys if e[0] in sub and e[1] in sub]
        edges = np.array([[sub[i], sub[j]] for i, j in keys], dtype=np.int64)
        rr = np.array([[s[0].get(e, np.nan) for e in keys] for s in self.snapshots])
        init = np.stack([np.stack([s[1].get(k, np.zeros(2)) for k in nodes])
                         for s in self.snapshots])
        sig = np.array([sigma_of(e) for e in keys])
        cal = calibrate_biases(len(nodes), edges, rr, sig, sub[origin], sub[axis],
                               init_xy=init, mode=b.mode, prior_sigma_m=b.prior_sigma_m,
                               huber_m=huber_m)
        per_node = np.zeros(len(self.node_m))
        per_node[nodes] = cal.per_node_m
        per_edge: dict[Edge, float] = {}
        if cal.per_edge_m is not None:
            per_edge = {e: float(v) for e, v in zip(keys, cal.per_edge_m, strict=True)}
        common = float(cal.common_m)

        def shift(e: Edge) -> float:
            i, j = e
            return float(common + per_node[i] + per_node[j] + per_edge.get(e, 0.0))

        for e, v in per_edge.items():
            self.edge_m[e] = self.edge_m.get(e, 0.0) + v
        self.common_m += cal.common_m
        self.node_m = self.node_m + per_node
        return BiasUpdate(nodes, np.asarray(cal.positions_xy[-1]), shift, common, per_node)
