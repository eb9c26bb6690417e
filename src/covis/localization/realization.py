"""Realization: planar positions that best explain the ranges, in the origin/axis gauge.

Objective (both solvers): sum_k rho_c((||p_i - p_j|| - r_k) / sigma_k), rho_c the Huber
loss with threshold c = huber_m / median(sigma).  Gauge: node ``origin`` fixed at (0, 0),
node ``axis`` on the +x axis (its y fixed to 0), so 2N - 3 unknowns.

- :func:`cold_start`: classical MDS (missing distances filled by shortest paths), then
  SMACOF stress majorization on the measured pairs (optionally with random restarts).
- :func:`realize_scipy` is the cold solve: ``scipy.optimize.least_squares`` (TRF) with
  the analytic sparse Jacobian.
- :func:`realize` is the warm epoch update: Levenberg-Marquardt on the iteratively
  reweighted (Huber) normal equations, dense for small problems; for large ones the
  unknowns are renumbered once per call (reverse Cuthill-McKee: a ranging graph is
  local, so the normal matrix becomes a narrow band) and each step is a banded Cholesky
  solve (LAPACK ``pbsv``), started from the previous epoch.
- :func:`calibrate_biases` estimates constant range offsets jointly with the positions
  of several epochs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solveh_banded
from scipy.sparse.csgraph import reverse_cuthill_mckee, shortest_path

from covis.errors import LocalizationError

__all__ = [
    "BiasCalibration",
    "Realization",
    "apply_gauge",
    "calibrate_biases",
    "classical_mds",
    "cold_start",
    "realize",
    "realize_scipy",
    "smacof",
]


@dataclass(frozen=True)
class Realization:
    positions_xy: np.ndarray   # (N, 2) in the gauge frame
    residuals_m: np.ndarray    # (E,) ||p_i - p_j|| - r
    iterations: int
    converged: bool
    sigma_hat_m: float | None  # sqrt(sum res^2 / (E - (2N - 3))) when E > 2N - 3


@dataclass(frozen=True)
class BiasCalibration:
    common_m: float              # offset in every range
    per_node_m: np.ndarray       # (N,) extra offsets, range_ij = d_ij + common + b_i + b_j
    positions_xy: np.ndarray     # (K, N, 2) per snapshot
    sigma_hat_m: float | None
    per_edge_m: np.ndarray | None = None   # (E,) extra per-edge offsets (mode per_edge)


def classical_mds(n_nodes: int, edges: np.ndarray, distances_m: np.ndarray, dim: int = 2
                  ) -> np.ndarray:
    """Classical (Torgerson) MDS; missing pairs get graph shortest-path distances."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.maximum(np.asarray(distances_m, dtype=float), 1e-9)
    g = sp.csr_array((w, (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes))
    dist = shortest_path(g, directed=False)
    if not np.all(np.isfinite(dist)):
        raise LocalizationError("MDS needs a connected ranging graph")
    j = np.eye(n_nodes) - 1.0 / n_nodes
    b = -0.5 * j @ (dist**2) @ j
    vals, vecs = np.linalg.eigh(b)
    idx = np.argsort(vals)[::-1][:dim]
    return np.asarray(vecs[:, idx] * np.sqrt(np.maximum(vals[idx], 0.0)))


def smacof(n_nodes: int, edges: np.ndarray, distances_m: np.ndarray, init_xy: np.ndarray,
           *, weights: np.ndarray | None = None, iterations: int = 300, tol: float = 1e-7
           ) -> np.ndarray:
    """Stress majorization (SMACOF) on the measured pairs only, from ``init_xy``.

    Minimizes sum_k w_k (||p_i - p_j|| - d_k)^2 by Guttman transforms; each step cannot
    increase the stress, and it untangles the fold-overs a shortest-path MDS start often
    has on sparse graphs.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    d = np.asarray(distances_m, dtype=float)
    w = np.ones(len(e)) if weights is None else np.asarray(weights, dtype=float)
    i, j = e[:, 0], e[:, 1]
    v = sp.csr_array((np.concatenate([-w, -w]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                     shape=(n_nodes, n_nodes)).toarray()
    v[np.diag_indices(n_nodes)] = -v.sum(axis=1)
    v_pinv = np.linalg.pinv(v + 1.0 / n_nodes) - 1.0 / n_nodes   # V^+ (V has the 1-vector null)
    x = np.asarray(init_xy, dtype=float).copy()
    prev = np.inf
    for _ in range(iterations):
        diff = x[i] - x[j]
        dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        stress = float(np.sum(w * (dist - d) ** 2))
        if prev - stress <= tol * max(prev, 1e-300):
            break
        prev = stress
        ratio = w * d / np.maximum(dist, 1e-12)
        b = sp.csr_array((np.concatenate([-ratio, -ratio]),
                          (np.concatenate([i, j]), np.concatenate([j, i]))),
                         shape=(n_nodes, n_nodes)).toarray()
        b[np.diag_indices(n_nodes)] = -b.sum(axis=1)
        x = v_pinv @ (b @ x)
    return np.asarray(x)


def cold_start(n_nodes: int, edges: np.ndarray, distances_m: np.ndarray, *,
               rng: np.random.Generator | None = None, restarts: int = 0) -> np.ndarray:
    """Initial positions: classical MDS (shortest-path fill), then SMACOF; with ``rng``,
    ``restarts`` extra random SMACOF starts, the lowest stress kept."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    d = np.asarray(distances_m, dtype=float)
    best = smacof(n_nodes, e, d, classical_mds(n_nodes, e, d))

    def stress(x: np.ndarray) -> float:
        return float(np.sum((np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) - d) ** 2))

    best_s = stress(best)
    if rng is not None:
        scale = float(np.max(d)) if len(d) else 1.0
        for _ in range(restarts):
            x = smacof(n_nodes, e, d, rng.uniform(-scale, scale, (n_nodes, 2)))
            s = stress(x)
            if s < best_s:
                best, best_s = x, s
    return best


