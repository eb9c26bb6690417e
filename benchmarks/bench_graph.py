"""Ranging-graph health, rigidity eigenvalue, 3-connectivity and `covis rigidity` at scale.

Instances: N nodes uniform in a square, each joined to its k nearest neighbours (symmetric
union), the first seed whose graph is generically rigid (pebble game). Run with one BLAS
thread (``OPENBLAS_NUM_THREADS=1``; the summary records the setting; the ``covis rigidity``
subprocesses get it explicitly). CPU time (``time.process_time``) is the one-core cost on
this shared machine; wall time and the 1-minute load average are recorded beside it. Every
comparison runs both sides on the same inputs, interleaved (A, B, A, B, ...), and checks
that the answers agree.

1. ``health``: the localizer's per-epoch record at N = 200, k = 10 (~10 neighbours):
   connectivity, lambda_2, generic rigidity, global rigidity, rigidity eigenvalue,
   infinitesimal rigidity, per-node CRLB. Baseline: the library functions, called the way
   ``localization/pipeline.py`` calls them today. Fast: the same calls on one
   ``HealthAnalyzer``. 25 epochs of a random walk (0.5 % of the mean edge per step, the
   edge set fixed); the first epoch (cold) is reported apart, the median of the rest is the
   warm time (the mean beside it includes the occasional refactorisation of the eigenvalue's
   preconditioner). The compiled kernels are loaded before the first epoch. Target: warm < 5 ms.
2. ``eigen``: rigidity eigenvalue (W = I, rows p_i - p_j) at N = 200, 1000, 5000, k = 8:
   ``rigidity_eigenvalue`` against scipy ``eigsh`` in shift-invert mode (k = 4 eigenvalues
   nearest sigma = -1e-6 * mean diagonal, tol 1e-10; the fourth is lambda_4), median of
   5 interleaved runs. Target: ratio <= 0.7. scipy is loaded here, so the library takes
   the sparse LU and ARPACK; beside it (``numpy_path_*``, up to 3000 nodes) the NumPy
   block-tridiagonal path that a process without scipy (`covis rigidity`) runs.
3. ``triconn``: 3-connectivity at N = 1000 and 5000, k = 8: covis (one DFS) against the
   per-vertex check (graph minus v biconnected, for every v) in igraph's C code and, at
   N = 1000, in networkx; at N = 200 also against the vertex-connectivity value
   (igraph's ``Graph.vertex_connectivity()`` and networkx's ``node_connectivity``, both
   max-flow based; 3-connected iff the value is >= 3; at N = 1000 igraph's takes over
   10 minutes here).
4. ``cli``: ``covis rigidity`` as a subprocess (process start to JSON, child CPU time) on
   N = 20, 1000, 5000 (k = 8, sigma 0.1), after one warm-up run, with bytecode caching
   on in the child (an installed package's modules are compiled once). Targets: 20 nodes < 0.5 s; N = 1000 < 0.5 s and
   N = 5000 < 3 s beyond the 20-node run. The JSON's agreement with the previous
   implementation (values within 1e-9 relative) is checked on stored outputs, not here:
   the old code takes minutes at these sizes.

``COVIS_BENCH_GRAPH_SECTIONS`` (comma-separated, e.g. ``triconn``) runs only those sections.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from benchmarks._common import BenchResult
from covis import graph as g

HEALTH_N, HEALTH_K, HEALTH_EPOCHS = 200, 10, 25
EIGEN_SIZES = (200, 1000, 5000)
TRICONN_SIZES = (1000, 5000)
CONNECTIVITY_SIZES = (200,)
CLI_SIZES = (20, 1000, 5000)


def knn_graph(n: int, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 2) and the symmetric k-NN edge list (E, 2), i < j."""
    p = rng.uniform(0.0, np.sqrt(n), size=(n, 2))
    k = min(k, n - 1)
    _, idx = cKDTree(p).query(p, k=k + 1)
    pairs = np.stack([np.repeat(np.arange(n), k), idx[:, 1:].reshape(-1)], axis=1)
    return p, np.unique(np.sort(pairs, axis=1), axis=0).astype(np.int64)


