"""The YAML of ``covis localize``: which topics carry which sensor of which node.

Ground-truth topics (``nodes.<id>.truth``) are named here so the replay can hand them to
the evaluation; the estimator never sees them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from covis.errors import InputError
from covis.io.config_file import read_yaml_mapping, validation_input_error
from covis.localization import LocalizerConfig
from covis.localization.range_survey import RangeSurvey, parse_pair_key
from covis.localization.tracker_localizer import anchors_span_plane
from covis.mission.config import MissionConfig

__all__ = ["EvaluationConfig", "LocalizeRunConfig", "NodeConfig", "RangesConfig",
           "VioYawOffset", "load_run_config", "range_survey",
           "vio_yaw_offsets_rad"]

_Finite = Annotated[float, Field(allow_inf_nan=False)]
_Sigma = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class RangesConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    topic_pattern: str = "/uwb/tof/n_{a}/n_{b}/distance"
    offset_m: float = 0.0
    scale: float = Field(default=1.0, gt=0)
    stamp: Literal["bag", "header"] = "bag"
    # stamp: header without epoch markers: a range arrives (bag time) after it was
    # measured (header stamp); one stamped up to this long before the epoch it arrives in
    # is kept (late, at its own stamp), an older one is dropped (counted out_of_order)
    max_latency_s: float = Field(default=0.5, ge=0, allow_inf_nan=False)
    unmatched_topics: Literal["skip", "error"] = "skip"
    max_range_m: float = Field(default=100.0, gt=0)
    duplicate_window_s: float = Field(default=0.005, ge=0)
    # a survey of the range offsets from a calibration recording (covis localize
    # --survey-offsets writes one): subtracted from the ranges before the localizer,
    # on top of offset_m; a pair's offset is node_offsets_m[a] + node_offsets_m[b] +
    # pair_offsets_m["a-b"]; the sigmas are each declared value's 1-sigma
    node_offsets_m: dict[str, _Finite] = Field(default_factory=dict)
    node_offsets_sigma_m: _Sigma = 0.0
    pair_offsets_m: dict[str, _Finite] = Field(default_factory=dict)
    pair_offsets_sigma_m: _Sigma = 0.0

    @field_validator("node_offsets_m", "pair_offsets_m", mode="before")
    @classmethod
    def _str_keys(cls, v: Any) -> Any:
        return {str(k): x for k, x in v.items()} if isinstance(v, dict) else v

    @field_validator("topic_pattern")
    @classmethod
    def _has_ab(cls, v: str) -> str:
        if "{a}" not in v or "{b}" not in v:
            raise ValueError("must contain {a} and {b}")
        return v


class VioYawOffset(BaseModel):
    """A surveyed yaw of a node's VIO/odometry frame in the localization frame.

    ``yaw_world = yaw_rad + yaw_vio`` (and positions rotate by the same angle); the frame
    is the common frame of :class:`~covis.localization.CollaborativeLocalizer` (its
    ``vio_yaw_offsets_rad``) or the anchors' frame of the range tracker (its heading
    source: antenna lever arm applied, body-origin output).  ``sigma_rad`` is the
    survey's 1-sigma (the tracker adds the lever arm's resulting antenna uncertainty to
    the range noise).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")
    yaw_rad: float = Field(allow_inf_nan=False)
    sigma_rad: float = Field(default=0.0, ge=0, le=math.pi, allow_inf_nan=False)


class NodeConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    truth: str | None = None        # evaluation only (PoseStamped / Odometry)
    vio: str | None = None          # the robot's own odometry (PoseStamped / Odometry)
    rangefinder: str | None = None  # downward range finder (sensor_msgs/msg/Range), MAVs
    lidar: str | None = None        # UGV lidar (sensor_msgs/msg/PointCloud2, body frame)
    depth: str | None = None        # MAV depth camera (sensor_msgs/msg/Image 16UC1 / 32FC1)
    camera_info: str | None = None  # its intrinsics (sensor_msgs/msg/CameraInfo)
    role: Literal["ugv", "mav", "static", "anchor"] = "static"   # anchor = static
    height_m: float = 0.0
    # surveyed anchors and antenna offsets, read by the range tracker (covis.localization.tracker)
    position: tuple[float, float, float] | None = None
    position_sigma_m: float = Field(default=0.05, gt=0)
    antenna_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # surveyed yaw of this node's VIO/odometry frame (needs the vio topic it applies to)
    vio_yaw_offset: VioYawOffset | None = None

    @model_validator(mode="after")
    def _sensors_fit_the_role(self) -> NodeConfig:
        if self.vio_yaw_offset is not None and self.vio is None:
            raise ValueError("vio_yaw_offset needs the node's vio topic")
        if self.lidar is not None and self.role != "ugv":
            raise ValueError("a lidar topic needs role ugv")
        if self.depth is not None and self.role != "mav":
            raise ValueError("a depth topic needs role mav")
        if (self.depth is None) != (self.camera_info is None):
            raise ValueError("depth and camera_info go together")
        return self


