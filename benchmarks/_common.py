"""Benchmark plumbing: a result type, table printing and JSON output."""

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
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def emit(result: BenchResult, console: Console | None = None) -> Path:
    """Print the table and write ``OUT_DIR/<name>.json``; return the JSON path."""
    console = console or Console()
    table = Table(title=result.name)
    for c in result.columns:
        table.add_column(c)
    for row in result.rows:
        table.add_row(*(_fmt(row.get(c, "")) for c in result.columns))
    console.print(table)
    for k, v in result.summary.items():
        console.print(f"  {k}: {_fmt(v)}")
    path = OUT_DIR / f"{result.name}.json"
    payload = {
        "name": result.name,
        "protocol": result.protocol,
        "machine": machine_info(),
        "summary": result.summary,
        "rows": result.rows,
    }
    write_atomic(path, json.dumps(payload, indent=2, default=float))
    console.print(f"  wrote {path}")
    return path
