"""Search settings of the DTSPN solver, one frozen object (no module-level flags)."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DtspnSettings"]


@dataclass(frozen=True)
class DtspnSettings:
    """Knobs of :func:`covis.planning.dtspn.solve_dtspn` (defaults: the documented search).

    Chosen on the tuning half of the shared benchmark (``benchmarks/bench_dtspn.py``).
    """

    gtsp_grid: tuple[int, int] = (4, 4)
    """Boundary angles x headings per region for the Dubins GTSP start ..."""
    gtsp_max_nodes: int = 160
    """... used only while it has at most this many nodes (n <= 10 with the default grid)."""
    global_first: int = 8
    """Full uniform grid per dimension in the first DP pass after each local search."""
    eval_global: int = 0
    """Uniform grid added when re-optimizing around a move (0: windows only)."""
    lkh_reorder: bool = True
    """LKH over the current configurations at each round."""
    etspn_samples: int = 4
    """Boundary points per disk for the Euclidean-TSPN start."""
    etspn_order: bool = True
    """Start from the Euclidean TSP with neighbourhoods."""
    etspn_starts: int = 8
    """Euclidean-TSPN starts (orders of the iterated local search, or LKH seeds when
    ``etspn_kicks`` is 0); distinct orders each become a start (closed tours without a
    fixed start; else one)."""
    etspn_kicks: int = 200
    """Closed tours without a fixed start: the Euclidean-TSPN orders from an iterated
    local search of the Euclidean TSPN (compiled, no time limit: the same orders on any
    machine; this many double-bridge kicks in all; its ``etspn_starts`` shortest
    distinct local optima) in place of the LKH runs over boundary points (0)."""
    etspn_restarts: int = 4
    """... split over this many independent runs (the first from the identity order,
    the others from random orders), whose best orders are taken in turn."""
    etspn_rounds: int = 3
    """At most this many rounds improve each of those orders: best visit points for the
    order, then the TSP of those points (0: the sampled generalized TSP's order as it is).
    Closed tours without a fixed start only: on open paths from a fixed start (the
    planner's calls: 0.2 s, one round; 30 random 8-disk paths) several seeds and the
    alternation made the paths about 2 % longer in total."""
    coarse_grid: int = 8
    """Boundary angles x headings (per dimension, random offset) of each start order's
    first DP, before its refinement ..."""
    coarse_grid_free: int = 6
    """... on closed tours without a fixed start (more starts, each cheaper)."""
    start_share: float = 1.0
    """No further start is refined once this share of the search time is spent (the
    first always is)."""
    refine_starts: int = 0
    """Only this many starts, those with the shortest tour after the coarse DP, are
    refined and compete for the local search (0: every start)."""
    improve_starts: int = 1
    """The local search runs from this many of the refined starts, the shortest ones
    (the others only compete as they are). 1: on 24 tuning instances (n >= 18, delta =
    1, 1 s CPU, seed 0, load 7-15) mean gap 0.80 % and 1.12 % (two runs; worst 7.7 %,
    5.7 %) against 1.00 % (worst 9.2 %) with 2, about the run-to-run spread."""
    centre_order: bool = True
    """Start from the Euclidean TSP of the centres."""
    informed: bool = True
    """Chord-based candidates in every DP pass."""
    start_min_window: float = 0.05
    """Refinement depth (rad) of each start before the local search."""
    eval_grid: int = 3
    """Window grid (per dimension) when re-optimizing around a move."""
    eval_windows: tuple[float, ...] = (math.pi / 8, math.pi / 24)
    """Window half-widths (rad) of those re-optimizations, widest first."""
    max_skip: int = 2
    """Regions a leg may pass through in a refinement DP (0: every region is a waypoint)."""
    skip_max_candidates: int = 40
    """... in the passes with at most this many candidates per region."""
    skip_passes: int | None = None
    """... in at most this many passes of each refinement (the others plain DP passes,
    about a tenth of the cost at n = 30; None: every pass that qualifies)."""
    start_passes: int | None = 3
    """At most this many DP passes refine each start (None: until the window is spent).
    3 (and ``round_passes`` 4) against 8 and 8: on the 20 tuning instances with n >= 25
    and delta = 1 (1 s CPU, seeds 0 and 1, interleaved, load 5-8) mean gap 3.2 % and
    2.9 % against 3.5 % and 3.8 %; at n = 30 a pass-through pass costs about 16 ms."""
    round_passes: int | None = 4
    """At most this many DP passes refine the tour in each round of the local search."""
    loop_repairs: int = 3
    """Legs with the largest excess over their chord re-optimized over a full grid, after
    each start, each round and before the polish."""
    oropt_grid: int = 8
    """Boundary angles x headings (per dimension) tried for a region that or-opt moves."""
    cover_first: bool = True
    """Test for a covered visit (a disk another leg already crosses) before every move of
    the local search; else only once or-opt and 2-opt find nothing (the test costs about
    a quarter of an or-opt move at n = 30; on 8 instances with n = 25-30 and delta = 1
    the two were within the run-to-run spread)."""
    merged_order: bool = False
    """Closed tours without a fixed start: first start from the Euclidean TSPN of the
    overlapping disks merged into disks inside their intersections (a point there
    touches all of them); the plain Euclidean TSPN does not see that. Off: on 8 tuning
    instances (n = 25-30, delta = 1) x 2 seeds the mean gap at 1 s was 4.3 % against
    5.6 % without, but on 225 benchmark instances (both halves, same run as the
    default) 0.39 % against 0.33 % and worst 13.7 % against 10.8 %; the run-to-run
    spread on the large overlapping instances (several %) hides either effect."""
    table_moves: bool = True
    """Or-opt and 2-opt evaluated by prefix and suffix DP tables (``_moves_jit``): every
    position over its window candidates, exact over them; about 0.6-1.0 ms of CPU per
    or-opt region tried at n = 30 against 4.8-7.2 ms (load 8), and every reversal at
    once in about the time of the screening's three; else the batched chain screening
    around the move (``_try_or_opt``, ``_try_two_opt``)."""
    move_grid: int = 3
    """Window grid (per dimension) of every position in the table evaluation of moves ..."""
    move_window: float = math.pi / 16
    """... and its half-width (rad)."""
    oropt_slots: int = 8
    """Slots evaluated per moved region (smallest Euclidean detour first; 0: all)."""
    block_kick: bool = True
    """Closed tours without a fixed start: a third perturbation of the iterated local
    search, a block of 2 to n / 4 consecutive visits moved to the slot of the smallest
    detour of the centres (either way round). On the 40 tuning instances with n >= 18 and
    delta = 1 (1 s CPU, seeds 0 and 1): mean gap 1.37 % against 1.33 % without, 5
    against 4 of 80 runs above 5 %, within the run-to-run spread."""
