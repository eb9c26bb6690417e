"""Per-epoch health of a ranging graph, incremental: the localizer calls it every cycle.

The quantities are the library's (:func:`~covis.graph.algebraic_connectivity`,
:func:`~covis.graph.rigidity_eigenvalue`, :func:`~covis.graph.crlb_anchor_free`, ...), with
the same values; what changes is how they are obtained from one epoch to the next:

1. Everything that depends only on the edge set (connectivity, lambda_2, generic and
   global rigidity, the geometric partition) is cached under the edge set and recomputed
   only when it changes. A superset of a generically rigid edge set is generically rigid
   without a pebble game.
2. The rigidity eigenvalue is found by preconditioned subspace iteration (Rayleigh-Ritz
   on the previous epoch's lowest Ritz vectors, grown each iteration by the preconditioned
   residual of the lowest), with the pseudo-inverse of an earlier epoch's matrix
   (dense, from its exact block-tridiagonal factorisation) as the preconditioner; the
   matrix is refactored only when that stops converging within a few iterations.
   Converged to a residual of 1e-5 of the eigenvalue, or earlier when the estimated
   eigenvalue error (the residual against the preconditioner, scaled by the gap to the
   next Ritz value, with a factor 2) is below 5e-10 relative; measured errors 1e-11 to
   1e-10 against the dense eigenvalue.
3. Infinitesimal rigidity follows from the eigenvalue when it is clearly positive:
   ``lambda_min(R_u^T R_u) >= lambda_4 / max_len^2`` and ``lambda_max(R_u^T R_u) <=
   lambda_max(L) <= max_(ij in E) (deg_i + deg_j)``, so a ratio above 1e-8 certifies the
   full rank exactly as :func:`~covis.graph.rigidity_rank` would count it; otherwise the
   rank function decides.
4. The anchor-free CRLB is computed exactly every call, by a block-tridiagonal Cholesky
   factorisation of the grounded Fisher information over breadth-first levels of the
   edge set and the Takahashi recurrence for its inverse diagonal
   (:mod:`covis.graph._tridiag`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack as lapack
import scipy.sparse as sp

from covis.graph._sparse_eig import orthonormal_basis, pinned_coordinates
from covis.graph._tridiag import (
    BlockPattern,
    BlockTridiagonalCholesky,
    IndexArray,
    assemble,
    bfs_blocks,
    block_pattern,
)
from covis.graph._validate import FloatArray, check_edges, check_positions, check_sigmas
from covis.graph.connectivity import algebraic_connectivity, is_connected
from covis.graph.crlb import crlb_anchor_free
from covis.graph.pebble import globally_rigid, pebble_game
from covis.graph.rigidity import (
    expected_rank,
    is_infinitesimally_rigid,
    rigidity_eigenvalue,
    trivial_motions,
)

__all__ = ["HealthAnalyzer", "HealthReport"]

_CERTIFY_RTOL = 1e-8  # as covis.graph.rigidity._CERTIFY_RTOL
_OBSERVABLE_RTOL = 1e-12  # as covis.graph.crlb._RANK_RTOL
_RTOL = 1e-5
_GAP_RTOL = 1e-3  # the error estimate is used once the residual is below this (relative)
_EIG_RTOL = 5e-10  # stop when the estimated relative eigenvalue error is below this
_KEEP = 10
_STALE_ITERATIONS = 5
_MAX_ITERATIONS = 60


@dataclass(frozen=True, eq=False)
class HealthReport:
    """One epoch's graph health (plane or space); see :meth:`HealthAnalyzer.analyze`."""

    n_nodes: int
    n_edges: int
    connected: bool
    algebraic_connectivity: float
    generically_rigid: bool | None
    globally_rigid: bool | None
    rigidity_eigenvalue: float
    infinitesimally_rigid: bool
    crlb_rmse_m: npt.NDArray[np.float64] | None