class EvaluationConfig(BaseModel):
    """Evaluation-only options (never change the estimate)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    # "fit": also report accuracy against the antenna-frame truth p + R(yaw) l with one
    # body-frame lever arm l fitted jointly with the alignments (metrics.json
    # ``antenna_frame_truth``); the headline ``rmse_m`` stays the body-origin truth.
    lever_arm: Literal["none", "fit"] = "none"


class LocalizeRunConfig(BaseModel):
    """The YAML of ``covis localize`` (unknown keys are errors; ``notes:`` is free-form)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    ranges: RangesConfig = RangesConfig()
    nodes: dict[str, NodeConfig]
    origin: str
    axis: str
    epoch_s: float = Field(default=0.1, gt=0)
    epoch_topic: str | None = None
    """Epoch markers (``std_msgs/Header``, stamp = the epoch's time) as written by
    ``covis.io.sensor_log``: epochs follow the markers and every time is the header stamp,
    converted exactly; None: fixed ``epoch_s`` epochs on the bag clock."""
    localizer_inputs: str | None = None
    """What a recorded mission gave its localizer beyond the sensor streams
    (``diagnostic_msgs/DiagnosticArray``, as ``covis demo`` writes it on
    ``/covis/localizer/input``: frame yaw offsets, NLOS range sigmas, MAVs in view of each
    scan); the replay gives its localizer the same. None: the streams alone."""
    localizer: LocalizerConfig = LocalizerConfig()
    mission: MissionConfig = MissionConfig(mode="localize")
    """The mission settings of the run (written to config.resolved.yaml); ``covis localize``
    runs Algorithm 1 only, so ``mode`` must be ``localize``."""
    evaluation: EvaluationConfig = EvaluationConfig()
    notes: str | None = None
    _path: str | None = PrivateAttr(default=None)

    @property
    def source_path(self) -> str | None:
        """The YAML file this config was read from (:func:`load_run_config`); None when
        it was built in code.  Errors found against a recording name this file."""
        return self._path

    @field_validator("mission")
    @classmethod
    def _localize_mode(cls, v: MissionConfig) -> MissionConfig:
        if v.mode != "localize":
            raise ValueError("covis localize runs the mission in mode 'localize' only")
        return v

    @field_validator("nodes", mode="before")
    @classmethod
    def _nodes(cls, v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): ({} if x is None else x) for k, x in v.items()}
        return v

    @field_validator("origin", "axis", mode="before")
    @classmethod
    def _str(cls, v: Any) -> Any:
        return str(v) if isinstance(v, int) else v


def load_run_config(path: Path) -> LocalizeRunConfig:
    """Read and validate the YAML; InputError naming the file and field on failure."""
    path = Path(path)
    raw = read_yaml_mapping(path)
    try:
        cfg = LocalizeRunConfig.model_validate(raw)
    except ValidationError as exc:
        raise validation_input_error(exc, LocalizeRunConfig, source=str(path)) from None
    for name in ("origin", "axis"):
        if getattr(cfg, name) not in cfg.nodes:
            raise InputError(f"node {getattr(cfg, name)!r} is not in nodes", source=str(path),
                             field=name)
    if cfg.origin == cfg.axis:
        raise InputError("origin and axis must differ", source=str(path), field="axis")
    _check_survey(cfg, str(path))
    if cfg.localizer.tracker is not None:
        with_offset = [n for n, c in cfg.nodes.items() if c.vio_yaw_offset is not None]
        if with_offset and not _anchored(cfg):
            raise InputError(
                "the range tracker takes a vio_yaw_offset in the anchors' frame: it needs "
                "three or more non-collinear surveyed anchors (nodes.<id>.position)",
                source=str(path), field=f"nodes.{with_offset[0]}.vio_yaw_offset")
    cfg._path = str(path)
    return cfg


def _check_survey(cfg: LocalizeRunConfig, source: str) -> None:
    """The survey's node ids and pair keys name configured nodes, each pair once."""
    for node, value in cfg.ranges.node_offsets_m.items():
        if node not in cfg.nodes:
            raise InputError(f"node {node!r} is not in nodes (value {value!r})", source=source,
                             field="ranges.node_offsets_m")
    seen: dict[tuple[str, str], str] = {}
    for key, value in cfg.ranges.pair_offsets_m.items():
        try:
            pair = parse_pair_key(key, cfg.nodes)
        except ValueError as exc:
            raise InputError(f"pair {key!r}: {exc} (value {value!r})", source=source,
                             field="ranges.pair_offsets_m") from None
        if pair in seen:
            raise InputError(f"pair {key!r} is the same pair as {seen[pair]!r}",
                             source=source, field="ranges.pair_offsets_m")
        seen[pair] = key


def range_survey(cfg: LocalizeRunConfig) -> RangeSurvey:
    """The declared range-offset survey of a (validated) config."""
    r = cfg.ranges
    return RangeSurvey(
        node_offsets_m=dict(r.node_offsets_m),
        pair_offsets_m={parse_pair_key(k, cfg.nodes): v for k, v in r.pair_offsets_m.items()},
        node_sigma_m=r.node_offsets_sigma_m, pair_sigma_m=r.pair_offsets_sigma_m)


def _anchored(cfg: LocalizeRunConfig) -> bool:
    """Three or more surveyed anchors spanning the plane (the tracker's anchored test)."""
    return anchors_span_plane([c.position[:2] for c in cfg.nodes.values()
                               if c.position is not None])


def vio_yaw_offsets_rad(cfg: LocalizeRunConfig) -> dict[str, float]:
    """Node -> surveyed VIO-frame yaw (``nodes.<id>.vio_yaw_offset.yaw_rad``)."""
    return {n: c.vio_yaw_offset.yaw_rad for n, c in cfg.nodes.items()
            if c.vio_yaw_offset is not None}
