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

The warm eigenvalue iteration and the CRLB (assembly, factorisation, inverse diagonal,
projection) each run as one compiled call (:mod:`covis.graph._health_jit`, numba, imported
on first use): at N = 200 their arithmetic is small and the cost was the ~100 NumPy and
LAPACK calls per epoch.
In the plane, what depends on the positions alone (edge vectors, lengths, the trivial
motions and the pinned coordinates' conditioning) is a third compiled call per epoch
(:func:`covis.graph._health_jit.plane_epoch`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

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
_BLOCK_NODES = 16
"""BFS levels merged until a block holds this many nodes (smaller than the library's 30:
with the compiled kernel the cubic block cost matters more than the per-block overhead;
about 10 % faster at N = 200, k = 10)."""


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
        self._pinned_ok: tuple[FloatArray, bool] | None = None
        self._blocks: tuple[IndexArray, ...] | bool | None = False  # False: not computed
        self._patterns: dict[tuple[int, bytes], BlockPattern] = {}
        self._geometry: tuple[bytes, FloatArray, FloatArray] | None = None
        self.ends = (np.ascontiguousarray(e[:, 0]), np.ascontiguousarray(e[:, 1]))
        self._flat: dict[tuple[int, bytes], _FlatPattern] = {}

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

    def pinned(self, basis: FloatArray) -> npt.NDArray[np.intp]:
        """Coordinates to pin: the cached choice while ``basis`` stays well conditioned on it."""
        if self._pinned is not None and self._pinned.size == basis.shape[1]:
            if self._pinned_ok is not None and self._pinned_ok[0] is basis:
                if self._pinned_ok[1]:  # conditioning measured with the basis (plane_epoch)
                    return self._pinned
            else:
                sv = np.linalg.svd(basis[self._pinned], compute_uv=False)
                if sv[-1] > 0.25 * sv[0]:
                    return self._pinned
        self._pinned = pinned_coordinates(basis)
        self._pinned_ok = None
        return self._pinned

    def set_epoch(self, key: bytes, diff: FloatArray, length: FloatArray, basis: FloatArray,
                  sv_ratio: float) -> None:
        """Store the geometry and the pinned coordinates' conditioning computed together
        (:func:`covis.graph._health_jit.plane_epoch`) for the positions of ``key``."""
        self._geometry = (key, diff, length)
        self._pinned_ok = (basis, sv_ratio > 0.25)

    def pattern(self, d: int, pinned: IndexArray) -> BlockPattern | None:
        """Block-tridiagonal pattern (BFS levels of the edge set) minus ``pinned``;
        None when the graph is not connected."""
        if self._blocks is False:
            self._blocks = bfs_blocks(self.n, self.edges, _BLOCK_NODES)
        if self._blocks is None or self._blocks is True:
            return None
        key = (d, pinned.tobytes())
        if key not in self._patterns:
            self._patterns[key] = block_pattern(self.n, d, self.edges, self._blocks, pinned)
        return self._patterns[key]

    def flat_pattern(self, d: int, pinned: IndexArray) -> _FlatPattern | None:
        """:meth:`pattern` as the arrays of the compiled CRLB kernel (cached)."""
        key = (d, pinned.tobytes())
        if key not in self._flat:
            pattern = self.pattern(d, pinned)
            if pattern is None:
                return None
            self._flat[key] = _FlatPattern.of(pattern)
        return self._flat[key]

    def factor(self, p: FloatArray, w: FloatArray, unit: bool,
               basis: FloatArray) -> BlockTridiagonalCholesky | None:
        """Exact factorisation of the grounded ``R^T diag(w) R``; None if disconnected."""
        pattern = self.pattern(p.shape[1], self.pinned(basis))
        if pattern is None:
            return None
        return BlockTridiagonalCholesky(pattern, assemble(pattern, self.outer(p, w, unit)))


@dataclass(frozen=True, eq=False)
class _FlatPattern:
    """A :class:`BlockPattern` flattened for :func:`covis.graph._health_jit.crlb_pinv_diagonal`."""

    target: npt.NDArray[np.int64]
    size: int
    sizes: npt.NDArray[np.int64]
    diag_offset: npt.NDArray[np.int64]
    off_offset: npt.NDArray[np.int64]
    tail: npt.NDArray[np.int64]
    coords: npt.NDArray[np.int64]
    coords_ptr: npt.NDArray[np.int64]
    rows: npt.NDArray[np.int64]
    rows_ptr: npt.NDArray[np.int64]
    buffer: FloatArray
    """Work space of the blocks (reused: no fresh pages every epoch)."""

    @staticmethod
    def of(pattern: BlockPattern) -> _FlatPattern:
        target = np.full(pattern.keep.size, -1, dtype=np.int64)
        target[pattern.keep] = pattern.target
        sizes = np.array([c.size for c in pattern.coords], dtype=np.int64)
        rows = [r.astype(np.int64) for r in pattern.rows_next]
        return _FlatPattern(
            target=target, size=int(pattern.size), sizes=sizes,
            diag_offset=np.asarray(pattern.diag_offset, dtype=np.int64),
            off_offset=np.asarray([*pattern.off_offset, 0], dtype=np.int64),
            tail=np.asarray([*pattern.tail, 0], dtype=np.int64),
            coords=np.concatenate(pattern.coords).astype(np.int64),
            coords_ptr=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
            rows=np.concatenate([np.zeros(0, np.int64), *rows]),
            rows_ptr=np.concatenate([[0], np.cumsum([r.size for r in rows])]).astype(np.int64),
            buffer=np.zeros(int(pattern.size)))


def _jit() -> Any:
    """The compiled kernels (imported on first use: numba is slow to import)."""
    from covis.graph import _health_jit

    return _health_jit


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


@dataclass(frozen=True, eq=False)
class _Sigmas:
    """The last checked range sigmas and their Fisher weights."""

    raw: bytes
    shape: tuple[int, ...]
    sigmas_m: FloatArray
    weight: FloatArray
    weight_min: float
    weight_max: float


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
        self._basis_cache: tuple[bytes, FloatArray, FloatArray] | None = None
        self._last_positions: tuple[bytes, FloatArray] | None = None
        self._last_sigmas: _Sigmas | None = None
        self._random: FloatArray | None = None
        self._work_buffer: FloatArray | None = None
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
        p = self._positions(positions)
        n, d = p.shape
        es = self._edge_set(n, edges)
        if n <= d + 1 or es.edges.shape[0] == 0:
            return rigidity_eigenvalue(p, es.edges)
        basis = self._basis(p, es)
        if basis.shape[1] < d * n - expected_rank(n, d):
            return 0.0  # positions do not span R^d: never infinitesimally rigid
        value = self._lobpcg(basis, es, p)
        assert self._key is not None
        self._last_lambda4 = (self._key, p.tobytes(), value)
        return value

    def _positions(self, positions: npt.ArrayLike) -> FloatArray:
        """``check_positions``, skipped when the values are those of the last call."""
        p = np.asarray(positions, dtype=np.float64)
        last = self._last_positions
        if last is not None and p.shape == last[1].shape and p.tobytes() == last[0]:
            return last[1]
        p = check_positions(p).copy()
        self._last_positions = (p.tobytes(), p)
        return p

    def _sigmas(self, sigmas_m: npt.ArrayLike, n_edges: int) -> _Sigmas:
        """``check_sigmas`` and the Fisher weights ``1 / sigma^2`` (cached for the last values)."""
        raw = np.asarray(sigmas_m, dtype=np.float64)
        last = self._last_sigmas
        if last is not None and last.sigmas_m.shape[0] == n_edges and raw.shape == last.shape \
                and raw.tobytes() == last.raw:
            return last
        s = check_sigmas(raw, n_edges).copy()
        w = 1.0 / s**2
        self._last_sigmas = _Sigmas(raw.tobytes(), raw.shape, s, w, float(w.min()),
                                    float(w.max()))
        return self._last_sigmas

    def _basis(self, p: FloatArray, es: _EdgeSet) -> FloatArray:
        """Orthonormal trivial motions at ``p`` (cached for the last positions); in the plane
        computed in one compiled call with the edge geometry and the pinned coordinates'
        conditioning (:func:`covis.graph._health_jit.plane_epoch`)."""
        return self._basis_and_rows(p, es)[0]

    def _basis_and_rows(self, p: FloatArray, es: _EdgeSet) -> tuple[FloatArray, FloatArray]:
        key = p.tobytes()
        if self._basis_cache is None or self._basis_cache[0] != key:
            n, d = p.shape
            n_edges = es.edges.shape[0]
            if d == 2 and n >= 2 and n_edges:
                diff, length = np.empty((n_edges, 2)), np.empty(n_edges)
                basis, rows = np.empty((2 * n, 3)), np.empty((3, 2 * n))
                pinned = es._pinned if es._pinned is not None else np.zeros(0, np.intp)
                ratio = float(_jit().plane_epoch(p, *es.ends, pinned, diff, length, basis,
                                                 rows))
                if ratio >= 0.0:
                    es.set_epoch(key, diff, length, basis, ratio)
                    self._basis_cache = (key, basis, rows)
                    return basis, rows
            basis = _trivial_basis(p)
            self._basis_cache = (key, basis, np.ascontiguousarray(basis.T))
        return self._basis_cache[1], self._basis_cache[2]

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

    def _work(self, n: int, m0: int) -> FloatArray:
        """Reusable basis buffer of the eigenvalue kernel, (m0 + _MAX_ITERATIONS, n)."""
        rows = m0 + _MAX_ITERATIONS
        if self._work_buffer is None or self._work_buffer.shape[1] != n or (
                self._work_buffer.shape[0] < rows):
            self._work_buffer = np.empty((max(rows, _KEEP + _MAX_ITERATIONS), n))
        return self._work_buffer

    def _random_rows(self, n: int, k: int) -> FloatArray:
        """The same ``k`` seeded random start vectors (rows) for every call of one size."""
        if self._random is None or self._random.shape[1] != n:
            self._random = np.ascontiguousarray(
                np.random.default_rng(0).standard_normal((n, _KEEP)).T)
        return self._random[:k]

    def _lobpcg(self, t: FloatArray, es: _EdgeSet, p: FloatArray) -> float:
        """Smallest eigenvalue of ``R^T R`` on the complement of ``t`` (preconditioned, warm;
        the iteration is one compiled call, :func:`covis.graph._health_jit.warm_eigen`)."""
        n = t.shape[0]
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
        jit = _jit()
        # Subspace: the previous epoch's _KEEP lowest Ritz vectors (seeded random when cold),
        # as rows; each iteration adds the preconditioned residual of the lowest Ritz pair.
        x0 = self._x_prev
        start = x0 if x0 is not None and x0.shape[1] == n else self._random_rows(n, _KEEP)
        diff, _ = es.geometry(p)
        diff = np.ascontiguousarray(diff)
        t_rows = self._basis_and_rows(p, es)[1]
        ei, ej = es.ends
        theta, status, iterations, basis = jit.warm_eigen(
            ei, ej, diff, t_rows, self._prec.pinv, start, _MAX_ITERATIONS,
            -1 if fresh else _STALE_ITERATIONS, _KEEP, _RTOL, _GAP_RTOL, _EIG_RTOL,
            self._work(n, start.shape[0]))
        self.last_iterations = int(iterations)
        if status == jit.STALE:  # slow: refactor at these positions and go on from the basis
            if not self._preconditioner(t, es, p):
                self._x_prev = None
                return 0.0
            theta, status, iterations, basis = jit.warm_eigen(
                ei, ej, diff, t_rows, self._prec.pinv, basis, _MAX_ITERATIONS - iterations,
                -1, _KEEP, _RTOL, _GAP_RTOL, _EIG_RTOL, self._work(n, basis.shape[0]))
            self.last_iterations += int(iterations)
        if status == jit.CONVERGED:
            self._x_prev = basis
            return max(float(theta), 0.0)
        self._x_prev = None
        # Not converged (a near-zero or clustered eigenvalue): the library function decides.
        return rigidity_eigenvalue(p, es.edges)

    def is_infinitesimally_rigid(self, positions: npt.ArrayLike, edges: npt.ArrayLike) -> bool:
        """As :func:`~covis.graph.is_infinitesimally_rigid`, certified from lambda_4."""
        p = self._positions(positions)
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
        p = self._positions(positions)
        n, d = p.shape
        es = self._edge_set(n, edges)
        sig = self._sigmas(sigmas_m, es.edges.shape[0])
        s, w = sig.sigmas_m, sig.weight
        if n <= d + 1 or es.edges.shape[0] == 0:
            return crlb_anchor_free(p, es.edges, s)
        basis = self._basis(p, es)
        observable = self._observable(p, es, sig.weight_min, sig.weight_max, basis)
        if observable is None:
            return crlb_anchor_free(p, es.edges, s)
        if not observable:
            return np.full(n, np.inf)
        flat = es.flat_pattern(d, es.pinned(basis))
        if flat is None:
            return crlb_anchor_free(p, es.edges, s)
        diff, length = es.geometry(p)
        # pinv = P G P with G the grounded inverse: diag(G), G T and T^T G T, in one call
        ok, diag = _jit().crlb_pinv_diagonal(
            *es.ends, np.ascontiguousarray(diff), length, w, flat.target, flat.size,
            flat.sizes, flat.diag_offset, flat.off_offset, flat.tail, flat.coords,
            flat.coords_ptr, flat.rows, flat.rows_ptr, np.ascontiguousarray(basis), flat.buffer)
        if not ok:
            return np.full(n, np.inf)
        out: FloatArray = np.sqrt(np.maximum(diag.reshape(n, d).sum(axis=1), 0.0))
        return out

    def _observable(self, p: FloatArray, es: _EdgeSet, w_min: float, w_max: float,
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
        ratio = (w_min * lam4 / float(length.max()) ** 2
                 / (w_max * es.lambda_max_laplacian_bound))
        if ratio > _OBSERVABLE_RTOL:
            return True
        return None

    # ------------------------------------------------------------------ all at once
    def analyze(self, positions: npt.ArrayLike, edges: npt.ArrayLike,
                sigmas_m: npt.ArrayLike | None = None) -> HealthReport:
        """Every health quantity of one epoch; combinatorial ones are None in 3D."""
        p = self._positions(positions)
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
