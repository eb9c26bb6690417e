"""Health of the range tracker: is every node uniquely determined, and do the ranges agree?

Two questions per output epoch, answered on the ranges of the last ``window_s``:

1. **Unique?**  The graph of pairs measured within the window, with every pair of
   anchors joined (surveyed positions fix their distances), must be globally rigid in
   the plane (3-connected and redundantly rigid, :func:`covis.graph.globally_rigid`),
   and the gauge must be pinned: either no anchor (positions up to a rigid motion) or
   at least three non-collinear anchors.  A rigid but not globally rigid graph is
   AMBIGUOUS: :func:`flippable_nodes` names the nodes that can flip (the small side of a
   2-vertex separator, or the nodes moved by the flex left when a non-redundant pair is
   dropped).
2. **Consistent?**  Each node's median normalized innovation squared (NIS) of its
   window ranges (accepted or gated) must stay below the chi-square(1) quantile
   ``chi2_quantile`` scaled for a median: a node that sits in the wrong place keeps large
   innovations on most of its pairs (the median ignores a few NLOS ranges).
3. **Determined by the ranges, not by an offset prior?**  With range-offset states, a
   node whose single-epoch position sigma grows more than ``offset_trade_factor`` times
   when the offsets are free (:func:`offset_trade_ratio`) is fixed by the offsets' prior:
   an offset can trade against its position inside that prior, unseen by the
   innovations.  Such nodes are not uniquely determined (AMBIGUOUS).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components

from covis.graph import generically_rigid, globally_rigid, rigid_components

__all__ = ["WindowGraphCache", "flippable_nodes", "median_nis_limit", "median_nis_limits",
           "offset_trade_ratio", "planar_gauge_basis", "window_graph_state"]

#: beyond this many nodes the 2-separator search is skipped (O(N^2) component searches)
MAX_SEPARATOR_NODES = 60


@functools.lru_cache(maxsize=4096)
def median_nis_limit(n_samples: int, alpha: float = 1e-3) -> float:
    """Upper limit of the sample median of ``n_samples`` chi-square(1) values at level alpha.

    The k-th smallest of n uniforms is Beta(k, n + 1 - k) (k = ceil(n / 2)); its upper
    ``alpha`` quantile, mapped through the chi-square(1) quantile function, bounds the
    median NIS of a consistent node.
    """
    from scipy.stats import beta, chi2  # lazy: scipy.stats takes seconds to import

    n = max(int(n_samples), 1)
    k = (n + 1) // 2
    return float(chi2.ppf(beta.ppf(1.0 - alpha, k, n + 1 - k), 1))


def median_nis_limits(n_samples: npt.ArrayLike, alpha: float = 1e-3) -> npt.NDArray[np.float64]:
    """:func:`median_nis_limit` of each count in ``n_samples``, in one vectorized call."""
    from scipy.stats import beta, chi2

    n = np.maximum(np.asarray(n_samples, dtype=np.int64), 1)
    k = (n + 1) // 2
    return np.asarray(chi2.ppf(beta.ppf(1.0 - alpha, k, n + 1 - k), 1), dtype=np.float64)


def _components_without(n: int, edges: npt.NDArray[np.int64], removed: Sequence[int]
                        ) -> npt.NDArray[np.int64]:
    keep = np.ones(n, dtype=bool)
    keep[list(removed)] = False
    m = keep[edges[:, 0]] & keep[edges[:, 1]]
    e = edges[m]
    adj = coo_array((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    out: npt.NDArray[np.int64] = np.asarray(labels, dtype=np.int64)
    out[~keep] = -1
    return out


def flippable_nodes(n_nodes: int, edges: npt.ArrayLike, fixed: Sequence[int] = ()) -> list[int]:
    """Nodes whose position is not unique in a rigid, not globally rigid graph.

    A 2-vertex separator {u, w} lets the smaller side reflect about the line u-w; a pair
    whose removal leaves the graph flexible lets the smaller rigid components move
    (and come back in another realization).  ``fixed`` nodes (anchors) are never listed.
    Beyond ``MAX_SEPARATOR_NODES`` nodes only nodes with fewer than three pairs are listed
    (the exhaustive searches would cost seconds per epoch).
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    out: set[int] = set()
    if n_nodes <= MAX_SEPARATOR_NODES:
        for u, w in itertools.combinations(range(n_nodes), 2):
            labels = _components_without(n_nodes, e, (u, w))
            comps = [np.flatnonzero(labels == c) for c in np.unique(labels[labels >= 0])]
            if len(comps) > 1:
                comps.sort(key=len)
                for c in comps[:-1]:
                    out.update(int(v) for v in c)
    else:   # large graphs: only the commonest cause, nodes with fewer than 3 pairs
        deg = np.bincount(e.ravel(), minlength=n_nodes)
        out.update(int(v) for v in np.flatnonzero(deg < 3))
    if not out and n_nodes <= MAX_SEPARATOR_NODES:
        for k in range(len(e)):
            rest = np.delete(e, k, axis=0)
            if not generically_rigid(n_nodes, rest):
                rigid = sorted(rigid_components(n_nodes, rest), key=len)
                for members in rigid[:-1]:
                    out.update(int(v) for v in members)
    out.difference_update(int(v) for v in fixed)
    return sorted(out)


