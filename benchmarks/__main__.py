"""Run benchmarks: ``python -m benchmarks`` runs all, ``python -m benchmarks graph`` one.

Kernel threads are pinned to one (``COVIS_BENCH_THREADS`` to change) before any
benchmark module is imported; the kernels and their thread counts are printed.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
from pathlib import Path

from benchmarks._common import emit, kernel_summary, load_avg, pin_threads


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    names = sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules([str(here)])
                   if m.name.startswith("bench_"))
    wanted = argv or names
    unknown = [w for w in wanted if w not in names]
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; available: {', '.join(names)}",
              file=sys.stderr)
        return 2
    kernels = pin_threads(int(os.environ.get("COVIS_BENCH_THREADS", "1")))
    print(f"kernels: {kernel_summary(kernels)}; load {load_avg()}")
    for name in wanted:
        module = importlib.import_module(f"benchmarks.bench_{name}")
        emit(module.run())
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