def apply_gauge(positions_xy: np.ndarray, origin: int, axis: int) -> np.ndarray:
    """Translate ``origin`` to (0, 0) and rotate ``axis`` onto +x (no mirroring)."""
    p = np.asarray(positions_xy, dtype=float) - positions_xy[origin]
    ang = np.arctan2(p[axis, 1], p[axis, 0])
    c, s = np.cos(-ang), np.sin(-ang)
    out = p @ np.array([[c, -s], [s, c]]).T
    out[origin] = 0.0
    out[axis, 1] = 0.0
    return np.asarray(out)


class _Problem:
    """Index bookkeeping shared by the solvers: which coordinates are free."""

    def __init__(self, n_nodes: int, edges: np.ndarray, origin: int, axis: int) -> None:
        if origin == axis:
            raise LocalizationError("origin and axis nodes must differ")
        self.n = n_nodes
        self.edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        col = np.full((n_nodes, 2), -1, dtype=np.int64)
        free = np.ones((n_nodes, 2), dtype=bool)
        free[origin] = False
        free[axis, 1] = False
        col[free] = np.arange(int(free.sum()))
        self.col = col
        self.n_vars = int(free.sum())
        self.free = free
        i, j = self.edges[:, 0], self.edges[:, 1]
        e = len(self.edges)
        # Jacobian entries: row k, for (i, x), (i, y), (j, x), (j, y)
        cols = np.stack([col[i, 0], col[i, 1], col[j, 0], col[j, 1]], axis=1)
        rows = np.repeat(np.arange(e), 4).reshape(e, 4)
        self.mask = cols >= 0
        self.rows = rows[self.mask]
        self.cols = cols[self.mask]
        # normal-equation pattern: the 4 x 4 block of each edge (free columns only)
        pa, pb = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
        self._pa, self._pb = pa.ravel(), pb.ravel()
        self.h_mask = self.mask[:, self._pa] & self.mask[:, self._pb]
        self.h_rows = cols[:, self._pa][self.h_mask]
        self.h_cols = cols[:, self._pb][self.h_mask]
        self.cols4 = cols

    def band(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Banded layout of H after a reverse Cuthill-McKee renumbering of the unknowns.

        Returns ``(perm, keep, flat, b)``: unknown ``perm[k]`` is the k-th in the band
        order; the normal-equation entries ``keep`` (upper triangle in that order) go to
        position ``flat`` of the ``(b + 1, n_vars)`` upper band storage of
        ``scipy.linalg.solveh_banded``; ``b`` is the bandwidth.
        """
        nv = self.n_vars
        pattern = sp.csr_matrix((np.ones(len(self.h_rows)), (self.h_rows, self.h_cols)),
                                shape=(nv, nv))
        perm = np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), dtype=np.int64)
        rank = np.empty(nv, dtype=np.int64)
        rank[perm] = np.arange(nv)
        r, c = rank[self.h_rows], rank[self.h_cols]
        keep = r <= c
        b = int(np.max(c[keep] - r[keep], initial=0))
        flat = (b + r[keep] - c[keep]) * nv + c[keep]
        return perm, np.flatnonzero(keep), flat, b

    def normal_equations(self, u: np.ndarray, inv_sigma: np.ndarray, w: np.ndarray,
                         psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Entries of H = J^T diag(w) J (on the fixed pattern h_rows, h_cols), g = J^T psi."""
        v = np.concatenate([u, -u], axis=1) * inv_sigma[:, None]          # (E, 4)
        hv = (v[:, self._pa] * v[:, self._pb] * w[:, None])[self.h_mask]
        g = np.bincount(self.cols, weights=(v * psi[:, None])[self.mask], minlength=self.n_vars)
        diag = np.bincount(self.cols, weights=(v * v * w[:, None])[self.mask],
                           minlength=self.n_vars)
        return hv, g, diag

    def pack(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p[self.free], dtype=float)

    def unpack(self, x: np.ndarray) -> np.ndarray:
        p = np.zeros((self.n, 2))
        p[self.free] = x
        return p

    def geometry(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.unpack(x)
        diff = p[self.edges[:, 0]] - p[self.edges[:, 1]]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        u = diff / np.maximum(d, 1e-12)[:, None]
        return d, u

    def jac_values(self, u: np.ndarray, inv_sigma: np.ndarray) -> np.ndarray:
        v = np.concatenate([u, -u], axis=1) * inv_sigma[:, None]
        return np.asarray(v[self.mask])

    def jac_sparse(self, u: np.ndarray, inv_sigma: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix((self.jac_values(u, inv_sigma), (self.rows, self.cols)),
                             shape=(len(self.edges), self.n_vars))


def _huber_weights(e: np.ndarray, c: float) -> np.ndarray:
    a = np.abs(e)
    return np.where(a <= c, 1.0, c / np.maximum(a, 1e-300))


def _huber_cost(e: np.ndarray, c: float) -> float:
    a = np.abs(e)
    return float(np.sum(np.where(a <= c, 0.5 * a * a, c * a - 0.5 * c * c)))


def _sigma_hat(res: np.ndarray, n_nodes: int) -> float | None:
    dof = len(res) - (2 * n_nodes - 3)
    return float(np.sqrt(np.sum(res**2) / dof)) if dof > 0 else None


def _inputs(edges: np.ndarray, ranges_m: np.ndarray, sigmas_m: np.ndarray | float | None,
            huber_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    r = np.asarray(ranges_m, dtype=float).reshape(-1)
    if len(r) != len(np.asarray(edges).reshape(-1, 2)):
        raise LocalizationError("ranges and edges differ in length")
    s = np.broadcast_to(np.asarray(1.0 if sigmas_m is None else sigmas_m, dtype=float),
                        r.shape).copy()
    if np.any(~np.isfinite(r)) or np.any(s <= 0):
        raise LocalizationError("ranges must be finite and sigmas positive")
    c = huber_m / float(np.median(s))
    return r, 1.0 / s, c


def realize_scipy(
    n_nodes: int, edges: np.ndarray, ranges_m: np.ndarray, sigmas_m: np.ndarray | float | None,
    origin: int, axis: int, *, init_xy: np.ndarray | None = None, huber_m: float = 0.2,
    max_nfev: int | None = None, tolerance: float = 1e-10,
) -> Realization:
    """Cold solve with scipy's TRF (Huber loss, analytic sparse Jacobian); MDS init."""
    prob = _Problem(n_nodes, edges, origin, axis)
    r, inv_s, c = _inputs(prob.edges, ranges_m, sigmas_m, huber_m)
    if init_xy is None:
        init_xy = cold_start(n_nodes, prob.edges, r)
    x0 = prob.pack(apply_gauge(init_xy, origin, axis))

    def fun(x: np.ndarray) -> np.ndarray:
        d, _ = prob.geometry(x)
        return np.asarray((d - r) * inv_s)

    dense = prob.n_vars <= 250

    def jac(x: np.ndarray) -> sp.csr_matrix | np.ndarray:
        _, u = prob.geometry(x)
        js = prob.jac_sparse(u, inv_s)
        return js.toarray() if dense else js

    from scipy.optimize import least_squares  # lazy: seconds to import

    sol = least_squares(fun, x0, jac=jac, loss="huber", f_scale=c, method="trf",
                        tr_solver="exact" if dense else "lsmr",
                        x_scale="jac", ftol=tolerance, xtol=tolerance, gtol=tolerance,
                        max_nfev=max_nfev)
    p = prob.unpack(sol.x)
    res = sol.fun / inv_s
    return Realization(p, res, int(sol.nfev), bool(sol.success), _sigma_hat(res, n_nodes))


def realize(
    n_nodes: int, edges: np.ndarray, ranges_m: np.ndarray, sigmas_m: np.ndarray | float | None,
    origin: int, axis: int, *, init_xy: np.ndarray | None = None, huber_m: float = 0.2,
    max_iterations: int = 20, tolerance_m: float = 1e-4,
) -> Realization:
    """Warm update: Huber-IRLS Levenberg-Marquardt from ``init_xy`` (MDS if None)."""
    prob = _Problem(n_nodes, edges, origin, axis)
    r, inv_s, c = _inputs(prob.edges, ranges_m, sigmas_m, huber_m)
    if init_xy is None:
        init_xy = cold_start(n_nodes, prob.edges, r)
    x = prob.pack(apply_gauge(init_xy, origin, axis))
    dense = prob.n_vars <= 250
    if not dense:
        perm, keep, flat, bw = prob.band()
        dense = 4 * (bw + 1) > prob.n_vars   # a wide band: the dense solve is cheaper
    d, u = prob.geometry(x)
    e = (d - r) * inv_s
    cost = _huber_cost(e, c)
    lam = 1e-4
    newton = False
    prev_cost = cost
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        # Newton weights of the Huber loss: rho'' = 1 inside, ~0 outside (kept slightly
        # positive for conditioning); gradient psi(e) = clip(e, -c, c)
        # (IRLS weights c/|e| outside while far from the optimum: a majorizer, robust
        # from poor starts; Newton weights near it: fast final convergence)
        inside = np.abs(e) <= c
        w = np.where(inside, 1.0, (1e-3 if newton else 1.0) * _huber_weights(e, c))
        psi = np.clip(e, -c, c)
        hv, g, diag = prob.normal_equations(u, inv_s, w, psi)
        if dense:
            h = np.bincount(prob.h_rows * prob.n_vars + prob.h_cols, weights=hv,
                            minlength=prob.n_vars**2).reshape(prob.n_vars, prob.n_vars)
        else:
            ab = np.bincount(flat, weights=hv[keep],
                             minlength=(bw + 1) * prob.n_vars).reshape(bw + 1, prob.n_vars)
            g_band = g[perm]
            diag_band = diag[perm]
        improved = False
        for _ in range(10):
            try:
                if dense:
                    damp = lam * np.maximum(diag, 1e-12)
                    dx = -np.linalg.solve(h + np.diag(damp), g)
                else:   # SPD band: Cholesky (LAPACK pbsv) in the band order
                    damped = ab.copy()
                    damped[bw] += lam * np.maximum(diag_band, 1e-12)
                    dx = np.empty(prob.n_vars)
                    dx[perm] = -solveh_banded(damped, g_band, overwrite_ab=True,
                                              check_finite=False)
            except (np.linalg.LinAlgError, RuntimeError):
                lam *= 10.0
                continue
            xn = x + dx
            dn, un = prob.geometry(xn)
            en = (dn - r) * inv_s
            cn = _huber_cost(en, c)
            if cn <= cost:
                x, d, u, e, cost = xn, dn, un, en, cn
                lam = max(lam / 3.0, 1e-9)
                improved = True
                break
            lam *= 4.0
        step = float(np.max(np.abs(dx), initial=0.0))
        if not improved and newton:
            newton, lam = False, 1e-4    # retry with the IRLS majorizer before giving up
            continue
        if not improved or step < tolerance_m or (step < 1e3 * tolerance_m and it > 1
                                                   and prev_cost - cost <= 1e-10 * cost):
            converged = True
            break
        if prev_cost - cost <= 0.01 * cost:   # IRLS slowing down: go Newton
            newton = True
        prev_cost = cost
    p = prob.unpack(x)
    res = d - r
    return Realization(p, res, it, converged, _sigma_hat(res, n_nodes))


def calibrate_biases(
    n_nodes: int, edges: np.ndarray, ranges_m: np.ndarray, sigmas_m: np.ndarray | float | None,
    origin: int, axis: int, *, init_xy: np.ndarray, mode: str = "common",
    prior_sigma_m: float = 0.05, huber_m: float = 0.2,
) -> BiasCalibration:
    """Joint positions (K snapshots) + range offsets from the ranges alone.

    ``ranges_m`` is (K, E) with NaN where an edge has no range in a snapshot;
    ``init_xy`` (K, N, 2).  Model: r_ij = ||p_i - p_j|| + common + b_i + b_j, with
    b = 0 (``common``) or b ~ N(0, prior_sigma_m^2) (``per_node``); or
    r_ij = ||p_i - p_j|| + common + b_ij (``per_edge``, same prior).  A common offset is
    observable because it does not scale with distance; it needs ranges of varied
    length (and more edges than 2N - 2).  Per-node and per-edge offsets need several
    snapshots of a moving team to be well determined (on one static geometry a node's
    offset trades against a radial shift of the node).
    """
    prob = _Problem(n_nodes, edges, origin, axis)
    rr = np.atleast_2d(np.asarray(ranges_m, dtype=float))
    k_snap, e_n = rr.shape
    ss = np.broadcast_to(np.asarray(1.0 if sigmas_m is None else sigmas_m, dtype=float),
                         rr.shape)
    ok = np.isfinite(rr)
    c = huber_m / float(np.median(ss[ok]))
    nv = prob.n_vars
    if mode not in ("common", "per_node", "per_edge"):
        raise LocalizationError(f"unknown bias mode {mode!r}")
    n_b = {"per_node": n_nodes, "per_edge": e_n}.get(mode, 0)
    init = np.asarray(init_xy, dtype=float).reshape(k_snap, n_nodes, 2)
    x0 = np.concatenate([*(prob.pack(apply_gauge(init[k], origin, axis)) for k in range(k_snap)),
                         np.zeros(1 + n_b)])
    kk, ee = np.nonzero(ok)
    r_obs, inv_s = rr[ok], 1.0 / ss[ok]
    ei, ej = prob.edges[ee, 0], prob.edges[ee, 1]
    m = len(r_obs)

    def fun(x: np.ndarray) -> np.ndarray:
        out = np.empty(m + n_b)
        com = x[k_snap * nv]
        b = x[k_snap * nv + 1:]
        for k in range(k_snap):
            sel = kk == k
            d, _ = prob.geometry(x[k * nv:(k + 1) * nv])
            pred = d[ee[sel]] + com
            if mode == "per_node":
                pred = pred + b[ei[sel]] + b[ej[sel]]
            elif mode == "per_edge":
                pred = pred + b[ee[sel]]
            out[:m][sel] = (pred - r_obs[sel]) * inv_s[sel]
        if n_b:
            out[m:] = b / prior_sigma_m   # in sigma units like the ranges (Huber core)
        return out

    def jac(x: np.ndarray) -> sp.csr_matrix:
        rows_l, cols_l, vals_l = [], [], []
        for k in range(k_snap):
            sel = np.nonzero(kk == k)[0]
            _, u = prob.geometry(x[k * nv:(k + 1) * nv])
            vals = np.concatenate([u[ee[sel]], -u[ee[sel]]], axis=1) * inv_s[sel][:, None]
            cols = np.stack([prob.col[ei[sel], 0], prob.col[ei[sel], 1],
                             prob.col[ej[sel], 0], prob.col[ej[sel], 1]], axis=1)
            msk = cols >= 0
            rows_l.append(np.repeat(sel, 4).reshape(-1, 4)[msk])
            cols_l.append(cols[msk] + k * nv)
            vals_l.append(vals[msk])
        rows_l.append(np.arange(m))
        cols_l.append(np.full(m, k_snap * nv))
        vals_l.append(inv_s)
        if n_b:
            for end in ((ei, ej) if mode == "per_node" else (ee,)):
                rows_l.append(np.arange(m))
                cols_l.append(k_snap * nv + 1 + end)
                vals_l.append(inv_s)
            rows_l.append(m + np.arange(n_b))
            cols_l.append(k_snap * nv + 1 + np.arange(n_b))
            vals_l.append(np.full(n_b, 1.0 / prior_sigma_m))
        return sp.csr_matrix((np.concatenate(vals_l), (np.concatenate(rows_l),
                              np.concatenate(cols_l))), shape=(m + n_b, len(x0)))

    from scipy.optimize import least_squares  # lazy: seconds to import

    sol = least_squares(fun, x0, jac=jac, loss="huber", f_scale=c, method="trf",
                        x_scale="jac", ftol=1e-10, xtol=1e-10, gtol=1e-10)
    x = sol.x
    pos = np.stack([prob.unpack(x[k * nv:(k + 1) * nv]) for k in range(k_snap)])
    b = np.asarray(x[k_snap * nv + 1:], dtype=float)
    res = sol.fun[:m] / inv_s
    dof = m - k_snap * nv - 1 - n_b
    sig = float(np.sqrt(np.sum(res**2) / dof)) if dof > 0 else None
    per_node = b if mode == "per_node" else np.zeros(n_nodes)
    per_edge = b if mode == "per_edge" else None
    return BiasCalibration(float(x[k_snap * nv]), per_node, pos, sig, per_edge)


