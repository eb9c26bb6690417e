"""Seeded random frameworks for tests, benchmarks and simulated teams."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from covis.errors import GraphError
from covis.graph.pebble import globally_rigid
from covis.graph.rigidity import is_infinitesimally_rigid

__all__ = ["random_disk_framework"]


def random_disk_framework(
    rng: np.random.Generator,
    n_nodes: int,
    *,
    side_m: float = 20.0,
    degree: int = 6,
    max_tries: int = 1000,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """A globally and infinitesimally rigid disk graph in the plane.

    Nodes are uniform in a ``side_m`` square; every pair closer than the largest
    ``degree``-th nearest-neighbour distance is an edge (so each node has at least
    ``degree`` neighbours). Draws again until the framework is globally rigid (unique
    realization up to a rigid motion) and infinitesimally rigid. Returns (positions (N, 2),
    edges (E, 2) with i < j).
    """
    if n_nodes < 3:
        raise GraphError(f"a rigid disk framework needs at least 3 nodes, got {n_nodes}")
    iu = np.triu_indices(n_nodes, 1)
    for _ in range(max_tries):
        p = rng.uniform(0.0, side_m, (n_nodes, 2))
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
        r = np.sort(d, axis=1)[:, min(degree, n_nodes - 1)].max()
        m = d[iu] <= r
        e = np.stack([iu[0][m], iu[1][m]], 1).astype(np.int64)
        if globally_rigid(n_nodes, e) and is_infinitesimally_rigid(p, e):
            return p, e
    raise GraphError(f"no globally rigid disk framework with {n_nodes} nodes and degree "
                     f"{degree} in {max_tries} draws")
