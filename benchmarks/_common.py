"""Benchmark plumbing: thread pinning, interleaved timing, a result type, table and JSON.

Every benchmark runs with the kernel threads pinned (``pin_threads``: BLAS/OpenMP through
threadpoolctl, numba through ``NUMBA_NUM_THREADS``), so ``python -m benchmarks NAME`` and
``make bench`` measure the same thing. Competing implementations are timed interleaved
(``time_interleaved``: A, B, A, B, ...), so a slow block of the shared machine hits all of
them alike; the reported figures are medians, the spread (min-max), and ratios.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from covis.io.atomic import write_atomic

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("COVIS_SHARED_DATA", ROOT.parent / "shared" / "data"))
OUT_DIR = Path(os.environ.get("COVIS_BENCH_OUT", ROOT / "out" / "bench"))


@dataclass
class BenchResult:
    """One benchmark's outcome: rows of a table plus a summary dict (targets, ratios)."""

    name: str
    columns: list[str]
    rows: list[dict[str, Any]]
    summary: dict[str, Any] = field(default_factory=dict)
    protocol: str = ""


_THREAD_LIMITS: Any = None
_KERNELS: list[dict[str, Any]] = []


def pin_threads(n_threads: int = 1) -> list[dict[str, Any]]:
    """Limit BLAS / OpenMP pools to ``n_threads`` (threadpoolctl) and numba likewise.

    Returns the kernels found (``internal_api``, ``version``, ``num_threads``), for the
    table header and the JSON. Call before the benchmark imports numba.
    """
    global _THREAD_LIMITS, _KERNELS
    for var in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                "MKL_NUM_THREADS"):
        os.environ[var] = str(n_threads)
    import numpy  # noqa: F401  (loads the BLAS so that threadpoolctl sees it)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_info, threadpool_limits

    _THREAD_LIMITS = threadpool_limits(limits=n_threads)
    _KERNELS = [{"internal_api": d.get("internal_api"), "version": d.get("version"),
             "num_threads": d.get("num_threads"), "prefix": d.get("prefix")}
            for d in threadpool_info()]
    return _KERNELS


def kernel_summary(kernels: list[dict[str, Any]]) -> str:
    """One line: ``openblas 0.3.27 x1, openmp x1; numba threads 1``."""
    parts = [f"{k['prefix']}:{k['internal_api']} {k['version']} x{k['num_threads']}"
             for k in kernels]
    parts.append(f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', '(unset)')}")
    return ", ".join(parts)


@dataclass(frozen=True)
class Series:
    """Repeated times (seconds) of one implementation in an interleaved run."""

    times_s: tuple[float, ...]
    result: Any

    @property
    def median_s(self) -> float:
        return statistics.median(self.times_s)

    @property
    def min_s(self) -> float:
        return min(self.times_s)

    @property
    def max_s(self) -> float:
        return max(self.times_s)

    def spread(self, scale: float = 1e3, unit: str = "ms") -> str:
        """``min-max`` in ``unit`` (default milliseconds)."""
        return f"{self.min_s * scale:.4g}-{self.max_s * scale:.4g} {unit}"


def time_interleaved(fns: dict[str, Callable[[], Any]], rounds: int, *, warmup: int = 1
                     ) -> dict[str, Series]:
    """Time several implementations A, B, C, A, B, C, ... ``rounds`` times each.

    ``warmup`` untimed calls of each first (JIT compilation, caches); the result kept is
    each implementation's last one.
    """
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    results: dict[str, Any] = {}
    for _ in range(max(int(rounds), 1)):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - t0)
    return {k: Series(tuple(v), results[k]) for k, v in times.items()}


def paired_ratio(a: Series, b: Series) -> float:
    """Median over rounds of time(a) / time(b): robust to slow blocks of the machine."""
    return statistics.median(x / y for x, y in zip(a.times_s, b.times_s, strict=True))


def load_avg() -> str:
    """The 1, 5 and 15 minute load averages, as ``uptime`` prints them."""
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


@dataclass(frozen=True)
class Timing:
    """Times of repeated calls of one function (seconds) and the last call's result."""

    best_s: float
    median_s: float
    result: Any


def time_calls(fn: Callable[[], Any], repeats: int,
               clock: Callable[[], float] = time.perf_counter) -> Timing:
    """Call ``fn`` ``repeats`` times; wall-clock by default, ``time.process_time`` for CPU."""
    times: list[float] = []
    result: Any = None
    for _ in range(max(int(repeats), 1)):
        t0 = clock()
        result = fn()
        times.append(clock() - t0)
    return Timing(min(times), statistics.median(times), result)


def machine_info() -> dict[str, Any]:
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_avg": load_avg(),
        "kernels": kernel_summary(_KERNELS) if _KERNELS else "(threads not pinned)",
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def emit(result: BenchResult, console: Console | None = None) -> Path:
    """Print the table and write ``OUT_DIR/<name>.json``; return the JSON path."""
    console = console or Console(width=200)
    table = Table(title=result.name)
    for c in result.columns:
        table.add_column(c)
    for row in result.rows:
        table.add_row(*(_fmt(row.get(c, "")) for c in result.columns))
    console.print(table)
    info = machine_info()
    console.print(f"  kernels: {info['kernels']}; load {info['load_avg']}")
    for k, v in result.summary.items():
        console.print(f"  {k}: {_fmt(v)}")
    path = OUT_DIR / f"{result.name}.json"
    payload = {
        "name": result.name,
        "protocol": result.protocol,
        "machine": info,
        "summary": result.summary,
        "rows": result.rows,
    }
    write_atomic(path, json.dumps(payload, indent=2, default=float))
    console.print(f"  wrote {path}")
    return path
