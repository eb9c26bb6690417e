"""The typer application object; command modules register themselves on it."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="covis",
    help="Collaborative UWB/VIO localization and scene reconstruction for UGV + MAV teams.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # plain click help: typer's rich help formatter (typer.rich_utils, rich.markdown,
    # markdown_it) is about 60 % of the start-up time of `covis --help`
    rich_markup_mode=None,
)


@app.callback()
def _group() -> None:
    # A callback keeps the application a command group even when only one command module
    # is loaded (covis.cli.main imports just the one named on the command line).
    pass
