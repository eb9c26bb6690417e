"""The typer application object; command modules register themselves on it."""

from __future__ import annotations

import inspect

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


def _print_version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        print(f"covis {version('covis')}")
        raise typer.Exit()


@app.callback()
def _group(
    _version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                  help="Print the package version and exit."),
) -> None:
    # A callback keeps the application a command group even when only one command module
    # is loaded (covis.cli.main imports just the one named on the command line).
    pass


def full_short_help(typer_app: typer.Typer) -> None:
    """Give every command (sub-apps too) its docstring's first paragraph as the short help:
    click cuts a derived one at the terminal width ("...")."""
    for info in typer_app.registered_commands:
        if info.short_help is None and info.help is None and info.callback is not None:
            doc = inspect.getdoc(info.callback) or ""
            info.short_help = " ".join(doc.split("\n\n", 1)[0].split()) or None
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            full_short_help(group.typer_instance)