def rigid_instance(n: int, k: int) -> tuple[int, np.ndarray, np.ndarray]:
    for seed in range(100):
        p, e = knn_graph(n, k, np.random.default_rng(seed))
        if g.pebble_game(n, e, components=False).generically_rigid:
            return seed, p, e
    raise RuntimeError(f"no rigid k-NN instance for N={n}")


def _cpu_wall(fn: Any) -> tuple[float, float, Any]:
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return 1e3 * (time.process_time() - c0), 1e3 * (time.perf_counter() - w0), out


# ---------------------------------------------------------------------------- health
def _library_record(p: np.ndarray, e: np.ndarray, s: np.ndarray) -> tuple[Any, ...]:
    n = len(p)
    return (g.is_connected(n, e), g.algebraic_connectivity(n, e), g.generically_rigid(n, e),
            g.globally_rigid(n, e), g.rigidity_eigenvalue(p, e),
            g.is_infinitesimally_rigid(p, e), g.crlb_anchor_free(p, e, s))


def _analyzer_record(h: Any, p: np.ndarray, e: np.ndarray, s: np.ndarray) -> tuple[Any, ...]:
    n = len(p)
    return (h.is_connected(n, e), h.algebraic_connectivity(n, e), h.generically_rigid(n, e),
            h.globally_rigid(n, e), h.rigidity_eigenvalue(p, e),
            h.is_infinitesimally_rigid(p, e), h.crlb_anchor_free(p, e, s))


def health_rows() -> tuple[list[dict[str, Any]], dict[str, Any]]:
    seed, p, e = rigid_instance(HEALTH_N, HEALTH_K)
    rng = np.random.default_rng(seed)
    sigma = rng.uniform(0.05, 0.2, len(e))
    step = 0.005 * float(np.mean(np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)))
    # load the compiled (numba) kernels outside the timed epochs: a process pays that once
    g.HealthAnalyzer().crlb_anchor_free(p, e, sigma)
    health = g.HealthAnalyzer()
    lib_cpu, lib_wall, fast_cpu, fast_wall = [], [], [], []
    worst_rel = 0.0
    flags_agree = True
    cold: tuple[float, float] = (0.0, 0.0)
    for epoch in range(HEALTH_EPOCHS):
        p = p + rng.normal(0.0, step, p.shape)
        c1, w1, a = _cpu_wall(lambda p=p: _library_record(p, e, sigma))
        c2, w2, b = _cpu_wall(lambda p=p: _analyzer_record(health, p, e, sigma))
        flags_agree &= a[0] == b[0] and a[2] == b[2] and a[3] == b[3] and a[5] == b[5]
        worst_rel = max(worst_rel, abs(a[1] - b[1]) / a[1], abs(a[4] - b[4]) / a[4],
                        float(np.max(np.abs(a[6] - b[6]) / a[6])))
        if epoch == 0:
            cold = (c2, w2)
            continue
        lib_cpu.append(c1)
        lib_wall.append(w1)
        fast_cpu.append(c2)
        fast_wall.append(w2)
    row = {
        "case": f"health N={HEALTH_N}", "edges": len(e),
        "covis_cpu_ms": float(np.median(fast_cpu)), "covis_wall_ms": float(np.median(fast_wall)),
        "peer": "library calls", "peer_cpu_ms": float(np.median(lib_cpu)),
        "peer_wall_ms": float(np.median(lib_wall)),
        "ratio_cpu": float(np.median(fast_cpu) / np.median(lib_cpu)),
        "agree": bool(flags_agree and worst_rel < 1e-8), "max_rel_diff": worst_rel,
        "covis_mean_cpu_ms": float(np.mean(fast_cpu)),
        "cold_cpu_ms": cold[0], "refactorizations": health.refactorizations,
    }
    summary = {"health_warm_cpu_ms": row["covis_cpu_ms"], "health_warm_wall_ms":
               row["covis_wall_ms"], "health_target_met_cpu": bool(row["covis_cpu_ms"] < 5.0),
               "health_cpu_spread_ms": [float(np.percentile(fast_cpu, 25)),
                                        float(np.percentile(fast_cpu, 75))]}
    return [row], summary


