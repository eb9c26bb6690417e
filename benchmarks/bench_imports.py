"""Start-up cost: ``import covis`` (lazy public names) and ``covis --help``.

Protocol: fresh interpreters, ``REPEATS`` rounds, interleaved in each round: (a) ``import
covis`` alone, (b) ``import covis`` plus the seven public names (``CollaborativeLocalizer``
... ``solve_dtspn``), i.e. what an eager ``covis/__init__`` would cost every user,
(c) ``covis --help`` through the console entry point (plain click help), (c') the same
with typer's rich help formatter (the application's setting before), and (d) ``python -c
pass``, the
interpreter's own start-up. Wall clock of each whole process; the table gives the
medians and the time over (d); the summary the ratio of (a) to (b) over (d).
BLAS threads pinned to 1; the machine load is recorded.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

from benchmarks._common import BenchResult

REPEATS = 7
NAMES = ("CollaborativeLocalizer", "LocalizerConfig", "RangeMeasurement", "LocalizationEpoch",
         "Mission", "MissionConfig", "solve_dtspn")


def _env() -> dict[str, str]:
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def _wall_s(code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=_env(),
                   capture_output=True)
    return time.perf_counter() - t0


def _help_s(rich: bool = False) -> float:
    """``covis --help``; with ``rich`` typer's rich help formatter (what the app used
    before it switched to plain click help), for the before/after in the same run."""
    code = ("import sys; sys.argv = ['covis', '--help']; "
            + ("import covis.cli._app as a; a.app.rich_markup_mode = 'rich'; " if rich else "")
            + "from covis.cli import main; main()")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, check=False)
    return time.perf_counter() - t0


def run() -> BenchResult:
    lazy = "import covis"
    eager = f"import covis; from covis import {', '.join(NAMES)}"
    t_lazy: list[float] = []
    t_eager: list[float] = []
    t_help: list[float] = []
    t_rich: list[float] = []
    t_python: list[float] = []
    for _ in range(REPEATS):
        t_python.append(_wall_s("pass"))
        t_lazy.append(_wall_s(lazy))
        t_eager.append(_wall_s(eager))
        t_help.append(_help_s())
        t_rich.append(_help_s(rich=True))
    base = statistics.median(t_python)
    med = {k: statistics.median(v) for k, v in
           (("lazy", t_lazy), ("eager", t_eager), ("help", t_help), ("rich", t_rich))}
    rows = [
        {"case": "import covis (lazy names)", "median_s": med["lazy"],
         "over_python_s": med["lazy"] - base},
        {"case": "import covis + the 7 public names", "median_s": med["eager"],
         "over_python_s": med["eager"] - base},
        {"case": "covis --help", "median_s": med["help"], "over_python_s": med["help"] - base},
        {"case": "covis --help, typer's rich help formatter (before)", "median_s": med["rich"],
         "over_python_s": med["rich"] - base},
        {"case": "python -c pass (start-up)", "median_s": base, "over_python_s": 0.0},
    ]
    lazy_cost, eager_cost = med["lazy"] - base, med["eager"] - base
    return BenchResult(
        name="imports",
        columns=["case", "median_s", "over_python_s"],
        rows=rows,
        summary={
            "import_lazy_over_eager": lazy_cost / eager_cost if eager_cost > 0 else None,
            "help_plain_over_rich": statistics.median(
                (h - p) / (r - p) for h, r, p in zip(t_help, t_rich, t_python, strict=True)),
            "load_1min": os.getloadavg()[0],
            "repeats": REPEATS,
        },
        protocol=__doc__ or "",
    )
