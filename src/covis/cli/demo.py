"""`covis demo [--scenario NAME] [--seed N] [--out DIR]`: the whole mission on a simulated team."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from covis.cli._app import app
from covis.cli._common import user_errors

if TYPE_CHECKING:
    from covis.evaluation.demo import DemoMetrics


@app.command("demo")
@user_errors
def demo_command(
    scenario: str | None = typer.Option(None, "--scenario", help="default (the default), large or allround"),
    seed: str | None = typer.Option(None, "--seed", metavar="N",
                                    help="non-negative integer (default 0); same seed, same run"),
    out: Path = typer.Option(Path("out/demo"), "--out", help="output folder"),
    quick: bool = typer.Option(False, "--quick", help="reduced size (fewer points, smaller images)"),
    config: Path | None = typer.Option(
        None, "--config", "-c",
        help="a run's config.resolved.yaml: repeat that run (instead of --scenario/--seed/--quick)"),
) -> None:
    """Run the whole mission (localize, orient, scan, plan, fly, merge) and write a report."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from covis.cli._errors import check_out_path, read_text_file, scenario_option
    from covis.errors import InputError
    from covis.io.localize_outputs import rigidity_eigenvalue_computed
    from covis.mission import PHASE_ORDER, MissionOutput
    from covis.runs.demo import QUICK_DRIVER, check_out_dir, parse_seed, run_demo
    from covis.sim.demo_config import demo_config, load_demo_config

    if config is not None:
        if scenario is not None or seed is not None or quick:
            raise InputError("give either --config or --scenario/--seed/--quick, not both",
                             field="--config")
        cfg = load_demo_config(config, read_text_file(config, field="--config"))
    else:
        seed_n = parse_seed("0" if seed is None else seed)
        scn = scenario_option(scenario or "default", seed_n, field="--scenario")
        cfg = demo_config(scn, seed=seed_n, driver=QUICK_DRIVER if quick else None)
    check_out_dir(check_out_path(out))
    # on a file or a pipe: no 80-column wrapping of the log and summary lines, and no bar
    # (its last frame would stay in the log): the phase lines alone tell the progress
    console = Console(stderr=True, soft_wrap=True)
    phases = [p.value for p in PHASE_ORDER]
    with Progress(
        SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console, transient=False,
        disable=not console.is_terminal,
    ) as bar:
        task = bar.add_task("wait_connected", total=len(phases), info="")

        def on_epoch(o: MissionOutput) -> None:
            h = o.localization.health
            lam = (f"{h.rigidity_eigenvalue:.3g}"
                   if rigidity_eigenvalue_computed(h, o.localization.positions_xy) else "-")
            info = f"t={o.t_s:6.1f} s  {o.localization.state}  λ4={lam}  edges={h.n_edges}"
            bar.update(task, description=o.phase.value, completed=phases.index(o.phase.value),
                       info=info)

        def on_file(name: str) -> None:
            bar.update(task, description="writing", info=name)

        # every phase transition as the mission enters it (before a phase's work, e.g. the
        # plan), printed without rich's source location
        handler = _PhaseLog(lambda line: bar.console.print(line, highlight=False))
        mission_log = logging.getLogger("covis.mission.mission")
        level = mission_log.level
        mission_log.addHandler(handler)
        mission_log.setLevel(logging.INFO)
        try:
            outcome = run_demo(cfg.scenario, seed=cfg.seed, out_dir=out, config=cfg,
                               progress=on_epoch, on_file=on_file)
        finally:
            mission_log.removeHandler(handler)
            mission_log.setLevel(level)
        bar.update(task, description="done", completed=len(phases), info="")
    out_console = Console(soft_wrap=True)
    for line in summary_lines(outcome.metrics, out, outcome.files):
        out_console.print(line, highlight=False)


class _PhaseLog(logging.Handler):
    """The mission's ``phase A -> B`` log records, one line each."""

    def __init__(self, emit_line: Callable[[str], None]) -> None:
        super().__init__(logging.INFO)
        self._emit_line = emit_line

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if ": phase " in msg:
            self._emit_line(msg)


def _shown(v: object, fmt: str = ".3g") -> str:
    if isinstance(v, float):
        return format(v, fmt) if abs(v) < 1000 else f"{v:.0f}"
    return "n/a" if v is None else str(v)


def summary_lines(metrics: DemoMetrics, out: Path, files: Iterable[str]) -> list[str]:
    """The closing summary: the targets, the baseline (plan-level and realized) and the
    runtime (metrics.json's ``runtime_s``)."""
    lines = []
    for r in metrics.target_rows():
        verdict = {True: "[green]met[/]", False: "[red]NOT met[/]", None: "n/a"}[r["met"]]
        lines.append(f"  {r['metric']:<40} {_shown(r['value']):>10}  target {r['target']:<8} "
                     f"{verdict}")
    m = metrics
    lines.append(
        "  baseline FoV violation fraction: plan "
        f"{_shown(m.get('planning.baseline_fov_violation_fraction'))}, realized "
        f"{_shown(m.get('planning.baseline_realized_fov_violation_fraction'))}; makespan ours "
        f"{_shown(m.get('planning.makespan_s'), '.1f')} s / baseline "
        f"{_shown(m.get('planning.baseline_makespan_s'), '.1f')} s")
    lines.append(f"  runtime {float(m.values['runtime_s']):.1f} s; wrote {out}/ "
                 f"({', '.join(sorted(files))})")
    return lines
