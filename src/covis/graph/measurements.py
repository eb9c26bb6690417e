"""The ranging graph: node ids, undirected edges with measured ranges and optional sigmas."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from covis.errors import GraphError

__all__ = ["RangeMeasurement", "RangingGraph"]


@dataclass(frozen=True)
class RangeMeasurement:
    """One range between nodes ``a`` and ``b`` (metres), with optional 1-sigma noise."""

    a: str
    b: str
    range_m: float
    sigma_m: float | None = None
    t_s: float = 0.0
    t_ns: int | None = None
    """The stamp as integer nanoseconds when the source has one (``covis.stamps``)."""


@dataclass(frozen=True, eq=False)
class RangingGraph:
    """Undirected simple graph of range measurements.

    ``edges`` is (E, 2) int64 with ``edges[k, 0] < edges[k, 1]`` (indices into ``nodes``),
    ``ranges_m`` (E,) and ``sigmas_m`` (E,) or None when no measurement carried a sigma.
    """

    nodes: tuple[str, ...]
    edges: npt.NDArray[np.int64]
    ranges_m: npt.NDArray[np.float64]
    sigmas_m: npt.NDArray[np.float64] | None
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(self.nodes)})
        if len(self._index) != len(self.nodes):
            raise GraphError("node ids must be unique")

    @classmethod
    def from_measurements(
        cls, measurements: Iterable[RangeMeasurement], nodes: Sequence[str] | None = None
    ) -> RangingGraph:
        """Build the graph; GraphError on self-loop, duplicate pair, unknown node, bad range.

        Without ``nodes`` the node list is the ids in order of first appearance. If only some
        measurements carry a sigma, ``sigmas_m`` is None unless all do.
        """
        meas = list(measurements)
        if nodes is None:
            seen: dict[str, None] = {}
            for m in meas:
                seen.setdefault(m.a)
                seen.setdefault(m.b)
            node_ids = tuple(seen)
        else:
            node_ids = tuple(nodes)
            if len(set(node_ids)) != len(node_ids):
                dups = sorted({n for n in node_ids if node_ids.count(n) > 1})
                raise GraphError(f"duplicate node id(s): {', '.join(dups)}")
        index = {n: i for i, n in enumerate(node_ids)}
        pairs: dict[tuple[int, int], int] = {}
        edges = np.zeros((len(meas), 2), dtype=np.int64)
        ranges = np.zeros(len(meas), dtype=np.float64)
        sigmas = np.zeros(len(meas), dtype=np.float64)
        all_sigma = True
        for k, m in enumerate(meas):
            for end in (m.a, m.b):
                if end not in index:
                    raise GraphError(f"measurement {k} ({m.a!r}, {m.b!r}) names unknown node {end!r}")
            if m.a == m.b:
                raise GraphError(f"measurement {k} is a self-loop on node {m.a!r}")
            i, j = sorted((index[m.a], index[m.b]))
            if (i, j) in pairs:
                raise GraphError(
                    f"measurement {k} duplicates the pair ({m.a!r}, {m.b!r}) "
                    f"(first seen as measurement {pairs[(i, j)]})"
                )
            pairs[(i, j)] = k
            if not math.isfinite(m.range_m) or m.range_m < 0:
                raise GraphError(
                    f"measurement {k} ({m.a!r}, {m.b!r}) has invalid range_m {m.range_m!r}"
                )
            if m.sigma_m is None:
                all_sigma = False
            elif not math.isfinite(m.sigma_m) or m.sigma_m <= 0:
                raise GraphError(
                    f"measurement {k} ({m.a!r}, {m.b!r}) has invalid sigma_m {m.sigma_m!r}"
                )
            else:
                sigmas[k] = m.sigma_m
            edges[k] = (i, j)
            ranges[k] = m.range_m
        return cls(
            nodes=node_ids,
            edges=edges,
            ranges_m=ranges,
            sigmas_m=sigmas if (all_sigma and meas) else None,
        )

    def index(self, node: str) -> int:
        """Index of ``node`` in ``nodes``; GraphError if unknown."""
        try:
            return self._index[node]
        except KeyError:
            raise GraphError(f"unknown node {node!r}") from None

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_edges(self) -> int:
        return int(self.edges.shape[0])