# ---------------------------------------------------------------------------- eigen
def _eigsh_lambda4(p: np.ndarray, e: np.ndarray) -> float:
    import scipy.sparse.linalg as spla

    gram = g.rigidity_gram(p, e).tocsc()
    sigma = -1e-6 * float(gram.diagonal().mean())
    vals = spla.eigsh(gram, k=4, sigma=sigma, which="LM", tol=1e-10,
                      return_eigenvectors=False, v0=np.random.default_rng(0).standard_normal(
                          gram.shape[0]))
    return float(np.sort(vals)[3])


def _numpy_path_lambda4(p: np.ndarray, e: np.ndarray) -> float | None:
    """lambda_4 by the NumPy block-tridiagonal path (what a process without scipy, e.g.
    `covis rigidity` up to 3000 nodes, runs); None beyond its sizes."""
    from covis.graph import _tridiag
    from covis.graph._sparse_eig import orthonormal_basis

    n, d = p.shape
    if n > _tridiag.EIGEN_MAX_NODES:
        return None
    basis = orthonormal_basis(g.trivial_motions(p))
    outer = _tridiag.edge_outer(p, e, np.ones(e.shape[0]), False)
    return _tridiag.smallest_nontrivial_eigenvalue(n, d, e, outer, basis)


def eigen_rows() -> tuple[list[dict[str, Any]], dict[str, Any]]:
    rows = []
    for n in EIGEN_SIZES:
        _, p, e = rigid_instance(n, 8)
        ours, peer, numpy_path = [], [], []
        a = b = 0.0
        c: float | None = None
        g.rigidity_eigenvalue(p, e)
        _eigsh_lambda4(p, e)
        for _ in range(5):
            c1, _, a = _cpu_wall(lambda p=p, e=e: g.rigidity_eigenvalue(p, e))
            c2, _, b = _cpu_wall(lambda p=p, e=e: _eigsh_lambda4(p, e))
            c3, _, c = _cpu_wall(lambda p=p, e=e: _numpy_path_lambda4(p, e))
            ours.append(c1)
            peer.append(c2)
            numpy_path.append(c3)
        row = {"case": f"lambda4 N={n}", "edges": len(e),
               "covis_cpu_ms": float(np.median(ours)), "peer": "eigsh shift-invert",
               "peer_cpu_ms": float(np.median(peer)),
               "ratio_cpu": float(np.median(ours) / np.median(peer)),
               "agree": bool(abs(a - b) <= 1e-9 * abs(b)), "max_rel_diff": abs(a - b) / b}
        if c is not None:
            row |= {"numpy_path_cpu_ms": float(np.median(numpy_path)),
                    "numpy_path_ratio_cpu": float(np.median(numpy_path) / np.median(peer)),
                    "numpy_path_agree": bool(abs(c - b) <= 1e-9 * abs(b))}
        rows.append(row)
    at_1000 = next(r for r in rows if r["case"] == "lambda4 N=1000")
    return rows, {"eigen_ratio_n1000": at_1000["ratio_cpu"],
                  "eigen_target_met": bool(at_1000["ratio_cpu"] <= 0.7),
                  "eigen_numpy_path_ratio_n1000": at_1000["numpy_path_ratio_cpu"]}


# ---------------------------------------------------------------------------- triconn
def _igraph_per_vertex(n: int, e: np.ndarray) -> bool | None:
    try:
        import igraph
    except ImportError:
        return None
    graph = igraph.Graph(n=n, edges=e.tolist())
    if min(graph.degree()) < 3 or not graph.is_biconnected():
        return False
    for v in range(n):
        sub = graph.copy()
        sub.delete_vertices(v)
        if not sub.is_biconnected():
            return False
    return True


