"""One typed summary of a framework's connectivity, rigidity and CRLB (used by the CLI)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from covis.errors import GraphError
from covis.graph._validate import check_edges, check_positions, check_sigmas
from covis.graph.connectivity import algebraic_connectivity, is_connected
from covis.graph.crlb import DENSE_MAX_NODES as CRLB_DENSE_MAX_NODES
from covis.graph.crlb import crlb_anchor_free, crlb_anchor_free_sparse
from covis.graph.pebble import globally_rigid_from, is_three_connected, pebble_game
from covis.graph.rigidity import (
    DENSE_MAX_NODES,
    certified_by_eigenvalue,
    certified_redundant,
    expected_rank,
    rigidity_eigenvalue,
    rigidity_rank,
)

__all__ = ["CRLB_MAX_NODES", "FrameworkReport", "analyze_framework"]

CRLB_MAX_NODES = 1000
"""Frameworks with more nodes skip the per-node CRLB in :func:`analyze_framework`."""


@dataclass(frozen=True, eq=False)
class FrameworkReport:
    """Connectivity and rigidity of a framework (positions + edges).

    Combinatorial fields (``generically_rigid`` ... ``rigid_components``) are for the plane
    and are None for 3D frameworks. ``crlb_rmse_m`` is the anchor-free per-node bound (m)
    when sigmas were given, else None; ``inf`` entries mean an unobservable motion.
    ``crlb_skipped`` is True (and ``crlb_rmse_m`` None) when sigmas were given but the
    framework has more than ``CRLB_MAX_NODES`` nodes: the per-node bound needs the diagonal
    of a (dN, dN) pseudo-inverse, too costly for a quick report at that size.
    ``rigidity_eigenvalue`` uses W = I and rows p_i - p_j; None for fewer than 2 nodes.
    """

    nodes: tuple[str, ...]
    dim: int
    n_nodes: int
    n_edges: int
    connected: bool
    algebraic_connectivity: float
    rank: int
    expected_rank: int
    infinitesimally_rigid: bool
    rigidity_eigenvalue: float | None
    generically_rigid: bool | None
    redundantly_rigid: bool | None
    globally_rigid: bool | None
    three_connected: bool | None
    rigid_components: tuple[tuple[int, ...], ...] | None
    crlb_rmse_m: npt.NDArray[np.float64] | None
    crlb_skipped: bool = False

    def rigid_component_ids(self) -> list[list[str]] | None:
        if self.rigid_components is None:
            return None
        return [[self.nodes[i] for i in comp] for comp in self.rigid_components]


def analyze_framework(
    positions: npt.ArrayLike,
    edges: npt.ArrayLike,
    *,
    sigmas_m: npt.ArrayLike | None = None,
    nodes: Sequence[str] | None = None,
) -> FrameworkReport:
    """Compute every quantity of :class:`FrameworkReport` for one framework."""
    p = check_positions(positions)
    n, d = p.shape
    e = check_edges(n, edges)
    node_ids = tuple(nodes) if nodes is not None else tuple(str(i) for i in range(n))
    if len(node_ids) != n:
        raise GraphError(f"{len(node_ids)} node ids for {n} positions")
    exp = expected_rank(n, d)
    lam4 = rigidity_eigenvalue(p, e) if n >= 2 else None
    # A clearly positive rigidity eigenvalue certifies the full rank (no SVD).
    if lam4 is not None and n > d + 1 and certified_by_eigenvalue(p, e, lam4):
        rank = exp
    else:
        rank = rigidity_rank(p, e)
    generic: bool | None = None
    redundant: bool | None = None
    global_: bool | None = None
    three: bool | None = None
    comps: tuple[tuple[int, ...], ...] | None = None
    if d == 2:
        three = is_three_connected(n, e)
        if rank == exp and n > DENSE_MAX_NODES and certified_redundant(p, e):
            # Large, infinitesimally rigid at p (so generically rigid: one rigid component)
            # and every edge carries a self-stress (redundantly rigid): no pebble game.
            generic, redundant = True, True
            comps = (tuple(range(n)),)
        else:
            game = pebble_game(n, e, components=True)
            assert game.components is not None
            generic = game.generically_rigid
            redundant = game.redundantly_rigid
            comps = tuple(tuple(c) for c in game.components)
        global_ = globally_rigid_from(n, int(e.shape[0]), redundant, three)
    crlb = None
    skipped = sigmas_m is not None and n > CRLB_MAX_NODES
    if sigmas_m is not None and not skipped:
        s = check_sigmas(sigmas_m, e.shape[0])
        if n > CRLB_DENSE_MAX_NODES and n > d + 1:
            crlb = crlb_anchor_free_sparse(p, e, s, gram_lambda4=lam4)
        else:
            crlb = crlb_anchor_free(p, e, s)
    return FrameworkReport(
        nodes=node_ids,
        dim=d,
        n_nodes=n,
        n_edges=int(e.shape[0]),
        connected=is_connected(n, e),
        algebraic_connectivity=algebraic_connectivity(n, e),
        rank=rank,
        expected_rank=exp,
        infinitesimally_rigid=(n <= 1 or rank == exp),
        rigidity_eigenvalue=lam4,
        generically_rigid=generic,
        redundantly_rigid=redundant,
        globally_rigid=global_,
        three_connected=three,
        rigid_components=comps,
        crlb_rmse_m=crlb,
        crlb_skipped=skipped,
    )
