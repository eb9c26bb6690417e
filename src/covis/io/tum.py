"""TUM trajectory files (``t x y z qx qy qz qw``, one pose per line), as read by evo."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from covis.errors import InputError
from covis.io.atomic import write_atomic

__all__ = ["format_tum", "read_tum", "write_tum"]


def format_tum(t_s: np.ndarray, positions_xyz: np.ndarray, orientations_wxyz: np.ndarray) -> str:
    """TUM text for n poses; orientations are wxyz (written in TUM's xyzw order)."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.asarray(positions_xyz, dtype=float).reshape(-1, 3)
    q = np.asarray(orientations_wxyz, dtype=float).reshape(-1, 4)
    if not (len(t) == len(p) == len(q)):
        raise InputError(f"TUM arrays differ in length: t {len(t)}, xyz {len(p)}, wxyz {len(q)}")
    rows = np.column_stack([t, p, q[:, 1:4], q[:, 0]])
    return "".join(
        f"{r[0]:.9f} " + " ".join(f"{v:.9g}" for v in r[1:]) + "\n" for r in rows
    )


def write_tum(
    path: Path, t_s: np.ndarray, positions_xyz: np.ndarray, orientations_wxyz: np.ndarray
) -> None:
    """Write a TUM trajectory atomically."""
    write_atomic(Path(path), format_tum(t_s, positions_xyz, orientations_wxyz))


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a TUM file; returns (t_s (n,), positions_xyz (n,3), orientations_wxyz (n,4))."""
    path = Path(path)
    rows: list[list[float]] = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 8:
            raise InputError(f"line {lineno}: expected 8 values, got {len(parts)}", source=str(path))
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise InputError(f"line {lineno}: not a number", source=str(path)) from None
    a = np.array(rows, dtype=float).reshape(-1, 8)
    return a[:, 0].copy(), a[:, 1:4].copy(), a[:, [7, 4, 5, 6]].copy()
