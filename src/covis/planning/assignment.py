"""Who tracks whom and who visits what.

- ``assign_trackers``: each MAV gets one tracker UGV among those whose FoV (at the
  initial yaw) contains its start: first one MAV per UGV by a linear assignment on the
  distances (so every UGV that can track someone does), then every other MAV to its
  nearest admissible UGV. Cost is linear in the number of robots apart from the small
  U x M assignment.
- ``sector_assignment``: a tracker's neighbourhoods, sorted by bearing, are split
  into contiguous angular sectors, one per MAV (MAVs also sorted by bearing). Then,
  while the estimated makespan improves (and at most ``max_iterations`` times), the
  slowest MAV gives a boundary neighbourhood to its angular neighbour.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["assign_trackers", "sector_assignment"]


def assign_trackers(ugv_xy: np.ndarray, mav_xy: np.ndarray, admissible: np.ndarray) -> np.ndarray:
    """Tracker index per MAV; ``admissible[u, m]`` says UGV u can see MAV m at the start."""
    _n_u, n_m = admissible.shape
    dist = np.linalg.norm(ugv_xy[:, None, :] - mav_xy[None, :, :], axis=2)
    big = 1e9
    cost = np.where(admissible, dist, big)
    tracker = np.full(n_m, -1, dtype=np.int64)
    from scipy.optimize import linear_sum_assignment  # lazy: seconds to import

    rows, cols = linear_sum_assignment(cost)
    for u, m in zip(rows, cols, strict=True):
        if cost[u, m] < big:
            tracker[m] = u
    for m in np.flatnonzero(tracker < 0):
        tracker[m] = int(np.argmin(cost[:, m]))
    return tracker


def sector_assignment(region_bearing_rad: np.ndarray, mav_bearing_rad: np.ndarray,
                      est_time: Callable[[int, tuple[int, ...]], float], *,
                      max_iterations: int) -> list[tuple[int, ...]]:
    """Contiguous bearing sectors of region indices, one per MAV (``result[k]`` for MAV k).

    ``est_time(k, regions)`` estimates MAV k's time for the given regions. Every MAV
    keeps at least one region while there are enough regions.
    """
    n, k = region_bearing_rad.shape[0], mav_bearing_rad.shape[0]
    order = [int(i) for i in np.argsort(region_bearing_rad, kind="stable")]
    mav_order = [int(i) for i in np.argsort(mav_bearing_rad, kind="stable")]
    sizes = [len(b) for b in np.array_split(np.arange(n), k)]
    bounds = np.r_[0, np.cumsum(sizes)].tolist()
    cache: dict[tuple[int, tuple[int, ...]], float] = {}

    def blocks(b: Sequence[int]) -> list[tuple[int, ...]]:
        return [tuple(order[b[j]:b[j + 1]]) for j in range(k)]

    def times(b: Sequence[int]) -> list[float]:
        out = []
        for j, regs in enumerate(blocks(b)):
            key = (mav_order[j], regs)
            if key not in cache:
                cache[key] = est_time(mav_order[j], regs) if regs else 0.0
            out.append(cache[key])
        return out

    cur = times(bounds)
    for _ in range(max_iterations):
        j = int(np.argmax(cur))
        best: tuple[float, list[int]] | None = None
        for move in (-1, +1):  # give the first region to the lower sector / the last to the upper
            nb = list(bounds)
            if move < 0 and j > 0:
                nb[j] += 1
            elif move > 0 and j < k - 1:
                nb[j + 1] -= 1
            else:
                continue
            if any(nb[q + 1] - nb[q] < (1 if n >= k else 0) for q in range(k)):
                continue
            t = times(nb)
            if max(t) < max(cur) - 1e-9 and (best is None or max(t) < best[0]):
                best = (max(t), nb)
        if best is None:
            break
        bounds = best[1]
        cur = times(bounds)
    result: list[tuple[int, ...]] = [()] * k
    for j, regs in enumerate(blocks(bounds)):
        result[mav_order[j]] = regs
    return result