def _with_anchor_pairs(edges: npt.ArrayLike, anchors: Sequence[int]
                       ) -> tuple[npt.NDArray[np.int64], list[int]]:
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    a = sorted(set(int(v) for v in anchors))
    if len(a) >= 2:
        extra = np.array(list(itertools.combinations(a, 2)), dtype=np.int64)
        e = np.unique(np.sort(np.vstack([e, extra]), axis=1), axis=0)
    return e, a


def _rigidity(n_nodes: int, e: npt.NDArray[np.int64]) -> str:
    """'NOT_RIGID', 'GLOBAL' (globally rigid) or 'AMBIGUOUS' (rigid, not globally)."""
    if len(e) == 0 or not generically_rigid(n_nodes, e):
        return "NOT_RIGID"
    return "GLOBAL" if globally_rigid(n_nodes, e) else "AMBIGUOUS"


def _state_of(rigidity: str, n_anchors: int, anchors_collinear: bool) -> str:
    if rigidity != "GLOBAL":
        return rigidity
    if 0 < n_anchors < 3 or (n_anchors >= 3 and anchors_collinear):
        # gauge from the anchors is incomplete: a reflection (and with one anchor a
        # rotation) is left; the relative layout is still unique
        return "UNIQUE_RELATIVE"
    return "UNIQUE"


def window_graph_state(n_nodes: int, edges: npt.ArrayLike, anchors: Sequence[int],
                       anchors_collinear: bool, *, list_flips: bool = True
                       ) -> tuple[str, list[int]]:
    """('UNIQUE' | 'UNIQUE_RELATIVE' | 'AMBIGUOUS' | 'NOT_RIGID', flippable nodes) of the
    window's graph.

    Anchor pairs are joined; with one or two anchors (or collinear ones) the gauge is not
    pinned, so the state is judged on the anchor-free graph (positions up to a motion).
    ``list_flips=False`` skips the search for the flippable nodes (state only).
    """
    e, a = _with_anchor_pairs(edges, anchors)
    state = _state_of(_rigidity(n_nodes, e), len(a), anchors_collinear)
    flips = flippable_nodes(n_nodes, e, fixed=a) if state == "AMBIGUOUS" and list_flips else []
    return state, flips


class WindowGraphCache:
    """:func:`window_graph_state` for one team (fixed nodes and anchors), memoized.

    The answer of an edge set seen before is looked up (by its sorted pair codes).  Global
    rigidity is monotone (a graph that contains a globally rigid graph on the same nodes
    is globally rigid: 3-connectivity and redundant rigidity survive added edges), so an
    edge set that contains the last one found globally rigid is answered without the
    pebble game: in a steady team every window holds the same pairs or more.
    """

    def __init__(self, n_nodes: int, anchors: Sequence[int], max_entries: int = 256) -> None:
        self.n_nodes = n_nodes
        self.anchors = sorted(set(int(v) for v in anchors))
        self.max_entries = max_entries
        self._memo: dict[bytes, tuple[str, list[int] | None]] = {}
        self._global_codes: npt.NDArray[np.int64] | None = None

    def state(self, edges: npt.ArrayLike, anchors_collinear: bool, *, list_flips: bool = True
              ) -> tuple[str, list[int]]:
        """As :func:`window_graph_state` on ``edges`` (node pairs, any order)."""
        n = self.n_nodes
        e = np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1)
        codes = np.unique(e[:, 0] * n + e[:, 1])
        key = codes.tobytes()
        hit = self._memo.get(key)
        if hit is None:
            g = self._global_codes
            if g is not None and len(codes) >= len(g) and bool(
                    np.all(codes[np.minimum(np.searchsorted(codes, g), len(codes) - 1)] == g)):
                hit = ("GLOBAL", [])
            else:
                ea, _ = _with_anchor_pairs(e, self.anchors)
                hit = (_rigidity(n, ea), None)
                if hit[0] == "GLOBAL":
                    self._global_codes = codes
            if len(self._memo) >= self.max_entries:
                self._memo.clear()
            self._memo[key] = hit
        rigidity, flips = hit
        state = _state_of(rigidity, len(self.anchors), anchors_collinear)
        if state != "AMBIGUOUS" or not list_flips:
            return state, []
        if flips is None:
            ea, _ = _with_anchor_pairs(e, self.anchors)
            flips = flippable_nodes(n, ea, fixed=self.anchors)
            self._memo[key] = (rigidity, flips)
        return state, list(flips)