def _networkx_per_vertex(n: int, e: np.ndarray) -> bool:
    import networkx as nx

    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(e.tolist())
    if not nx.is_biconnected(graph):
        return False
    for v in range(n):
        sub = graph.copy()
        sub.remove_node(v)
        if not nx.is_biconnected(sub):
            return False
    return True


def _igraph_connectivity(n: int, e: np.ndarray) -> int | None:
    """igraph's vertex connectivity (``Graph.vertex_connectivity()``, max-flow based)."""
    try:
        import igraph
    except ImportError:
        return None
    return int(igraph.Graph(n=n, edges=e.tolist()).vertex_connectivity())


def _networkx_connectivity(n: int, e: np.ndarray) -> int:
    import networkx as nx

    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(e.tolist())
    return int(nx.node_connectivity(graph))


def connectivity_rows() -> list[dict[str, Any]]:
    """The vertex-connectivity value against covis's yes/no (3-connected iff >= 3), at
    the size where the max-flow peers finish (N = 1000 takes igraph over 10 min here)."""
    rows = []
    for n in CONNECTIVITY_SIZES:
        _, _, e = rigid_instance(n, 8)
        for name, peer in (("igraph vertex_connectivity()", _igraph_connectivity),
                           ("networkx node_connectivity()", _networkx_connectivity)):
            c1, _, a = _cpu_wall(lambda n=n, e=e: g.is_three_connected(n, e))
            c2, _, k = _cpu_wall(lambda n=n, e=e, peer=peer: peer(n, e))
            c3, _, a2 = _cpu_wall(lambda n=n, e=e: g.is_three_connected(n, e))
            row: dict[str, Any] = {"case": f"3-connected N={n}", "edges": len(e),
                                   "covis_cpu_ms": float(np.median([c1, c3])), "peer": name,
                                   "three_connected": bool(a)}
            if k is None:
                row.update(peer_cpu_ms="igraph not installed", agree="n/a")
            else:
                row.update(peer_cpu_ms=c2, ratio_cpu=float(np.median([c1, c3]) / c2),
                           vertex_connectivity=k, agree=bool(a == a2 == (k >= 3)))
            rows.append(row)
    return rows


def triconn_rows() -> tuple[list[dict[str, Any]], dict[str, Any]]:
    rows = connectivity_rows()
    for n in TRICONN_SIZES:
        _, _, e = rigid_instance(n, 8)
        c1, _, a = _cpu_wall(lambda n=n, e=e: g.is_three_connected(n, e))
        c2, _, b = _cpu_wall(lambda n=n, e=e: _igraph_per_vertex(n, e))
        c3, _, a2 = _cpu_wall(lambda n=n, e=e: g.is_three_connected(n, e))
        row: dict[str, Any] = {"case": f"3-connected N={n}", "edges": len(e),
                               "covis_cpu_ms": float(np.median([c1, c3])),
                               "peer": "igraph per-vertex", "three_connected": bool(a)}
        if b is None:
            row.update(peer_cpu_ms="igraph not installed", agree="n/a")
        else:
            row.update(peer_cpu_ms=c2, ratio_cpu=float(np.median([c1, c3]) / c2),
                       agree=bool(a == b == a2))
        rows.append(row)
        if n <= 1000:
            c4, _, d = _cpu_wall(lambda n=n, e=e: _networkx_per_vertex(n, e))
            rows.append({"case": f"3-connected N={n}", "edges": len(e),
                         "covis_cpu_ms": row["covis_cpu_ms"], "peer": "networkx per-vertex",
                         "peer_cpu_ms": c4, "ratio_cpu": row["covis_cpu_ms"] / c4,
                         "agree": bool(a == d), "three_connected": bool(a)})
    return rows, {}


# ---------------------------------------------------------------------------- cli
def _framework_file(directory: Path, n: int) -> Path:
    _, p, e = rigid_instance(n, 8)
    doc = {"dim": 2, "positions": {f"n{i}": p[i].tolist() for i in range(n)},
           "edges": [[f"n{a}", f"n{b}"] for a, b in e.tolist()], "sigma_m": 0.1}
    path = directory / f"knn_{n}.json"
    path.write_text(json.dumps(doc))
    return path


