"""Which UWB node rides on which robot: ranges against motion-capture distances.

For an assignment sigma (node -> robot, or no robot), the model is
r_ab(t) = ||x_sigma(a)(t) - x_sigma(b)(t)|| + c + n, with one common offset c.  With
M[ab, kl] = mean_t (r_ab - D_kl) and V[ab, kl] = var_t (r_ab - D_kl) over the times both
series exist, the least-squares cost of sigma is sum_pairs V + (M - c)^2, minimized by
c = mean(M).  Every injective assignment is scored (exhaustive; nodes beyond the number of
robots stay unassigned), so the result also reports the runner-up and its margin.  Moving
robots are told apart by the time variation, static ones by the shape of the distance
matrix.  Ground truth is used here only to identify the hardware, never in the estimator.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from covis.errors import EvaluationError

__all__ = ["NodeMapping", "derive_node_mapping"]


@dataclass(frozen=True)
class NodeMapping:
    assignment: dict[str, str | None]     # node -> robot (None: not on a tracked robot)
    rms_m: float                          # RMS of range - distance - offset
    offset_m: float                       # common offset of that fit
    runner_up: dict[str, str | None]
    runner_up_rms_m: float
    n_candidates: int
    ranked_rms_m: tuple[float, ...] = ()   # RMS of the 10 best assignments, best first

    @property
    def margin(self) -> float:
        """runner-up RMS / best RMS (> 1; larger = more decisive)."""
        return self.runner_up_rms_m / self.rms_m if self.rms_m > 0 else math.inf


def _interp(t_src: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.stack([np.interp(t, t_src, y[:, k]) for k in range(y.shape[1])], axis=1)
    out[(t < t_src[0]) | (t > t_src[-1])] = np.nan
    return out


def derive_node_mapping(
    ranges: Mapping[tuple[str, str], tuple[np.ndarray, np.ndarray]],
    truth: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *, nodes: Sequence[str] | None = None, planar: bool = False,
) -> NodeMapping:
    """Exhaustive assignment of UWB nodes to motion-captured robots.

    ``ranges``: (a, b) -> (t_s (n,), range_m (n,)); ``truth``: robot -> (t_s (m,),
    positions (m, 2 or 3)).  ``planar`` uses xy distances only.
    """
    node_ids = sorted({n for ab in ranges for n in ab} if nodes is None else set(nodes))
    robots = sorted(truth)
    nn, nr = len(node_ids), len(robots)
    if nn < 2 or nr < 2:
        raise EvaluationError("node mapping needs >= 2 nodes and >= 2 robots")
    if math.perm(max(nn, nr + (nn > nr)), nn) > 5_000_000:
        raise EvaluationError("too many nodes/robots for the exhaustive node mapping")
    ni = {n: k for k, n in enumerate(node_ids)}
    m_arr = np.full((nn, nn, nr, nr), np.nan)
    v_arr = np.full((nn, nn, nr, nr), np.nan)
    for (a, b), (t, r) in ranges.items():
        if a not in ni or b not in ni or a == b:
            continue
        t, r = np.asarray(t, dtype=float), np.asarray(r, dtype=float)
        ok = np.isfinite(r) & (r > 0)
        t, r = t[ok], r[ok]
        if len(r) == 0:
            continue
        for k, q in itertools.permutations(range(nr), 2):
            tk, pk = truth[robots[k]]
            tl, pl = truth[robots[q]]
            xk = _interp(np.asarray(tk), np.asarray(pk, dtype=float), t)
            xl = _interp(np.asarray(tl), np.asarray(pl, dtype=float), t)
            dim = 2 if planar else min(xk.shape[1], xl.shape[1])
            d = np.linalg.norm(xk[:, :dim] - xl[:, :dim], axis=1)
            e = r - d
            e = e[np.isfinite(e)]
            if len(e):
                for x, y in ((ni[a], ni[b]), (ni[b], ni[a])):
                    m_arr[x, y, k, q] = m_arr[x, y, q, k] = float(np.mean(e))
                    v_arr[x, y, k, q] = v_arr[x, y, q, k] = float(np.var(e))
    # candidate assignments: robot index per node, nr = "no robot" (only if nn > nr)
    slots = list(range(nr)) + [nr] * max(nn - nr, 0)
    cands = np.array(sorted(set(itertools.permutations(slots, nn))), dtype=np.int64)
    pa, pb = np.triu_indices(nn, 1)
    ra, rb = cands[:, pa], cands[:, pb]                       # (C, P)
    use = (ra < nr) & (rb < nr)
    ra_c, rb_c = np.minimum(ra, nr - 1), np.minimum(rb, nr - 1)
    mm = m_arr[pa[None, :], pb[None, :], ra_c, rb_c]
    vv = v_arr[pa[None, :], pb[None, :], ra_c, rb_c]
    use &= np.isfinite(mm)
    cnt = use.sum(axis=1)
    mm0 = np.where(use, mm, 0.0)
    c = mm0.sum(axis=1) / np.maximum(cnt, 1)
    cost = (np.where(use, vv, 0.0).sum(axis=1) + (np.where(use, mm - c[:, None], 0.0) ** 2
                                                  ).sum(axis=1)) / np.maximum(cnt, 1)
    cost[cnt == 0] = np.inf
    order = np.argsort(cost)

    def as_dict(row: np.ndarray) -> dict[str, str | None]:
        return {n: (robots[int(k)] if k < nr else None) for n, k in zip(node_ids, row,
                                                                       strict=True)}

    best, second = order[0], order[1] if len(order) > 1 else order[0]
    return NodeMapping(as_dict(cands[best]), float(np.sqrt(cost[best])), float(c[best]),
                       as_dict(cands[second]), float(np.sqrt(cost[second])), len(cands),
                       tuple(float(np.sqrt(cost[k])) for k in order[:10]))
