"""The DTSPN's inputs and outputs: disk instances, tours and their Dubins legs."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from covis.errors import InputError
from covis.planning.dubins import dubins_lengths

__all__ = ["DtspnTour", "parse_disk_instance", "tour_legs"]


@dataclass(frozen=True)
class DtspnTour:
    """A Dubins tour (or open path) through disk regions.

    ``order[k]`` is the region visited ``k``-th and ``configs[k]`` its visit
    configuration ``(x, y, theta)``. With ``start`` the path begins at that fixed
    configuration (and returns to it when ``closed``); without it a closed tour
    returns from the last configuration to the first. ``length`` is the exact sum of
    the shortest Dubins paths (``leg_lengths_m``) along the sequence.
    """

    rho: float
    length: float
    order: list[int]
    configs: np.ndarray
    closed: bool
    start: np.ndarray | None = None
    leg_lengths_m: np.ndarray = field(default_factory=lambda: np.zeros(0))


def tour_legs(
    configs: np.ndarray, rho: float, *, closed: bool, start: np.ndarray | None = None
) -> np.ndarray:
    """Lengths of the Dubins legs along ``[start,] configs[0], ..., configs[-1] [, back]``."""
    seq = np.asarray(configs, dtype=np.float64).reshape(-1, 3)
    if start is not None:
        seq = np.vstack([np.asarray(start, dtype=np.float64)[None, :], seq])
    if seq.shape[0] == 0:
        return np.zeros(0)
    a = seq[:-1]
    b = seq[1:]
    if closed:
        a = np.vstack([a, seq[-1:]])
        b = np.vstack([b, seq[:1]])
    if a.shape[0] == 0:
        return np.zeros(0)
    return dubins_lengths(a, b, rho)[0]


def parse_disk_instance(text: str, *, source: str = "instance") -> tuple[np.ndarray, np.ndarray]:
    """Parse ``x y radius`` lines (blank lines and ``#`` comments ignored).

    Raises :class:`InputError` naming the line for anything that is not three finite
    numbers with a positive radius, or for an instance without regions.
    """
    rows: list[tuple[float, float, float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 3:
            raise InputError(
                f"expected 'x y radius', got {len(parts)} fields: {raw.strip()!r}",
                source=source, field=f"line {lineno}")
        try:
            x, y, r = (float(p) for p in parts)
        except ValueError:
            raise InputError(f"not a number in {raw.strip()!r}", source=source,
                             field=f"line {lineno}") from None
        if not all(math.isfinite(v) for v in (x, y, r)):
            raise InputError(f"non-finite value in {raw.strip()!r}", source=source,
                             field=f"line {lineno}")
        if r <= 0.0:
            raise InputError(f"radius must be positive, got {r!r}", source=source,
                             field=f"line {lineno}")
        rows.append((x, y, r))
    if not rows:
        raise InputError("no regions (expected one 'x y radius' line per disk)", source=source)
    arr = np.array(rows, dtype=np.float64)
    return arr[:, :2].copy(), arr[:, 2].copy()
