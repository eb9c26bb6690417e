"""Messages in and out of the collaborative localizer (one epoch in, one result out)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Protocol, TypeVar

import numpy as np

from covis.graph import RangeMeasurement
from covis.localization.altitude import AltitudeEstimate
from covis.stamps import Elapsed, stamp_ns

__all__ = [
    "HealthRecord",
    "LidarScan",
    "LocalizationEpoch",
    "LocalizationResult",
    "Localizer",
    "LocalizerState",
    "Pose",
    "VioSample",
    "elapsed_epoch",
]


class LocalizerState(StrEnum):
    WAIT_CONNECTED = "WAIT_CONNECTED"
    WAIT_RIGID = "WAIT_RIGID"
    LOCALIZED = "LOCALIZED"
    ORIENTED = "ORIENTED"
    TRACKING = "TRACKING"
    DEGRADED = "DEGRADED"
    AMBIGUOUS = "AMBIGUOUS"          # rigid, not globally rigid: ``ambiguous_nodes`` can flip
    INCONSISTENT = "INCONSISTENT"    # the ranges fail the chi-square test at ``inconsistent_nodes``


@dataclass(frozen=True)
class VioSample:
    """A robot's own VIO pose in its own odometry frame (drifts)."""

    t_s: float
    position_xyz: np.ndarray
    orientation_wxyz: np.ndarray
    t_ns: int | None = None


@dataclass(frozen=True)
class LidarScan:
    """One UGV lidar scan, points in the UGV body frame (x forward, z up)."""

    ugv: str
    t_s: float
    points_xyz: np.ndarray
    visible_mavs: tuple[str, ...]
    t_ns: int | None = None


@dataclass(frozen=True)
class LocalizationEpoch:
    t_s: float
    ranges: tuple[RangeMeasurement, ...]
    vio: Mapping[str, VioSample] = field(default_factory=dict)
    rangefinder_m: Mapping[str, float | None] = field(default_factory=dict)
    lidar: tuple[LidarScan, ...] = ()
    t_ns: int | None = None
    """The epoch's stamp as integer nanoseconds (None: only ``t_s``); every message's
    ``t_ns`` likewise.  See :mod:`covis.stamps`."""


@dataclass(frozen=True)
class HealthRecord:
    t_s: float
    n_nodes: int
    n_edges: int
    connected: bool
    algebraic_connectivity: float
    rigidity_eigenvalue: float
    infinitesimally_rigid: bool
    state: LocalizerState
    crlb_rmse_m: float | None


@dataclass(frozen=True)
class Pose:
    position_xyz: np.ndarray
    orientation_wxyz: np.ndarray


@dataclass(frozen=True)
class LocalizationResult:
    t_s: float
    state: LocalizerState
    health: HealthRecord
    positions_xy: Mapping[str, np.ndarray]   # gauge frame until ORIENTED, then the common frame
    poses: Mapping[str, Pose]                # once ORIENTED (robots with VIO)
    orientation_rad: float | None
    mirrored: bool | None
    # additions beyond the contract
    altitude: Mapping[str, AltitudeEstimate] = field(default_factory=dict)
    rejected_ranges: Mapping[str, int] = field(default_factory=dict)   # cumulative, by reason
    sigma_measured_m: float | None = None    # range sigma measured from the residuals
    crlb_m: Mapping[str, float] = field(default_factory=dict)          # per-node bound
    range_bias_common_m: float = 0.0
    range_bias_per_node_m: Mapping[str, float] = field(default_factory=dict)
    bias_calibrated: bool = False
    # per-node 1-sigma (sigma_x, sigma_y) in m, where the localizer provides one
    sigma_xy_m: Mapping[str, np.ndarray] = field(default_factory=dict)
    # per node: "antenna" (the UWB antenna's position) or "body" (the body origin: the
    # antenna lever arm applied with a known heading); nodes not listed: "antenna"
    frame: Mapping[str, str] = field(default_factory=dict)
    anchored: bool = False                   # positions in the surveyed anchors' frame
    ambiguous_nodes: tuple[str, ...] = ()    # AMBIGUOUS: the nodes that can flip
    inconsistent_nodes: tuple[str, ...] = ()
    # offset states (node, pair or 'common') whose estimate contradicts their prior
    offsets_off_prior: tuple[str, ...] = ()
    # nodes fixed by an offset prior, not by the ranges (AMBIGUOUS; tracker_health)
    offset_traded_nodes: tuple[str, ...] = ()
    nlos_rejected: int = 0                   # ranges gated as NLOS (cumulative)
    anchor_residual_sigma: Mapping[str, float] = field(default_factory=dict)
    t_ns: int | None = None                  # the epoch's stamp, integer ns (None: unknown)


_Stamped = TypeVar("_Stamped", RangeMeasurement, VioSample, LidarScan)


class Localizer(Protocol):
    """What a mission needs of a localizer: one epoch of messages in, one estimate out
    (:class:`~covis.localization.CollaborativeLocalizer`,
    :class:`~covis.localization.tracker_localizer.TrackerLocalizer`)."""

    def step(self, epoch: LocalizationEpoch) -> LocalizationResult: ...


def elapsed_epoch(epoch: LocalizationEpoch, clock: Elapsed) -> LocalizationEpoch:
    """``epoch`` with every ``t_s`` in seconds since ``clock``'s origin (the first epoch's
    stamp), computed from the integer stamps; ``t_ns`` stays the source's stamp.  What a
    localizer computes with, so its results do not depend on the stamps' origin.  A range
    without a stamp (``t_ns`` None and ``t_s`` 0) stays unstamped."""
    t_ns = stamp_ns(epoch.t_ns, epoch.t_s)
    t_s = clock.s(t_ns)

    def moved(msg: _Stamped) -> _Stamped:
        ns = stamp_ns(msg.t_ns, msg.t_s)
        return replace(msg, t_s=clock.s(ns), t_ns=ns)

    ranges = tuple(moved(m) if isinstance(m, RangeMeasurement) and (m.t_ns is not None or m.t_s)
                   else m for m in epoch.ranges)
    return replace(epoch, t_s=t_s, t_ns=t_ns, ranges=ranges,
                   vio={r: moved(v) for r, v in epoch.vio.items()},
                   lidar=tuple(moved(sc) for sc in epoch.lidar))
