"""Dubins travelling salesman problem with disk neighbourhoods (DTSPN).

Find a short curvature-bounded tour that touches every disk. Each region is visited
at one configuration (x, y, heading). An optimal tour that is not contained in a
disk crosses or touches that disk's boundary, so the visit configurations can be
taken on the boundary: a region is parametrized by its boundary angle ``phi`` and
the heading ``theta``.

Steps of :func:`solve_dtspn` (one module each: ``starts``, ``dp`` and ``candidates``,
``moves``, ``solver``; search settings in ``settings.DtspnSettings``):

1. starting orders, each from LKH (through ``elkai``, integer-scaled costs): the
   Euclidean TSP with neighbourhoods (generalized TSP over boundary points, Noon-Bean
   transform) from several seeds, each improved by alternating the best visit points
   for the order and the TSP of those points, the Euclidean TSP of the centres, and
   for small instances the generalized TSP over sampled Dubins configurations;
2. for a fixed order, choose one sampled configuration per region by dynamic
   programming over the layered graph (exact over the samples; a compiled kernel,
   ``_dp_jit``, in which a leg may also pass through up to ``max_skip`` regions whose
   disks its straight segment crosses), then resample around the choice in shrinking
   windows and repeat; every start is judged by the Dubins length so refined (the
   Euclidean length ranks orders poorly when the disks are large against rho);
3. improve the order: drop a visit whose disk the rest of the tour already crosses,
   or-opt (batched chain DP screening of every slot), 2-opt (reverse a segment,
   flipping its headings, which keeps the inner legs' lengths), and LKH over the
   current configurations; every move re-optimizes the configurations next to it;
4. perturb (random segment reversal / double bridge) and repeat 2-3 while time is
   left; the shortest ``improve_starts`` starts share the time, the best tour is
   polished.

The reported length is recomputed as the exact sum of the shortest Dubins paths.
"""

from covis.planning.dtspn.instance import DtspnTour, parse_disk_instance, tour_legs
from covis.planning.dtspn.settings import DtspnSettings
from covis.planning.dtspn.solver import solve_dtspn

__all__ = ["DtspnSettings", "DtspnTour", "parse_disk_instance", "solve_dtspn", "tour_legs"]