def planar_gauge_basis(xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Orthonormal basis (2N x 3) of the rigid motions of the planar points ``xy`` (N x 2),
    in the interleaved (x0, y0, x1, y1, ...) order: the translations and the rotation
    about the centroid (the gauge of an anchor-free solution)."""
    n = xy.shape[0]
    c = xy - xy.mean(axis=0)
    T = np.zeros((2 * n, 3))
    T[0::2, 0] = 1.0
    T[1::2, 1] = 1.0
    T[0::2, 2] = -c[:, 1]
    T[1::2, 2] = c[:, 0]
    Q, _ = np.linalg.qr(T)
    return Q


def offset_trade_ratio(xy: npt.NDArray[np.float64], edges: npt.NDArray[np.int64],
                       sigma_m: float, offset_cols: Sequence[npt.NDArray[np.int64]],
                       n_offsets: int, offset_prior_sigma_m: float,
                       anchor_sigma_m: Sequence[float | None]) -> npt.NDArray[np.float64]:
    """Per node: its single-epoch position variance with the offset states free (within
    their prior) over the same with the offsets known (sigma ratio squared).

    One range of 1-sigma ``sigma_m`` per edge, linearized at ``xy``; edge k's range carries
    the offset states ``offset_cols[k]`` (unit coefficients: the common one, the two
    nodes', or the pair's), each with the prior ``offset_prior_sigma_m``; an anchor's
    position has the prior ``anchor_sigma_m[i]`` (None: a free node).  Without anchors the
    rigid-motion gauge is projected out of both covariances.  A large ratio says the
    node's position is fixed by the offsets' prior, not by the ranges: an offset can
    trade against it (a per-node offset against a radial shift of a parked node) while
    staying inside its prior, and the innovations cannot show it (the offset absorbs
    them).  The position covariance with the offsets free is the Schur complement
    ``(A - B C^-1 B^T)^-1`` of the information matrix ``[[A, B], [B^T, C]]``.
    """
    n = len(xy)
    i, j = edges[:, 0], edges[:, 1]
    d = xy[i] - xy[j]
    u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
    m = len(edges)
    Hp = np.zeros((m, 2 * n))
    rows = np.arange(m)
    for k in range(2):
        Hp[rows, 2 * i + k] = u[:, k]
        Hp[rows, 2 * j + k] = -u[:, k]
    Hb = np.zeros((m, n_offsets))
    for r, cols in enumerate(offset_cols):
        Hb[r, cols] = 1.0
    w = 1.0 / sigma_m**2
    A = w * Hp.T @ Hp
    B = w * Hp.T @ Hb
    C = w * Hb.T @ Hb + np.eye(n_offsets) / offset_prior_sigma_m**2
    fixed = [k for k, s in enumerate(anchor_sigma_m) if s is not None]
    G = None
    if fixed:
        for k in fixed:
            s = anchor_sigma_m[k]
            A[2 * k:2 * k + 2, 2 * k:2 * k + 2] += np.eye(2) / float(s) ** 2  # type: ignore[arg-type]
    else:   # gauge: a stiff prior on the rigid motions, projected out below
        Q = planar_gauge_basis(xy)
        A += (Q @ Q.T) * (w * m)
        G = np.eye(2 * n) - Q @ Q.T
    known = np.linalg.inv(A)
    free = np.linalg.inv(A - B @ np.linalg.solve(C, B.T))
    if G is not None:
        known, free = G @ known @ G, G @ free @ G
    vk = np.diag(known).reshape(n, 2).sum(axis=1)
    vf = np.diag(free).reshape(n, 2).sum(axis=1)
    return np.asarray(vf / np.maximum(vk, 1e-30))
