"""write_atomic: whole file or nothing, ordinary permissions."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from covis.io.atomic import write_atomic


def test_writes_text_and_bytes_with_umask_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        write_atomic(tmp_path / "a" / "x.txt", "hello\n")
        write_atomic(tmp_path / "a" / "y.bin", b"\x00\x01")
    finally:
        os.umask(old)
    assert (tmp_path / "a" / "x.txt").read_text() == "hello\n"
    assert (tmp_path / "a" / "y.bin").read_bytes() == b"\x00\x01"
    mode = stat.S_IMODE((tmp_path / "a" / "x.txt").stat().st_mode)
    assert mode == 0o644


def test_failed_write_leaves_old_file_and_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "x.txt"
    write_atomic(target, "old")
    with pytest.raises(TypeError):
        write_atomic(target, 123)  # type: ignore[arg-type]
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.txt"]
