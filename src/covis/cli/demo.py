"""`covis demo [--scenario NAME] [--seed N] [--out DIR]`: the whole mission on a simulated team."""

from __future__ import annotations

from pathlib import Path

import typer

from covis.cli._app import app
from covis.cli._common import user_errors


@app.command("demo")
@user_errors
def demo_command(
    scenario: str | None = typer.Option(None, "--scenario", help="default (the default), large or allround"),
    seed: str | None = typer.Option(None, "--seed",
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

    from covis.cli._errors import check_out_path, read_text_file
    from covis.errors import InputError
    from covis.mission import PHASE_ORDER, MissionOutput
    from covis.runs.demo import QUICK_DRIVER, check_out_dir, parse_seed, run_demo
    from covis.sim.demo_config import demo_config, load_demo_config
    from covis.sim.scenario import scenario_by_name

    if config is not None:
        if scenario is not None or seed is not None or quick:
            raise InputError("give either --config or --scenario/--seed/--quick, not both",
                             field="--config")
        cfg = load_demo_config(config, read_text_file(config, field="--config"))
    else:
        seed_n = parse_seed("0" if seed is None else seed)
        scn = scenario_by_name(scenario or "default", seed_n)  # an unknown name fails here
        cfg = demo_config(scn, seed=seed_n, driver=QUICK_DRIVER if quick else None)
    check_out_dir(check_out_path(out))
    console = Console(stderr=True)
    phases = [p.value for p in PHASE_ORDER]
    with Progress(
        SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console, transient=False,
    ) as bar:
        task = bar.add_task("wait_connected", total=len(phases), info="")

        def on_epoch(o: MissionOutput) -> None:
            h = o.localization.health
            info = (f"t={o.t_s:6.1f} s  {o.localization.state}  "
                    f"λ4={h.rigidity_eigenvalue:.3g}  edges={h.n_edges}")
            bar.update(task, description=o.phase.value, completed=phases.index(o.phase.value),
                       info=info)
            for e in o.events:
                bar.console.log(f"phase {e} at t={o.t_s:.1f} s")

        def on_file(name: str) -> None:
            bar.update(task, description="writing", info=name)

        outcome = run_demo(cfg.scenario, seed=cfg.seed, out_dir=out, config=cfg,
                           progress=on_epoch, on_file=on_file)
        bar.update(task, description="done", completed=len(phases), info="")
    out_console = Console()
    table_rows = outcome.metrics.target_rows()
    for r in table_rows:
        verdict = {True: "[green]met[/]", False: "[red]NOT met[/]", None: "n/a"}[r["met"]]
        v = r["value"]
        shown = f"{v:.4g}" if isinstance(v, float) else str(v)
        out_console.print(f"  {r['metric']:<40} {shown:>10}  target {r['target']:<8} {verdict}")
    m = outcome.metrics
    out_console.print(
        f"  baseline FoV violation fraction {m.get('planning.baseline_fov_violation_fraction')}"
        f", makespan ours {m.get('planning.makespan_s')} s"
        f" / baseline {m.get('planning.baseline_makespan_s')} s"
    )
    out_console.print(f"  runtime {outcome.timings_s['total_s']:.1f} s; wrote {out}/ "
                      f"({', '.join(sorted(outcome.files))})")
