"""`covis localize BAG --config FILE.yaml --out DIR`: replay a ROS 2 bag of UWB ranges."""

from __future__ import annotations

import logging
from pathlib import Path

import typer

from covis.cli._app import app
from covis.cli._common import log_handler, print_json, user_errors


@app.command("localize")
@user_errors
def localize_command(
    bag: Path = typer.Argument(..., help="ROS 2 bag: directory (sqlite3/MCAP) or .mcap/.db3 file"),
    config: Path = typer.Option(..., "--config", "-c", help="localize YAML (see configs/)"),
    out: Path = typer.Option(..., "--out", "-o", help="output directory"),
    max_duration_s: float | None = typer.Option(
        None, "--max-duration-s", help="replay only the first seconds of the bag"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
    survey_offsets: Path | None = typer.Option(
        None, "--survey-offsets", help=(
            "CALIBRATION step: also write a range-offset survey read off this recording's "
            "truth (each pair's median residual, or per node with --survey-per node) as a "
            "config fragment to declare in the configs of other recordings")),
    survey_per: str = typer.Option("pair", "--survey-per", help="survey offsets per 'pair' "
                                   "or per 'node' (antenna delays)"),
) -> None:
    """Collaborative localization from a bag: positions, rigidity health, metrics vs truth."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from covis.cli._errors import check_out_file, check_out_path, check_positive, read_text_file
    from covis.errors import InputError
    from covis.io.localize_config import load_run_config
    from covis.runs.localize import run_localize

    check_positive(max_duration_s, field="--max-duration-s", unit=" of seconds")
    read_text_file(config, field="--config")
    console = Console(stderr=True)
    logging.basicConfig(level=logging.WARNING, format="%(message)s",
                        handlers=[log_handler(console)])
    cfg = load_run_config(config)
    check_out_path(out)
    if survey_per not in ("pair", "node"):
        raise InputError(f"expected 'pair' or 'node', got {survey_per!r}", field="--survey-per")
    survey_text = ""
    if survey_offsets is not None:   # (read first: a survey that cannot be made writes nothing)
        from covis.evaluation.localize import format_survey_yaml, survey_range_offsets
        from covis.io.atomic import write_atomic
        from covis.io.uwb_replay import read_ranges

        check_out_file(survey_offsets, field="--survey-offsets")
        rows, truth = read_ranges(bag, cfg, max_duration_s=max_duration_s)
        survey_text = format_survey_yaml(
            survey_range_offsets(rows, truth, cfg, per="node" if survey_per == "node" else "pair"),
            source=str(bag))
    with Progress(TextColumn("localize"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=console, transient=True,
                  # not on a file/pipe: the bar's last render would stay there as a blank line
                  disable=quiet or not console.is_terminal) as prog:
        task = prog.add_task("replay", total=1.0)
        summary = run_localize(bag, cfg, out, max_duration_s=max_duration_s,
                             progress=lambda f: prog.update(task, completed=f))
    m = summary.metrics
    if survey_offsets is not None:
        write_atomic(survey_offsets, survey_text)
    keys = ("epochs", "localized_epochs", "localized_fraction", "rmse_m", "median_m",
            "p90_m", "rmse_unaligned_m", "crlb_rmse_m", "rmse_over_crlb",
            "after_bias_calibration", "pair_error_cm", "sigma_measured_m",
            "range_bias_common_m", "antenna_frame_truth", "rejected_ranges",
            "missing_nodes")
    print_json({"out": str(out), **{k: m[k] for k in keys if k in m}})
