"""Atomic file output: a reader never sees a half-written file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["temp_beside", "write_atomic"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temp_beside(path: Path) -> tuple[int, Path]:
    """Create the temporary file for an atomic write of ``path`` (same folder, so that
    ``os.replace`` is atomic), with the permissions of an ordinary new file.

    Returns the open file descriptor and the temporary path.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.fchmod(fd, 0o666 & ~_umask())
    return fd, Path(tmp)


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write a file atomically: temp file in the same folder, then rename.

    The file gets the permissions a plain ``open(path, "w")`` would give it (0666 less
    the umask), not the private 0600 of a temporary file.
    """
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = temp_beside(path)
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
