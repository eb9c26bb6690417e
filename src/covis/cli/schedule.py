"""`covis schedule FRAMEWORK.json --budget N --rate HZ|auto`: which pairs to range per cycle."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer

from covis.cli._app import app
from covis.cli._common import print_json, user_errors
from covis.errors import GraphError, InputError

RANDOM_DRAWS = 100
"""Random cycles drawn to estimate how often a random cycle is rigid at all (20 above
``RANDOM_DRAWS_MAX_NODES`` nodes, where each draw's bound costs more)."""
RANDOM_DRAWS_MAX_NODES = 100
MAX_PAIRS_PER_CYCLE = 10_000
"""Largest cycle (budget / rate exchanges) planned: at about a millisecond per UWB
two-way exchange such a cycle already lasts 10 s (and its JSON lists every exchange)."""


def _quality(q: Any) -> dict[str, Any]:
    return {"rigidity_eigenvalue": q.rigidity_eigenvalue, "crlb_team_rmse_m": q.crlb_team_rmse_m,
            "infinitesimally_rigid": q.infinitesimally_rigid}


def _pair(nodes: tuple[str, ...], edges: Any, k: int) -> list[str]:
    return [nodes[int(edges[k, 0])], nodes[int(edges[k, 1])]]


def _summary(worst: Any, second: Any) -> dict[str, Any]:
    return {
        "rigidity_eigenvalue": {"one_cycle": worst.rigidity_eigenvalue,
                                "one_second": second.rigidity_eigenvalue},
        "crlb_team_rmse_m": {"one_cycle": worst.crlb_team_rmse_m,
                             "one_second": second.crlb_team_rmse_m},
        "every_cycle_rigid": worst.infinitesimally_rigid,
    }


@app.command("schedule")
@user_errors
def schedule_command(
    file: Path = typer.Argument(..., help="framework JSON file (as for covis rigidity)",
                                show_default=False),
    budget: float = typer.Option(..., "--budget", help="ranging exchanges per second (air time)",
                                 show_default=False),
    rate: str = typer.Option(..., "--rate", help="localization cycles per second, or auto",
                             show_default=False),
    seed: int = typer.Option(0, "--seed", min=0,
                            help="seed of the random comparison schedules (>= 0)"),
) -> None:
    r"""Rigidity-aware UWB ranging schedule under an air-time budget; prints one JSON object.

    FRAMEWORK.json as for covis rigidity (dim 2 or 3): positions = the current estimate, edges = the pairs within radio range (the candidates), sigma_m or sigmas_m required.

    Each cycle ranges at most budget/rate pairs (repeats allowed) and its graph is rigid; the cycles of one second are chosen together (A-optimal: the CRLB of the accumulated Fisher information) and repeat every second. --rate auto picks the highest rate (0.1 Hz steps) at which a cycle holds the 2N - 3 pairs (3N - 6 in space) of a rigid graph.

    Output keys: rate_hz, budget_ranges_per_s, pairs_per_cycle, ranges_per_s (rate_hz x pairs_per_cycle: the air time used, <= budget), cycles_per_second (the distinct cycles used in turn: the rate rounded up, so at a non-integer rate the last listed cycle runs only partly within each second), cycle (the first cycle, [[a, b], ...]), cycles (every cycle of one second), rigidity_eigenvalue and crlb_team_rmse_m ({one_cycle: worst cycle, one_second}), every_cycle_rigid, and the same for round_robin (every candidate pair in turn) and random (uniform random pairs, seeded; plus rigid_fraction and median_rigid_crlb_team_rmse_m over 100 draws of one cycle, 20 above 100 nodes). rigidity_eigenvalue weighs each pair by its number of exchanges (rows p_i - p_j); crlb_team_rmse_m is the RMS over nodes of the anchor-free bound (null when unbounded).

    A cycle holds at most 10000 exchanges (budget/rate).

    Bad input: one line on stderr naming file, field and value; exit status 2.
    """
    import numpy as np

    from covis.cli.rigidity import load_framework
    from covis.graph.schedule import (
        auto_rate_hz,
        counts_of,
        cycle_quality,
        cycles_per_second,
        plan_schedule,
        random_cycles,
        round_robin_cycles,
        schedule_quality,
    )

    src = str(file)
    if not (math.isfinite(budget) and budget > 0):
        raise InputError(f"must be a finite number > 0, got {budget!r}", field="--budget")
    fw = load_framework(file)
    if fw.sigmas_m is None:
        raise InputError("missing: the schedule weighs pairs by their range sigma", source=src,
                         field="sigma_m")
    n, dim = fw.positions.shape
    if rate.strip().lower() == "auto":
        try:
            rate_hz = auto_rate_hz(n, budget, dim)
        except GraphError as exc:
            raise InputError(str(exc), source=src) from None
    else:
        try:
            rate_hz = float(rate)
        except ValueError:
            raise InputError(f"must be a number of Hz or auto, got {rate!r}",
                             field="--rate") from None
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"must be a finite number > 0 or auto, got {rate!r}",
                             field="--rate")
    per_cycle = budget / rate_hz
    if not per_cycle <= MAX_PAIRS_PER_CYCLE:
        raise InputError(f"{budget:g} exchanges per second at {rate_hz:g} Hz is {per_cycle:.3g} "
                         f"per cycle, more than the {MAX_PAIRS_PER_CYCLE} a cycle may hold",
                         field="--budget")
    p, e, s = fw.positions, fw.edges, fw.sigmas_m
    try:
        plan = plan_schedule(p, e, s, budget, rate_hz)
    except GraphError as exc:   # the framework cannot be scheduled: name its file
        raise InputError(str(exc), source=src) from None
    worst, second = schedule_quality(p, e, s, plan.cycles, rate_hz)
    m, n_cycles, n_e = plan.pairs_per_cycle, cycles_per_second(rate_hz), e.shape[0]
    rr = round_robin_cycles(n_e, m, n_cycles)
    rng = np.random.default_rng(seed)
    rand = random_cycles(rng, n_e, m, n_cycles)
    n_draws = RANDOM_DRAWS if n <= RANDOM_DRAWS_MAX_NODES else 20
    draws = [cycle_quality(p, e, s, counts_of(random_cycles(rng, n_e, m, 1), n_e))
             for _ in range(n_draws)]
    rigid = [q.crlb_team_rmse_m for q in draws if q.crlb_team_rmse_m is not None]
    random_summary = _summary(*schedule_quality(p, e, s, rand, rate_hz))
    random_summary.update({
        "rigid_fraction": len(rigid) / n_draws,
        "median_rigid_crlb_team_rmse_m": float(np.median(rigid)) if rigid else None,
        "draws": n_draws,
        "seed": seed,
    })
    print_json({
        "n_nodes": n,
        "n_candidates": int(n_e),
        "rate_hz": rate_hz,
        "budget_ranges_per_s": budget,
        "pairs_per_cycle": m,
        "ranges_per_s": rate_hz * m,
        "cycles_per_second": n_cycles,
        "cycle": [_pair(fw.nodes, e, k) for k in plan.cycles[0]],
        "cycles": [[_pair(fw.nodes, e, k) for k in c] for c in plan.cycles],
        **_summary(worst, second),
        "round_robin": _summary(*schedule_quality(p, e, s, rr, rate_hz)),
        "random": random_summary,
    })
