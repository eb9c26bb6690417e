"""Shared CLI plumbing: one-line errors and JSON output."""

from __future__ import annotations

import functools
import json
import logging
import sys
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

import typer

from covis.errors import CovisError

P = ParamSpec("P")
R = TypeVar("R")

EXIT_USER_ERROR = 2


def fail(message: str) -> typer.Exit:
    """Print ``covis: error: <message>`` on one line of stderr and return an Exit(2)."""
    one_line = " ".join(str(message).split())
    print(f"covis: error: {one_line}", file=sys.stderr)
    return typer.Exit(EXIT_USER_ERROR)


def user_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Turn CovisError (and plain file-system errors) into one line on stderr, exit 2."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return func(*args, **kwargs)
        except CovisError as exc:
            raise fail(str(exc)) from None
        except OSError as exc:   # a file-system error on a named file (else a bug: raised)
            if exc.filename is None:
                raise
            raise fail(f"{exc.filename}: {exc.strerror or exc}") from None

    return wrapper


def log_handler(console: Any) -> logging.Handler:
    """Where a command's log records go: rich's handler on a terminal, else one plain
    ``LEVEL: message`` line each (no columns, no wrapping: a log file or CI reads it)."""
    if console.is_terminal:
        from rich.logging import RichHandler

        return RichHandler(console=console, show_path=False)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    return handler


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")
    sys.stdout.flush()
