"""covis benchmarks: ``python -m benchmarks [NAME ...]`` (or ``make bench``).

Every ``benchmarks/bench_<name>.py`` defines ``run() -> BenchResult``; the runner
prints each result's table and writes ``out/bench/<name>.json``.
"""