class _EdgeSet:
    """Everything cached for one edge set."""

    def __init__(self, n: int, e: npt.NDArray[np.int64]) -> None:
        self.n = n
        self.edges = e
        self.connected: bool | None = None
        self.lambda2: float | None = None
        self.generic: bool | None = None
        self.global_: bool | None = None
        degree = np.bincount(e.reshape(-1), minlength=n) if e.size else np.zeros(n, np.int64)
        self.lambda_max_laplacian_bound = float((degree[e[:, 0]] + degree[e[:, 1]]).max()
                                                if e.size else 0.0)
        self._pinned: npt.NDArray[np.intp] | None = None
        self._blocks: tuple[IndexArray, ...] | bool | None = False  # False: not computed
        self._patterns: dict[tuple[int, bytes], BlockPattern] = {}
        self._csr: dict[int, sp.csr_array] = {}
        self._geometry: tuple[bytes, FloatArray, FloatArray] | None = None

    def geometry(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Edge vectors ``p_i - p_j`` (E, d) and lengths (E,) at ``p`` (the last kept)."""
        key = p.tobytes()
        if self._geometry is None or self._geometry[0] != key:
            e = self.edges
            diff = p[e[:, 0]] - p[e[:, 1]]
            self._geometry = (key, diff, np.sqrt(np.einsum("ij,ij->i", diff, diff)))
        return self._geometry[1], self._geometry[2]

    def outer(self, p: FloatArray, w: FloatArray, unit: bool) -> FloatArray:
        """(E, d, d) edge terms ``w_k u_k u_k^T`` (``u`` unit if ``unit``, else p_i - p_j)."""
        diff, length = self.geometry(p)
        if unit:
            diff = diff / length[:, None]
        out: FloatArray = w[:, None, None] * diff[:, :, None] * diff[:, None, :]
        return out

    def rigidity_operator(self, p: FloatArray) -> sp.csr_array:
        """Sparse (E, dN) rigidity matrix (rows p_i - p_j); the matrix object is cached per
        dimension and its values overwritten (a fresh scipy matrix costs more than the
        products it serves)."""
        n, d = p.shape
        e = self.edges
        diff, _ = self.geometry(p)
        data = np.concatenate([diff, -diff], axis=1).reshape(-1)
        r = self._csr.get(d)
        if r is None:
            a = np.arange(d)
            cols = np.concatenate([d * e[:, :1] + a, d * e[:, 1:] + a], axis=1).reshape(-1)
            indptr = np.arange(0, 2 * d * e.shape[0] + 1, 2 * d)
            r = sp.csr_array((data, cols.astype(np.int32), indptr.astype(np.int32)),
                             shape=(e.shape[0], d * n))
            self._csr[d] = r
        else:
            r.data[:] = data
        return r

    def pinned(self, basis: FloatArray) -> npt.NDArray[np.intp]:
        """Coordinates to pin: the cached choice while ``basis`` stays well conditioned on it."""
        if self._pinned is not None and self._pinned.size == basis.shape[1]:
            sv = np.linalg.svd(basis[self._pinned], compute_uv=False)
            if sv[-1] > 0.25 * sv[0]:
                return self._pinned
        self._pinned = pinned_coordinates(basis)
        return self._pinned

    def pattern(self, d: int, pinned: IndexArray) -> BlockPattern | None:
        """Block-tridiagonal pattern (BFS levels of the edge set) minus ``pinned``;
        None when the graph is not connected."""
        if self._blocks is False:
            self._blocks = bfs_blocks(self.n, self.edges)
        if self._blocks is None or self._blocks is True:
            return None
        key = (d, pinned.tobytes())
        if key not in self._patterns:
            self._patterns[key] = block_pattern(self.n, d, self.edges, self._blocks, pinned)
        return self._patterns[key]

    def factor(self, p: FloatArray, w: FloatArray, unit: bool,
               basis: FloatArray) -> BlockTridiagonalCholesky | None:
        """Exact factorisation of the grounded ``R^T diag(w) R``; None if disconnected."""
        pattern = self.pattern(p.shape[1], self.pinned(basis))
        if pattern is None:
            return None
        return BlockTridiagonalCholesky(pattern, assemble(pattern, self.outer(p, w, unit)))


@dataclass
class _Preconditioner:
    """Pseudo-inverse (dense, ``P G P``) of an earlier epoch's Gram matrix (same edge set)."""

    key: tuple[int, bytes]
    pinv: FloatArray


def _dense_pinv(factor: BlockTridiagonalCholesky, t: FloatArray) -> FloatArray:
    """``P G P`` with ``G`` the grounded inverse (zero at pinned coordinates), ``P = I - T T^T``."""
    g = factor.solve(np.eye(t.shape[0]))
    gt = g @ t
    tgt = t.T @ gt
    out: FloatArray = g - t @ gt.T - gt @ t.T + t @ tgt @ t.T
    return 0.5 * (out + out.T)


class HealthAnalyzer:
    """Incremental, warm-started graph health for a sequence of epochs.

    Methods take the arguments of the library functions of the same names and return
    the same values (eigenvalues to about 1e-12 relative); the object only remembers the
    last edge set, eigenvectors and factorisations. Not thread-safe; one per localizer.
    """

    def __init__(self) -> None:
        self._edges: _EdgeSet | None = None
        self._key: tuple[int, bytes] | None = None
        self._rigid_superset_of: tuple[int, set[tuple[int, int]]] | None = None
        self._x_prev: FloatArray | None = None
        self._prec: _Preconditioner | None = None
        self._last_lambda4: tuple[tuple[int, bytes], bytes, float] | None = None
        self._basis_cache: tuple[bytes, FloatArray] | None = None
        self._random: FloatArray | None = None
        self.last_iterations = 0
        """Block iterations of the last rigidity eigenvalue."""
        self.refactorizations = 0
        """How many times the rigidity eigenvalue needed a fresh factorisation."""

    # ------------------------------------------------------------------ edge-set cache
    def _edge_set(self, n: int, edges: npt.ArrayLike) -> _EdgeSet:
        raw = np.asarray(edges)
        if (self._edges is not None and self._key is not None and self._key[0] == n
                and raw.dtype == np.int64 and raw.tobytes() == self._key[1]):
            return self._edges  # the same (already validated) edge set
        e = check_edges(n, edges)
        key = (n, np.ascontiguousarray(e).tobytes())
        if self._edges is None or key != self._key:
            self._edges = _EdgeSet(n, e)
            self._key = key
            self._prec = None
        return self._edges

    def is_connected(self, n_nodes: int, edges: npt.ArrayLike) -> bool:
        es = self._edge_set(n_nodes, edges)
        if es.connected is None:
            es.connected = is_connected(n_nodes, es.edges)
        return es.connected

    def algebraic_connectivity(self, n_nodes: int, edges: npt.ArrayLike) -> float:
        es = self._edge_set(n_nodes, edges)
        if es.lambda2 is None:
            es.lambda2 = algebraic_connectivity(n_nodes, es.edges)
        return es.lambda2

    def generically_rigid(self, n_nodes: int, edges: npt.ArrayLike) -> bool:
        """Plane generic rigidity (pebble game), cached; supersets of rigid sets are rigid."""
        es = self._edge_set(n_nodes, edges)
        if es.generic is None:
            pairs = {(int(a), int(b)) if a < b else (int(b), int(a)) for a, b in es.edges}
            known = self._rigid_superset_of
            if known is not None and known[0] == n_nodes and known[1] <= pairs:
                es.generic = True
            else:
                es.generic = n_nodes <= 1 or (
                    es.edges.shape[0] >= 2 * n_nodes - 3
                    and pebble_game(n_nodes, es.edges, components=False).generically_rigid)
            if es.generic:
                self._rigid_superset_of = (n_nodes, pairs)
        return es.generic

    def globally_rigid(self, n_nodes: int, edges: npt.ArrayLike) -> bool:
        es = self._edge_set(n_nodes, edges)
        if es.global_ is None:
            es.global_ = globally_rigid(n_nodes, es.edges)
        return es.global_

    # ------------------------------------------------------------------ eigenvalue
    def rigidity_eigenvalue(self, positions: npt.ArrayLike, edges: npt.ArrayLike) -> float:
        """As :func:`~covis.graph.rigidity_eigenvalue` (W = I, rows p_i - p_j), warm."""
        p = check_positions(positions)
        n, d = p.shape
        es = self._edge_set(n, edges)
        if n <= d + 1 or es.edges.shape[0] == 0:
            return rigidity_eigenvalue(p, es.edges)
        basis = self._basis(p)
        if basis.shape[1] < d * n - expected_rank(n, d):
            return 0.0  # positions do not span R^d: never infinitesimally rigid
        value = self._lobpcg(es.rigidity_operator(p), basis, es, p)
        assert self._key is not None
        self._last_lambda4 = (self._key, p.tobytes(), value)
        return value

    def _basis(self, p: FloatArray) -> FloatArray:
        """Orthonormal trivial motions at ``p`` (cached for the last positions)."""
        key = p.tobytes()
        if self._basis_cache is None or self._basis_cache[0] != key:
            self._basis_cache = (key, _trivial_basis(p))
        return self._basis_cache[1]

    def _preconditioner(self, t: FloatArray, es: _EdgeSet, p: FloatArray) -> bool | None:
        """Factor the Gram matrix at ``p`` (True); False if singular, None if disconnected."""
        assert self._key is not None
        self.refactorizations += 1
        factor = es.factor(p, np.ones(es.edges.shape[0]), False, t)
        if factor is None or not factor.ok:
            self._prec = None
            return None if factor is None else False
        self._prec = _Preconditioner(self._key, _dense_pinv(factor, t))
        return True

    def _random_columns(self, n: int, k: int) -> FloatArray:
        """The same ``k`` seeded random start columns for every call of one size."""
        if self._random is None or self._random.shape[0] != n:
            self._random = np.random.default_rng(0).standard_normal((n, _KEEP))
        return self._random[:, :k]

    def _lobpcg(self, r: sp.csr_array, t: FloatArray, es: _EdgeSet, p: FloatArray) -> float:
        """Smallest eigenvalue of ``r^T r`` on the complement of ``t`` (preconditioned, warm)."""
        n = r.shape[1]
        rt = r.T  # CSC view: no copy
        assert self._key is not None
        fresh = False
        if self._prec is None or self._prec.key != self._key:
            ok = self._preconditioner(t, es, p)
            if ok is None:  # not connected: the library function decides
                return rigidity_eigenvalue(p, es.edges)
            if not ok:
                return 0.0
            fresh = True
        assert self._prec is not None

        # Subspace: the previous epoch's _KEEP lowest Ritz vectors (random when cold); each
        # iteration adds the preconditioned residual of the lowest Ritz pair. The basis X and
        # G X live in one preallocated (2, n, columns) buffer: one product rotates both.
        x0 = self._x_prev
        start = x0 if x0 is not None and x0.shape[0] == n else self._random_columns(n, _KEEP)
        x = _orth(start - t @ (t.T @ start))
        m = x.shape[1]
        xm = np.empty((2, n, m + _MAX_ITERATIONS))
        xm[0, :, :m] = x
        xm[1, :, :m] = rt @ (r @ x)
        self.last_iterations = 0
        theta = 0.0
        for it in range(1, _MAX_ITERATIONS + 1):
            self.last_iterations = it
            w, v = _eigh(xm[0, :, :m].T @ xm[1, :, :m])
            keep = min(_KEEP, w.size)
            xm[:, :, :keep] = xm[:, :, :m] @ v[:, :keep]
            m = keep
            theta = float(w[0])
            resid = xm[1, :, 0] - theta * xm[0, :, 0]
            rn = math.sqrt(float(resid @ resid))
            new = self._prec.pinv @ resid
            if rn <= _RTOL * max(theta, 0.0) or (
                    keep > 1 and rn <= _GAP_RTOL * theta
                    and _eigenvalue_error(theta, float(w[1]), resid, new) <= _EIG_RTOL):
                self._x_prev = xm[0, :, :m].copy()
                return max(theta, 0.0)
            if it == _STALE_ITERATIONS and not fresh:
                if not self._preconditioner(t, es, p):
                    self._x_prev = None
                    return 0.0
                fresh = True
                new = self._prec.pinv @ resid
            # orthogonal to the trivial motions and (twice, CGS2) to the basis, normalised
            basis = xm[0, :, :m]
            new = new - t @ (t.T @ new)
            new = new - basis @ (basis.T @ new)
            norm = math.sqrt(float(new @ new))
            if not norm > 1e-10:
                break
            new = new / norm
            new = new - basis @ (basis.T @ new)
            xm[0, :, m] = new / math.sqrt(float(new @ new))
            xm[1, :, m] = rt @ (r @ xm[0, :, m])
            m += 1
        self._x_prev = None
        # Not converged (a near-zero or clustered eigenvalue): the library function decides.
        return rigidity_eigenvalue(p, es.edges)

    def is_infinitesimally_rigid(self, positions: npt.ArrayLike, edges: npt.ArrayLike) -> bool:
        """As :func:`~covis.graph.is_infinitesimally_rigid`, certified from lambda_4."""
        p = check_positions(positions)
        n, d = p.shape
        es = self._edge_set(n, edges)
        if n <= 1:
            return True
        if d == 2 and es.generic is False:
            return False
        lam4 = self._lambda4_at(p, es)
        if lam4 is not None and es.edges.shape[0]:
            _, length = es.geometry(p)
            if length.min() > 0.0:
                ratio = lam4 / float(length.max()) ** 2 / es.lambda_max_laplacian_bound
                if ratio > _CERTIFY_RTOL:
                    return True
        return is_infinitesimally_rigid(p, es.edges)

    def _lambda4_at(self, p: FloatArray, es: _EdgeSet) -> float | None:
        last = self._last_lambda4
        if last is not None and last[0] == self._key and last[1] == p.tobytes():
            return last[2]
        return None

    # ------------------------------------------------------------------ CRLB
    def crlb_anchor_free(self, positions: npt.ArrayLike, edges: npt.ArrayLike,
                         sigmas_m: npt.ArrayLike) -> FloatArray:
        """As :func:`~covis.graph.crlb_anchor_free`: exact, by a domain-decomposed Cholesky."""
        p = check_positions(positions)
        n, d = p.shape
        es = self._edge_set(n, edges)
        s = check_sigmas(sigmas_m, es.edges.shape[0])
        if n <= d + 1 or es.edges.shape[0] == 0:
            return crlb_anchor_free(p, es.edges, s)
        w = 1.0 / s**2
        basis = self._basis(p)
        observable = self._observable(p, es, w, basis)
        if observable is None:
            return crlb_anchor_free(p, es.edges, s)
        if not observable:
            return np.full(n, np.inf)
        factor = es.factor(p, w, True, basis)
        if factor is None:
            return crlb_anchor_free(p, es.edges, s)
        if not factor.ok:
            return np.full(n, np.inf)
        # pinv = P G P with G the grounded inverse: diag needs diag(G), G T and T^T G T.
        diag_g = factor.inverse_diagonal(d * n)
        gt = factor.solve(basis)
        st = basis.T @ gt
        diag = (diag_g - 2.0 * np.sum(basis * gt, axis=1)
                + np.einsum("aj,jl,al->a", basis, st, basis))
        out: FloatArray = np.sqrt(np.maximum(diag.reshape(n, d).sum(axis=1), 0.0))
        return out

    def _observable(self, p: FloatArray, es: _EdgeSet, w: FloatArray,
                    basis: FloatArray) -> bool | None:
        """Is the information positive definite beyond the trivial motions (None: unknown)?

        Certified from the rigidity eigenvalue at the same positions:
        ``lambda_min(F) >= w_min lambda_4 / max_len^2``, ``lambda_max(F) <= w_max
        lambda_max(L)``; a ratio above 1e-12 is the library's test.
        """
        n, d = p.shape
        if basis.shape[1] < d * n - expected_rank(n, d):
            return False
        lam4 = self._lambda4_at(p, es)
        if lam4 is None:
            lam4 = self.rigidity_eigenvalue(p, es.edges)
        _, length = es.geometry(p)
        if length.min() == 0.0:
            return None
        ratio = (float(w.min()) * lam4 / float(length.max()) ** 2
                 / (float(w.max()) * es.lambda_max_laplacian_bound))
        if ratio > _OBSERVABLE_RTOL:
            return True
        return None

    # ------------------------------------------------------------------ all at once
    def analyze(self, positions: npt.ArrayLike, edges: npt.ArrayLike,
                sigmas_m: npt.ArrayLike | None = None) -> HealthReport:
        """Every health quantity of one epoch; combinatorial ones are None in 3D."""
        p = check_positions(positions)
        n, d = p.shape
        es = self._edge_set(n, edges)
        plane = d == 2
        lam4 = self.rigidity_eigenvalue(p, es.edges) if n >= 2 else 0.0
        crlb = None
        if sigmas_m is not None:
            crlb = self.crlb_anchor_free(p, es.edges, sigmas_m)
        return HealthReport(
            n_nodes=n,
            n_edges=int(es.edges.shape[0]),
            connected=self.is_connected(n, es.edges),
            algebraic_connectivity=self.algebraic_connectivity(n, es.edges),
            generically_rigid=self.generically_rigid(n, es.edges) if plane else None,
            globally_rigid=self.globally_rigid(n, es.edges) if plane else None,
            rigidity_eigenvalue=lam4,
            infinitesimally_rigid=self.is_infinitesimally_rigid(p, es.edges),
            crlb_rmse_m=crlb,
        )


def _trivial_basis(p: FloatArray) -> FloatArray:
    """Orthonormal trivial motions; in the plane in closed form (unit translations and the
    normalised rotation about the centroid, orthogonal to them), else by SVD."""
    n, d = p.shape
    if d == 2 and n >= 2:
        c = p - p.mean(axis=0)
        rot = np.stack([-c[:, 1], c[:, 0]], axis=1).reshape(-1)
        norm = float(np.linalg.norm(rot))
        if norm > 1e-8 * float(np.sqrt(n)) * max(float(np.abs(p).max()), 1e-300):
            out = np.zeros((2 * n, 3))
            out[0::2, 0] = out[1::2, 1] = 1.0 / np.sqrt(n)
            out[:, 2] = rot / norm
            return out
    return orthonormal_basis(trivial_motions(p))


def _eigenvalue_error(theta: float, theta_next: float, r: FloatArray, mr: FloatArray) -> float:
    """Estimated relative error of the Ritz value ``theta`` from its residual ``r``.

    ``theta - lambda ~= r^T (G - theta)^+ r`` (first order, the complement of the Ritz
    vector), and ``(G - theta)^+ <= lambda_5 / (lambda_5 - theta) G^+`` there; ``M r``
    (the preconditioner, an earlier epoch's exact ``G^+``) stands for ``G^+ r``, the next
    Ritz value for ``lambda_5``, with a factor 2 for both.
    """
    gap = theta_next - theta
    if not gap > 0.0 or not theta > 0.0:
        return np.inf
    return 2.0 * theta_next / gap * abs(float(r @ mr)) / theta


def _eigh(h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (ascending) and eigenvectors of a small symmetric matrix (LAPACK syevd)."""
    w, v, info = lapack.dsyevd(0.5 * (h + h.T))
    if info != 0:
        out: tuple[FloatArray, FloatArray] = np.linalg.eigh(0.5 * (h + h.T))
        return out
    return w, v


def _orth(x: FloatArray) -> FloatArray:
    """Orthonormal basis of the columns of ``x`` (SVQB twice: Gram eigendecomposition,
    directions below 1e-10 of the largest singular value dropped)."""
    for _ in range(2):
        w, v = np.linalg.eigh(x.T @ x)
        if w.size == 0 or w[-1] <= 0.0:
            return np.zeros((x.shape[0], 0))
        keep = w > 1e-20 * w[-1]
        x = x @ (v[:, keep] / np.sqrt(w[keep]))
    return x
