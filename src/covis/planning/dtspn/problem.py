"""The problem in boundary coordinates: a region is visited at boundary angle ``phi``
with heading ``theta``; a solution is an order plus one (phi, theta) per position."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from covis.planning.dtspn.instance import tour_legs
from covis.planning.dtspn.settings import DtspnSettings

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class _Problem:
    centers: np.ndarray  # (n, 2)
    radii: np.ndarray  # (n,) effective (inset) radii
    rho: float
    start: np.ndarray | None
    closed: bool
    settings: DtspnSettings = field(default_factory=DtspnSettings)
    clock: Callable[[], float] = time.perf_counter
    """The clock that the deadlines are measured on (seconds)."""

    def configs(self, regions: np.ndarray, phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Boundary configurations; ``regions`` broadcasts against ``phi`` / ``theta``."""
        c = self.centers[regions]
        r = self.radii[regions]
        out = np.empty((*np.broadcast(phi, theta).shape, 3))
        out[..., 0] = c[..., 0] + r * np.cos(phi)
        out[..., 1] = c[..., 1] + r * np.sin(phi)
        out[..., 2] = np.mod(theta, _TWO_PI)
        return out


@dataclass
class _State:
    """A solution: order plus boundary angle and heading per position in the order."""

    order: np.ndarray  # (n,) region ids
    phi: np.ndarray  # (n,)
    theta: np.ndarray  # (n,)
    length: float

    def copy(self) -> _State:
        return _State(self.order.copy(), self.phi.copy(), self.theta.copy(), self.length)


def _length(prob: _Problem, order: np.ndarray, phi: np.ndarray, theta: np.ndarray) -> float:
    q = prob.configs(order, phi, theta)
    return float(tour_legs(q, prob.rho, closed=prob.closed, start=prob.start).sum())
