"""Algorithm 1 as a streaming state machine: one epoch in, one result out.

WAIT_CONNECTED -> WAIT_RIGID -> LOCALIZED -> ORIENTED -> TRACKING, and DEGRADED whenever
rigidity is lost after localization (the last estimate is held, the rigidity eigenvalue
keeps being reported, the previous state comes back when the graph is rigid again).

Robots are identified by their UWB node id: ``ugvs`` and ``mavs`` are subsets of
``nodes``; the other nodes are static (no VIO, fixed antenna height).

The localizer is a thin orchestrator of its stages, each in its own module:
:mod:`~covis.localization.vio_altitude` (VIO displacements, heights),
:mod:`~covis.localization.range_ingest` (range correction, projection, smoothing),
:mod:`~covis.localization.gauge_estimate` (realization and graph health),
:mod:`~covis.localization.bias` (range bias calibration) and
:mod:`~covis.localization.frames` (orientation, the gauge -> common map, yaw offsets).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence

from covis.errors import LocalizationError
from covis.localization.bias import RangeBiases
from covis.localization.config import LocalizerConfig
from covis.localization.frames import FrameRefinement, FrameTracker
from covis.localization.gauge_estimate import GaugeEstimate
from covis.localization.range_ingest import RangeIngest
from covis.localization.types import (
    HealthRecord,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerState,
    elapsed_epoch,
)
from covis.localization.vio_altitude import VioAltitude
from covis.stamps import Elapsed, stamp_ns

__all__ = ["CollaborativeLocalizer"]

log = logging.getLogger(__name__)

_S = LocalizerState


class CollaborativeLocalizer:
    """Collaborative UWB + VIO + altitude + lidar localizer (Algorithm 1)."""

    def __init__(
        self, nodes: Sequence[str], origin: str, axis: str, *, ugvs: Sequence[str] = (),
        mavs: Sequence[str] = (), config: LocalizerConfig | None = None,
        vio_yaw_offsets_rad: Mapping[str, float] | None = None,
    ) -> None:
        self.nodes = tuple(str(n) for n in nodes)
        if len(set(self.nodes)) != len(self.nodes):
            raise LocalizationError("duplicate node ids")
        for name, v in (("origin", origin), ("axis", axis)):
            if v not in self.nodes:
                raise LocalizationError(f"{name} node {v!r} is not among the nodes")
        if origin == axis:
            raise LocalizationError("origin and axis must be different nodes")
        for v in (*ugvs, *mavs):
            if v not in self.nodes:
                raise LocalizationError(f"robot {v!r} is not among the nodes")
        self.origin, self.axis = origin, axis
        self.ugvs, self.mavs = tuple(ugvs), tuple(mavs)
        self.config = config or LocalizerConfig()
        self._idx = {n: k for k, n in enumerate(self.nodes)}
        self._bias = RangeBiases(self.config.bias, self.nodes)
        self._vio = VioAltitude(self.nodes, self.mavs, self.config)
        self._ranges = RangeIngest(self.nodes, self.config, self._bias)
        self._estimate = GaugeEstimate(self.nodes, origin, axis, self.config)
        self._frames = FrameTracker(self.nodes, origin, ugvs=self.ugvs, mavs=self.mavs,
                                    vio_yaw_offsets_rad=vio_yaw_offsets_rad)
        self._state = _S.WAIT_CONNECTED
        self._last_t: float | None = None
        self._clock = Elapsed()     # the stages compute in seconds since the first epoch
        self._last_stamp: tuple[float, int] = (0.0, 0)

    # ----------------------------------------------------------------- public API
    @property
    def state(self) -> LocalizerState:
        return self._state

    @property
    def frame_refinement(self) -> FrameRefinement:
        """The lidar refinement of the common frame's yaw (corrections applied so far)."""
        return self._frames.refinement

    def set_yaw_offsets(self, offsets_rad: Mapping[str, float]) -> None:
        """Odometry-frame yaw offsets known outside the localizer (e.g. the mission's
        estimate from the calibration manoeuvre): used for the robots' VIO displacements
        in the common frame from the next epoch on."""
        self._frames.set_yaw_offsets(offsets_rad)

    def odometry_restarted(self, robots: Iterable[str]) -> None:
        """These robots' odometry (VIO) restarted at a new origin (the mission's restart
        rule, ``covis.mission.frames.FrameOffsets.watch``): their yaw offsets are
        withdrawn (until estimated or set again) and no VIO displacement is taken across
        the restart."""
        for r in robots:
            self._frames.forget_yaw_offset(r)
            self._vio.forget(r)

    def step(self, epoch: LocalizationEpoch) -> LocalizationResult:
        """Ingest one epoch of messages and return the estimate and health record."""
        stamp = (float(epoch.t_s), stamp_ns(epoch.t_ns, epoch.t_s))   # the source's clock
        epoch = elapsed_epoch(epoch, self._clock)
        t = epoch.t_s
        if self._last_t is not None and t < self._last_t:
            t = self._last_t  # an epoch from the past: process at the latest time
            stamp = self._last_stamp
        est, frames, ranges = self._estimate, self._frames, self._ranges
        # VIO displacements since the last epoch (in the common frame where known)
        deltas = self._vio.displacements(epoch.vio, frames.yaw_offsets_rad, frames.oriented)
        self._vio.fuse(epoch, est.positions_xy, ranges.correct)     # 1. altitude fusion
        ranges.predict(t, deltas, est.positions_xy, frames.common)  # 3a. VIO-predicted ranges
        ranges.ingest(t, epoch.ranges, self._vio.heights_m)         # 2 + 3b. project, gate
        state, health, accepted = est.update(                       # 4 + 6. realize, health
            t, ranges.active_nodes(), ranges.estimates(t), ranges.sigma_xy_m, frames.oriented)
        if accepted is not None:
            self._bias.localized(t, accepted.keys, accepted.ranges_m, est.positions_xy)
        if state in (_S.LOCALIZED, _S.TRACKING) and not frames.oriented and epoch.lidar:
            if frames.orient(epoch.lidar, est.positions_xy, self._vio.heights_m,   # 5. orient
                             self._vio.last_vio, self.config.orientation,
                             sigma_m=est.crlb_nodes_m):
                state = _S.ORIENTED
        elif frames.oriented and state is _S.TRACKING:
            frames.track(est.positions_xy, deltas)                  # keep gauge -> common
        frames.note_motion(self._vio.last_vio)
        if frames.oriented and epoch.lidar and state in (_S.ORIENTED, _S.TRACKING):
            frames.refine(epoch.lidar, est.positions_xy, self._vio.heights_m,   # 5b. refine
                          self._vio.last_vio, est.crlb_nodes_m, self.config.orientation)
        frames.remember(est.positions_xy)
        frames.update_yaw_offsets(self._vio.last_vio, est.positions_xy)
        self._maybe_calibrate()
        self._state = state
        self._last_t, self._last_stamp = t, stamp
        health = HealthRecord(**{**health.__dict__, "state": state, "t_s": stamp[0]})
        return self._result(stamp, state, health)

    # ----------------------------------------------------------------- biases
    def _maybe_calibrate(self) -> None:
        """Once the snapshots are in: solve the biases, move the range filters and the
        estimate onto them (the mirror of the current estimate kept)."""
        if not self._bias.ready():
            return
        try:
            up = self._bias.calibrate(
                self._ranges.sigma_xy_m, self._idx[self.origin], self._idx[self.axis],
                huber_m=self.config.realization.huber_m)
        except (LocalizationError, ValueError) as exc:
            log.warning("range bias calibration failed: %s", exc)
            return
        self._ranges.shift_filters(up.shift_m)      # move the filters onto the new bias
        self._estimate.replace(up.nodes, up.positions_xy)
        log.info("range biases calibrated: common %.3f m, per node %s", up.common_m,
                 [round(float(b), 3) for b in up.per_node_m])

    # ----------------------------------------------------------------- output
    def _result(self, stamp: tuple[float, int], state: LocalizerState, health: HealthRecord
                ) -> LocalizationResult:
        est, frames = self._estimate, self._frames
        positions = ({self.nodes[k]: frames.common(p).copy()
                      for k, p in est.positions_xy.items()} if est.localized else {})
        return LocalizationResult(
            t_s=stamp[0], t_ns=stamp[1], state=state, health=health, positions_xy=positions,
            poses=frames.poses(positions, self._vio.last_vio, self._vio.heights_m),
            orientation_rad=frames.theta_rad if frames.oriented else None,
            mirrored=frames.mirrored if frames.oriented else None,
            altitude=dict(self._vio.altitude), rejected_ranges=dict(self._ranges.rejected),
            sigma_measured_m=est.sigma_measured_m,
            crlb_m=dict(est.crlb_nodes_m),
            range_bias_common_m=self._bias.common_m + self.config.range_offset_m,
            range_bias_per_node_m={n: float(b) for n, b in zip(self.nodes, self._bias.node_m,
                                                               strict=True)},
            bias_calibrated=self._bias.calibrated and self.config.bias.mode != "none",
        )
