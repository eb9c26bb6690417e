"""Frozen, validated configuration of the collaborative localizer (one model per step)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from covis.localization.tracker import TrackerConfig

__all__ = [
    "AltitudeConfig",
    "BiasConfig",
    "LocalizerConfig",
    "OrientationConfig",
    "ProjectionConfig",
    "RealizationConfig",
    "SmoothingConfig",
]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class AltitudeConfig(_Frozen):
    """Range-finder height unless it disagrees with UWB+VIO by more than ``threshold_m``."""

    threshold_m: float = Field(default=1.0, gt=0)
    uwb_weight: float = Field(default=0.2, ge=0, le=1, description="blend of UWB height into VIO height")


class ProjectionConfig(_Frozen):
    """3D -> planar ranges; near-vertical ranges (|dh|/d above the ratio) are ill-conditioned."""

    ill_conditioned_ratio: float = Field(default=0.9, gt=0, lt=1)
    drop_ill_conditioned: bool = True


class SmoothingConfig(_Frozen):
    """Per-edge Kalman filter: VIO-predicted range change, UWB correction, innovation gate."""

    range_sigma_m: float = Field(default=0.10, gt=0, description="UWB range noise (1 sigma)")
    process_sigma_m_per_sqrt_s: float = Field(default=0.05, ge=0)
    vio_sigma_m: float = Field(default=0.01, ge=0, description="VIO translation noise per epoch")
    gate_sigma: float = Field(default=3.0, gt=0)
    gate_min_m: float = Field(default=0.10, ge=0)
    reinit_after: int = Field(default=10, ge=1, description="consecutive gated ranges that restart a filter")
    reinit_after_up: int = Field(default=30, ge=1, description="the same, for longer ranges (NLOS)")
    max_range_m: float = Field(default=100.0, gt=0)
    max_age_s: float = Field(default=1.0, gt=0, description="an edge older than this leaves the graph")


class BiasConfig(_Frozen):
    """Constant range biases: fixed values and/or self-calibration from the ranges.

    ``mode``: ``none`` (only the fixed values), ``common`` (one offset for every range,
    estimated jointly with the positions), ``per_node`` (a common offset plus per-node
    deviations with a Gaussian prior of ``prior_sigma_m``), ``per_edge`` (a common offset
    plus per-edge deviations, same prior; needs a moving team).  ``per_node_m`` holds values
    from a separate calibration recording (subtracted as b_i + b_j), ``per_pair_m``
    likewise per pair (``"a-b"`` keys, subtracted from that pair's ranges).
    """

    mode: Literal["none", "common", "per_node", "per_edge"] = "common"
    calibration_s: float = Field(default=3.0, ge=0, description="ranges averaged before calibrating")
    snapshots: int = Field(default=5, ge=1, description="epochs of the window used jointly")
    prior_sigma_m: float = Field(default=0.05, gt=0)
    per_node_m: dict[str, float] = Field(default_factory=dict)
    per_pair_m: dict[str, float] = Field(default_factory=dict)


class RealizationConfig(_Frozen):
    """Robust (Huber) nonlinear least squares with the origin/axis gauge."""

    huber_m: float = Field(default=0.20, gt=0, description="Huber threshold on range residuals")
    max_iterations: int = Field(default=20, ge=1)
    tolerance_m: float = Field(default=1e-4, gt=0)
    rigidity_threshold: float = Field(default=1e-6, ge=0, description="lambda_4 below this = not rigid")
    cold_solver: Literal["scipy", "lm"] = Field(
        default="scipy", description="first solve: scipy least_squares (TRF) or the LM solver")
    cold_max_nfev: int = Field(default=200, ge=1)
    sigma_ema: float = Field(default=0.1, gt=0, le=1, description="smoothing of the measured sigma")


class OrientationConfig(_Frozen):
    """Lidar score search: radius counts at R_MAV and 2 R_MAV, coarse-to-fine in theta."""

    r_mav_m: float = Field(default=0.25, gt=0)
    coarse_steps: int = Field(default=72, ge=4)
    tolerance_rad: float = Field(default=1e-3, gt=0)
    refine_candidates: int = Field(default=3, ge=1)
    min_visible: int = Field(default=2, ge=1, description="one MAV cannot fix the mirror")
    min_score: float = Field(default=0.3, ge=0, description="per visible MAV, below = no orientation")
    ugv_body_height_m: float = Field(default=0.0, description="height of the UGV body frame origin")


class LocalizerConfig(_Frozen):
    """Root config of :class:`covis.localization.CollaborativeLocalizer`."""

    altitude: AltitudeConfig = AltitudeConfig()
    projection: ProjectionConfig = ProjectionConfig()
    smoothing: SmoothingConfig = SmoothingConfig()
    bias: BiasConfig = BiasConfig()
    realization: RealizationConfig = RealizationConfig()
    orientation: OrientationConfig = OrientationConfig()
    range_offset_m: float = Field(default=0.0, description="constant subtracted from every range")
    range_scale: float = Field(default=1.0, gt=0, description="corrected = (raw - offset) / scale; "
                               "from a separate calibration recording (not observable from "
                               "ranges alone: a scaled realization fits them equally well)")
    static_heights_m: dict[str, float] = Field(
        default_factory=dict, description="UWB antenna height of nodes without altitude sensing"
    )
    tracker: TrackerConfig | None = Field(
        default=None, description="range-tracker tuning (covis.localization.tracker)")
