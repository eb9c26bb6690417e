"""`covis rigidity FILE.json`: connectivity, rigidity and CRLB of one framework."""

from __future__ import annotations

from pathlib import Path

import typer

from covis.cli._app import app
from covis.cli._common import print_json, user_errors
from covis.cli._rigidity_core import FrameworkFile, load_framework, rigidity_document

__all__ = ["FrameworkFile", "load_framework", "rigidity_command"]


@app.command("rigidity")
@user_errors
def rigidity_command(
    file: Path = typer.Argument(..., help="framework JSON file", show_default=False),
) -> None:
    r"""Connectivity, rigidity and Cramer-Rao bound of a framework; prints one JSON object.

    Input: {"dim": 2, "positions": {"id": [x, y], ...}, "edges": [["a", "b"], ...], "sigma_m": 0.1} with dim 2 or 3; sigma is optional, per edge give "sigmas_m": [...] instead.

    Output keys: n_nodes, n_edges, connected, algebraic_connectivity, rank, expected_rank, infinitesimally_rigid, rigidity_eigenvalue (W = I, rows p_i - p_j), generically_rigid, redundantly_rigid, globally_rigid, three_connected, rigid_components (lists of ids), crlb_rmse_m ({id: anchor-free RMSE bound, m}), crlb_total_rmse_m, crlb_skipped.

    The combinatorial fields (generically_rigid, redundantly_rigid, globally_rigid, three_connected, rigid_components) come from the (2,3) pebble game in the plane and are null for dim 3. crlb_rmse_m is null without sigma, and also when the framework is not infinitesimally rigid (the bound is unbounded); above 1000 nodes the per-node bound is skipped (crlb_skipped: true, crlb_rmse_m null).

    Bad input: one line on stderr naming file, field and value; exit status 2.
    """
    print_json(rigidity_document(load_framework(file)))