def _cli_env() -> dict[str, str]:
    """The child's environment: one BLAS thread, and bytecode caching on (as for an
    installed package, whose modules are compiled once; a PYTHONDONTWRITEBYTECODE
    inherited from the shell would recompile covis on every start)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def _run_cli(path: Path) -> tuple[float, float, dict[str, Any]]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", "from covis.cli import main; main()",
                          "rigidity", str(path)], capture_output=True, text=True, check=True,
                         env=_cli_env())
    wall = time.perf_counter() - w0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall, json.loads(out.stdout)


def cli_rows() -> tuple[list[dict[str, Any]], dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        files = {n: _framework_file(Path(tmp), n) for n in CLI_SIZES}
        _run_cli(files[CLI_SIZES[0]])  # warm-up: bytecode written, files in the page cache
        runs: dict[int, list[tuple[float, float]]] = {n: [] for n in CLI_SIZES}
        docs: dict[int, dict[str, Any]] = {}
        for _ in range(3):  # interleaved: 20, 1000, 5000, 20, ...
            for n in CLI_SIZES:
                cpu, wall, docs[n] = _run_cli(files[n])
                runs[n].append((cpu, wall))
    base_cpu = float(np.median([c for c, _ in runs[20]]))
    base_wall = float(np.median([w for _, w in runs[20]]))
    for n in CLI_SIZES:
        cpu = float(np.median([c for c, _ in runs[n]]))
        wall = float(np.median([w for _, w in runs[n]]))
        rows.append({"case": f"covis rigidity N={n}", "covis_cpu_ms": 1e3 * cpu,
                     "covis_wall_ms": 1e3 * wall, "beyond_20_cpu_ms": 1e3 * (cpu - base_cpu),
                     "beyond_20_wall_ms": 1e3 * (wall - base_wall),
                     "three_connected": docs[n]["three_connected"],
                     "crlb_skipped": docs[n]["crlb_skipped"]})
    by = {r["case"]: r for r in rows}
    summary = {
        "cli_20_cpu_ms": by["covis rigidity N=20"]["covis_cpu_ms"],
        "cli_20_target_met_cpu": by["covis rigidity N=20"]["covis_cpu_ms"] < 500.0,
        "cli_1000_beyond_20_cpu_ms": by["covis rigidity N=1000"]["beyond_20_cpu_ms"],
        "cli_1000_target_met_cpu": by["covis rigidity N=1000"]["beyond_20_cpu_ms"] < 500.0,
        "cli_5000_beyond_20_cpu_ms": by["covis rigidity N=5000"]["beyond_20_cpu_ms"],
        "cli_5000_target_met_cpu": by["covis rigidity N=5000"]["beyond_20_cpu_ms"] < 3000.0,
    }
    return rows, summary


def run() -> BenchResult:
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {"load_average_1min_start": round(os.getloadavg()[0], 2)}
    sections = {"health": health_rows, "eigen": eigen_rows, "triconn": triconn_rows,
                "cli": cli_rows}
    chosen = os.environ.get("COVIS_BENCH_GRAPH_SECTIONS", ",".join(sections)).split(",")
    summary["sections"] = chosen
    for name in chosen:
        r, s = sections[name.strip()]()
        rows += r
        summary.update(s)
    summary["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    summary["all_agree"] = all(r.get("agree", True) in (True, "n/a")
                               and r.get("numpy_path_agree", True) for r in rows)
    summary["OPENBLAS_NUM_THREADS"] = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    return BenchResult(
        name="graph",
        columns=["case", "edges", "covis_cpu_ms", "covis_wall_ms", "peer", "peer_cpu_ms",
                 "ratio_cpu", "agree", "vertex_connectivity", "numpy_path_cpu_ms",
                 "beyond_20_cpu_ms"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
