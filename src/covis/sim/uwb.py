"""UWB ranging model (DWM1001-like): all pairs, or a schedule's pairs, on one radio channel.

Per epoch the pairs to range are every pair (a before b in mapping order) or, with
``pairs=``, one cycle of a ranging schedule (repeats allowed, in the order given). With
``exchange_air_time_s`` set, the channel carries at most ``floor(period_s /
exchange_air_time_s)`` two-way exchanges per epoch; requests beyond that collide and are
lost (flag ``collided``). Per requested pair (a, b) with true distance d <= max_range_m:
1. the packet is lost with probability ``packet_loss`` (no measurement);
2. z = d + N(0, sigma_m);
3. if the segment a-b is blocked by a solid box (NLOS), z += U(nlos_bias_min_m, nlos_bias_max_m);
4. with probability ``outlier_prob_los`` (LoS) or ``outlier_prob_nlos`` (NLOS) a gross
   multipath error U(outlier_min_m, outlier_max_m) is added;
5. z is clipped at 0.
Static UWB nodes on the ground are just more entries of ``positions_xyz``. The reported
``sigma_m`` is the nominal Gaussian sigma (the receiver does not know about NLOS).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from covis.errors import SimulationError
from covis.graph import RangeMeasurement
from covis.sim.raycast import segment_blocked
from covis.sim.world import World

__all__ = ["UwbModel", "UwbRanges"]


@dataclass(frozen=True)
class UwbRanges:
    """Arrays behind one epoch's measurements (for statistics and plots)."""

    pairs: list[tuple[str, str]]
    true_m: np.ndarray
    measured_m: np.ndarray
    received: np.ndarray
    nlos: np.ndarray
    outlier: np.ndarray
    collided: np.ndarray


class UwbModel(BaseModel):
    """UWB noise model; the defaults are the project's documented simulation defaults."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sigma_m: float = Field(default=0.10, ge=0, description="Gaussian range noise (m)")
    nlos_bias_min_m: float = Field(default=0.3, ge=0)
    nlos_bias_max_m: float = Field(default=1.0, ge=0)
    outlier_prob_los: float = Field(default=0.002, ge=0, le=1)
    outlier_prob_nlos: float = Field(default=0.02, ge=0, le=1)
    outlier_min_m: float = Field(default=1.0, ge=0)
    outlier_max_m: float = Field(default=3.0, ge=0)
    packet_loss: float = Field(default=0.05, ge=0, le=1)
    rate_hz: float = Field(default=10.0, gt=0, description="ranging epochs (cycles) per second")
    max_range_m: float = Field(default=40.0, gt=0)
    exchange_air_time_s: float | None = Field(
        default=None, gt=0,
        description="air time of one two-way exchange (s); None: an ideal channel")

    @model_validator(mode="after")
    def _check_bounds(self) -> UwbModel:
        if self.nlos_bias_max_m < self.nlos_bias_min_m:
            raise ValueError("nlos_bias_max_m must be >= nlos_bias_min_m")
        if self.outlier_max_m < self.outlier_min_m:
            raise ValueError("outlier_max_m must be >= outlier_min_m")
        return self

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def exchanges_per_epoch(self) -> int | None:
        """Channel capacity of one epoch (None: unlimited)."""
        if self.exchange_air_time_s is None:
            return None
        return int(np.floor(self.period_s / self.exchange_air_time_s + 1e-9))

    def simulate(
        self,
        world: World,
        positions_xyz: Mapping[str, np.ndarray],
        rng: np.random.Generator,
        pairs: Sequence[tuple[str, str]] | None = None,
    ) -> UwbRanges:
        """One epoch of ranging (all pairs, or ``pairs``), with the truth and the error flags."""
        ids = list(positions_xyz)
        if len(set(ids)) != len(ids):
            raise SimulationError("UWB node ids must be unique")
        P = np.array([np.asarray(positions_xyz[k], dtype=np.float64).reshape(3) for k in ids])
        if len(ids) and not np.all(np.isfinite(P)):
            raise SimulationError("UWB node positions must be finite")
        if pairs is None:
            ia, ib = np.triu_indices(len(ids), k=1)
        else:
            index = {k: i for i, k in enumerate(ids)}
            for a, b in pairs:
                for end in (a, b):
                    if end not in index:
                        raise SimulationError(f"scheduled pair ({a!r}, {b!r}) names unknown "
                                              f"UWB node {end!r}")
                if a == b:
                    raise SimulationError(f"scheduled pair ({a!r}, {b!r}) is a self-loop")
            ia = np.array([index[a] for a, _ in pairs], dtype=np.intp)
            ib = np.array([index[b] for _, b in pairs], dtype=np.intp)
        true_m = np.linalg.norm(P[ia] - P[ib], axis=1)
        n = len(ia)
        # draw every random number for every pair, in a fixed order: reproducible streams
        lost = rng.random(n) < self.packet_loss
        gauss = rng.normal(0.0, self.sigma_m, size=n)
        bias = rng.uniform(self.nlos_bias_min_m, self.nlos_bias_max_m, size=n)
        u_out = rng.random(n)
        out_mag = rng.uniform(self.outlier_min_m, self.outlier_max_m, size=n)
        nlos = segment_blocked(world, P[ia], P[ib]) if n else np.zeros(0, dtype=bool)
        outlier = u_out < np.where(nlos, self.outlier_prob_nlos, self.outlier_prob_los)
        z = true_m + gauss + np.where(nlos, bias, 0.0) + np.where(outlier, out_mag, 0.0)
        z = np.maximum(z, 0.0)
        collided = np.zeros(n, dtype=bool)
        capacity = self.exchanges_per_epoch
        if capacity is not None:
            collided[capacity:] = True  # beyond the epoch's air time: lost in collisions
        received = ~lost & ~collided & (true_m <= self.max_range_m)
        return UwbRanges(
            pairs=[(ids[i], ids[j]) for i, j in zip(ia, ib, strict=True)],
            true_m=true_m, measured_m=z, received=received, nlos=nlos, outlier=outlier,
            collided=collided,
        )

    def measure(
        self,
        world: World,
        positions_xyz: Mapping[str, np.ndarray],
        t_s: float,
        rng: np.random.Generator,
        pairs: Sequence[tuple[str, str]] | None = None,
    ) -> list[RangeMeasurement]:
        """One epoch of received ranges: every pair (a before b in mapping order) or ``pairs``."""
        r = self.simulate(world, positions_xyz, rng, pairs)
        return [
            RangeMeasurement(a=a, b=b, range_m=float(z), sigma_m=self.sigma_m, t_s=float(t_s))
            for (a, b), z, ok in zip(r.pairs, r.measured_m, r.received, strict=True)
            if ok
        ]
