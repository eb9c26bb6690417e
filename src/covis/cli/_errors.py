"""Bad input at the command line: checks done before any work, and typer's usage errors.

Every command ends a user error with one line ``covis: error: <what>: <problem>`` on
stderr and exit status 2, and writes nothing before its inputs are known to be usable.
The checks here are the ones several commands share; ``run`` makes typer's own usage
errors (an option value that is not a number, an unknown command) one line as well.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import typer

from covis.errors import InputError

__all__ = [
    "MAX_COORDINATE",
    "check_coordinates",
    "check_out_file",
    "check_out_path",
    "check_positive",
    "read_text_file",
    "run",
    "scenario_option",
]

EXIT_USER_ERROR = 2

MAX_COORDINATE = 1e9
"""Largest coordinate or radius magnitude the geometric commands accept. Squared
distances of larger values lose every digit of a metre-scale geometry (and overflow
past 1e154), so the solvers' results would be meaningless."""


def _one_line(message: str) -> str:
    return " ".join(str(message).split())


def run(app: typer.Typer, args: Sequence[str] | None = None) -> NoReturn:
    """Run the typer app; its usage errors become one ``covis: error:`` line, exit 2."""
    try:
        rv = app(args=None if args is None else list(args), prog_name="covis",
                 standalone_mode=False)
    except typer.TyperException as exc:  # click's ClickException / UsageError family
        if type(exc).__name__ == "NoArgsIsHelpError":   # bare `covis`: show the help
            print(exc.format_message(), file=sys.stderr)
            sys.exit(EXIT_USER_ERROR)
        print(f"covis: error: {_one_line(exc.format_message())}", file=sys.stderr)
        sys.exit(EXIT_USER_ERROR)
    except typer.Abort:
        print("covis: error: aborted", file=sys.stderr)
        sys.exit(1)
    sys.exit(rv if isinstance(rv, int) else 0)


def _where(path: Path, field: str | None) -> str:
    """How an output is named in an error: the option and its value (``--out DIR``)."""
    return f"{field} {path}" if field else str(path)


def check_out_path(path: Path, *, field: str = "--out") -> Path:
    """An output folder that exists as a folder, or can be created: not a file, nor under one.

    Leaves nothing behind (a later input error must not leave an empty folder): what the
    write probe creates (:func:`_probe_writable`) is removed again.
    """
    path = Path(path)
    where = _where(path, field)
    if path.exists():
        if not path.is_dir():
            raise InputError("exists and is not a folder", source=where)
        if not os.access(path, os.W_OK | os.X_OK):
            raise InputError("folder is not writable", source=where)
    else:
        _creatable(path, where)
    _probe_writable(path, where)
    return path


def _creatable(path: Path, where: str) -> Path:
    """``path`` (not there yet) can be created: its nearest existing parent is a writable
    folder."""
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"is under {parent}, which is a file, not a folder",
                                 source=where)
            if not os.access(parent, os.W_OK | os.X_OK):
                raise InputError(f"cannot be created: {parent} is not writable", source=where)
            break
    return path


def _probe_writable(folder: Path, where: str) -> None:
    """Create ``folder`` (and its missing parents) and a file in it, then remove all that
    was created: the permission bits do not tell (root may write anywhere by them, yet not
    under /proc nor on a read-only file system)."""
    missing: list[Path] = []
    p = folder.absolute()
    while not p.exists():
        missing.append(p)
        p = p.parent
    created: list[Path] = []
    try:
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
        probe = folder / f".covis-write-test-{os.getpid()}"
        probe.open("xb").close()
        probe.unlink()
    except OSError as exc:
        what = ("cannot be created" if len(created) < len(missing)
                else f"cannot write in {folder}")
        raise InputError(f"{what} ({exc.strerror or exc})", source=where) from None
    finally:
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()


def check_out_file(path: Path, *, field: str | None) -> Path:
    """An output file that can be written: not a folder, its folder not a file nor
    unwritable (probed: :func:`_probe_writable`).  Leaves nothing behind."""
    path = Path(path)
    where = _where(path, field)
    if path.is_dir():
        raise InputError("is a folder; expected a file name", source=where)
    if path.exists():
        if not os.access(path, os.W_OK) or not os.access(path.absolute().parent, os.W_OK):
            raise InputError("file is not writable", source=where)
        return path
    _creatable(path, where)
    _probe_writable(path.absolute().parent, where)
    return path


def scenario_option(name: str, seed: int, *, field: str) -> Any:
    """The simulated scenario named by option ``field`` (``--scenario``, ``--sim``); an
    unknown name is an error naming the option and the choices."""
    from covis.sim.scenario import scenario_by_name

    try:
        return scenario_by_name(name, seed)
    except InputError as exc:
        raise InputError(str(exc).removeprefix(f"{exc.field}: "), field=field) from None


def check_positive(value: float | None, *, field: str, unit: str = "") -> None:
    """``None`` (not given) or a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise InputError(f"must be a positive number{unit}, got {value!r}", field=field)


def read_text_file(path: Path, *, field: str | None = None, what: str = "file") -> str:
    """The UTF-8 text of a config/instance file; a missing, binary or folder path is an error
    (``what`` names the file expected, e.g. ``planning scenario (YAML) file``)."""
    src = _where(path, field)   # "--config FILE" when an option gave it
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError("file not found", source=src) from None
    except IsADirectoryError:
        raise InputError(f"is a folder, not a {what}", source=src) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", source=src) from None
    if b"\x00" in data:
        raise InputError("not a text file (binary content)", source=src)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("not a text file (not UTF-8)", source=src) from None


def check_coordinates(values: Any, *, source: str | None, field: str) -> None:
    """Every value finite and at most ``MAX_COORDINATE`` in magnitude."""
    import numpy as np

    a = np.asarray(values, dtype=np.float64)
    bad = ~np.isfinite(a) | (np.abs(a) > MAX_COORDINATE)
    if bad.any():
        v = float(a.reshape(-1)[int(np.flatnonzero(bad.reshape(-1))[0])])
        raise InputError(f"value {v:g} is not finite or beyond {MAX_COORDINATE:g} in magnitude "
                         "(squared distances would lose all precision)",
                         source=source, field=field)
