"""Simulated scenarios: world, robots, static UWB nodes and every sensor's noise model.

All noise defaults live in the sensor models and are overridable per scenario (YAML or
keyword arguments):

===================  ==========================================================
UWB                  sigma 0.10 m, NLOS bias U(0.3, 1.0) m when the pair's line of
                     sight is blocked by a box, outliers U(1, 3) m with prob. 0.2%
                     (LoS) / 2% (NLOS), 5% packet loss, 10 Hz, 40 m max range
Lidar (Livox)        81.7 x 25.1 deg, range noise 2 cm, 0.5..90 m, 24k points / 0.1 s
Depth (D435)         87 x 58 deg, 424x240, sigma = 0.002 z^2 m, 0.2..10 m
VIO                  1% of distance travelled, 0.5 deg/min yaw drift
Range finder         sigma 2 cm, 2% dropouts, 12 m max
===================  ==========================================================
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from covis._validation import first_error, unknown_key_error
from covis.errors import InputError
from covis.io.config_file import read_yaml_mapping
from covis.sim.camera import DepthCameraD435
from covis.sim.lidar import LivoxHorizon
from covis.sim.rangefinder import RangeFinder
from covis.sim.robots import Ugv
from covis.sim.uwb import UwbModel
from covis.sim.vio import VioModel
from covis.sim.world import Box, World

__all__ = [
    "UGV_RADIUS_M",
    "BoxSpec",
    "SimMav",
    "SimScenario",
    "SimUgv",
    "StaticNodeSpec",
    "allround_scenario",
    "default_scenario",
    "large_scenario",
    "load_scenario",
    "scenario_by_name",
    "validate_layout",
]

_FROZEN = ConfigDict(frozen=True, extra="forbid")


class BoxSpec(BaseModel):
    """An axis-aligned obstacle ``{min: [x,y,z], max: [x,y,z]}`` (world frame, m)."""

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    min_xyz: tuple[float, float, float] = Field(alias="min")
    max_xyz: tuple[float, float, float] = Field(alias="max")

    @model_validator(mode="after")
    def _ordered(self) -> BoxSpec:
        if not all(h > lo for lo, h in zip(self.min_xyz, self.max_xyz, strict=True)):
            raise ValueError(f"box max {self.max_xyz} must exceed min {self.min_xyz}")
        return self

    def box(self) -> Box:
        return Box(np.array(self.min_xyz), np.array(self.max_xyz))


class SimUgv(BaseModel):
    """A simulated UGV's true start pose and parameters (ground truth: simulator only)."""

    model_config = _FROZEN

    id: str
    x: float = 0.0
    y: float = 0.0
    yaw_rad: float = 0.0
    lidar_height_m: float = Field(default=0.4, gt=0)
    uwb_height_m: float = Field(default=0.0, ge=0)
    max_yaw_rate_rad_s: float = Field(default=0.8, gt=0)
    max_speed_mps: float = Field(default=0.5, gt=0)
    antenna_m: tuple[float, float, float] = Field(
        default=(0.0, 0.0, 0.0),
        description="UWB antenna in the body frame (x forward, y left, z up), added to "
                    "uwb_height_m")

    def ugv(self) -> Ugv:
        return Ugv(self.id, self.x, self.y, self.yaw_rad, self.lidar_height_m,
                   self.uwb_height_m, self.max_yaw_rate_rad_s, self.antenna_m,
                   self.max_speed_mps)


class SimMav(BaseModel):
    """A simulated MAV's true start (on the ground) and flight parameters (simulator only)."""

    model_config = _FROZEN

    id: str
    x: float = 0.0
    y: float = 0.0
    z: float = Field(default=0.0, ge=0)
    yaw_rad: float = 0.0
    hover_height_m: float = Field(default=1.0, gt=0, description="take-off height")
    body_radius_m: float = Field(default=0.2, gt=0)
    camera_pitch_down_deg: float = 36.0
    max_speed_mps: float = Field(default=1.0, gt=0)
    max_accel_mps2: float = Field(default=1.0, gt=0)
    max_yaw_rate_rad_s: float = Field(default=1.5, gt=0)
    antenna_m: tuple[float, float, float] = Field(
        default=(0.0, 0.0, 0.0), description="UWB antenna in the body frame (m)")
    start_in_view_of: str | None = Field(
        default=None, description="the launch layout as the operator gives it: the UGV "
                                  "whose lidar sees this MAV after take-off")

    @property
    def start_xyz(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])


class StaticNodeSpec(BaseModel):
    """A static UWB node (a graph vertex with a fixed position)."""

    model_config = _FROZEN

    id: str
    x: float
    y: float
    z: float = 0.0

    @property
    def position_xyz(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])


class SimScenario(BaseModel):
    """A complete simulated run: world, robots, static nodes and sensor models."""

    model_config = _FROZEN

    name: str = "custom"
    seed: int = 0
    boxes: tuple[BoxSpec, ...] = ()
    ground_z: float = 0.0
    room_half_size_m: tuple[float, float] | None = None
    room_center_xy: tuple[float, float] = (0.0, 0.0)
    wall_height_m: float = Field(default=3.0, gt=0)
    ugvs: tuple[SimUgv, ...] = Field(min_length=1)
    mavs: tuple[SimMav, ...] = ()
    static_nodes: tuple[StaticNodeSpec, ...] = ()
    uwb: UwbModel = UwbModel()
    lidar: LivoxHorizon = LivoxHorizon()
    camera: DepthCameraD435 = DepthCameraD435()
    vio: VioModel = VioModel()
    rangefinder: RangeFinder = RangeFinder()
    duration_s: float = Field(default=120.0, gt=0, description="mission time budget")
    launch_heading_sigma_deg: float | None = Field(
        default=5.0, ge=0,
        description="error (1 sigma) of the surveyed launch headings the team is given as "
                    "a prior; the simulator draws the error (None: no survey)")
    notes: str | None = Field(default=None, description="free-form text (ignored)")

    @model_validator(mode="after")
    def _unique_ids(self) -> SimScenario:
        ids = self.node_ids
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"duplicate node ids: {dup}")
        ugv_ids = {u.id for u in self.ugvs}
        for m in self.mavs:
            if m.start_in_view_of is not None and m.start_in_view_of not in ugv_ids:
                raise ValueError(f"MAV {m.id}: start_in_view_of {m.start_in_view_of!r} is "
                                 "not a UGV")
        return self

    @property
    def node_ids(self) -> list[str]:
        """UGVs, then MAVs, then static nodes: every UWB graph vertex."""
        return ([u.id for u in self.ugvs] + [m.id for m in self.mavs]
                + [s.id for s in self.static_nodes])

    def world(self) -> World:
        return World(
            boxes=tuple(b.box() for b in self.boxes),
            ground_z=self.ground_z,
            room_half_size_m=self.room_half_size_m,
            room_center_xy=self.room_center_xy,
            wall_height_m=self.wall_height_m,
        )

    def initial_positions_xyz(self) -> dict[str, np.ndarray]:
        """True UWB antenna positions at the start (UGVs, MAVs on the ground, static nodes)."""
        out: dict[str, np.ndarray] = {}
        for u in self.ugvs:
            out[u.id] = u.ugv().position_xyz
        for m in self.mavs:
            c, s = np.cos(m.yaw_rad), np.sin(m.yaw_rad)
            ax, ay, az = m.antenna_m
            out[m.id] = m.start_xyz + np.array([c * ax - s * ay, s * ax + c * ay, az])
        for s in self.static_nodes:
            out[s.id] = s.position_xyz
        return out

    def planning_obstacles(self) -> list[dict[str, list[float]]]:
        """Obstacle boxes in the planning scenario's ``{min, max}`` form (walls excluded)."""
        return [{"min": list(b.min_xyz), "max": list(b.max_xyz)} for b in self.boxes]


UGV_RADIUS_M = 0.3
"""The UGV footprint radius (m) the start-layout check keeps free of other robots and boxes."""


def validate_layout(scenario: SimScenario, *, clearance_m: float = 0.25,
                    source: str | None = None, prefix: str = "") -> None:
    """Start-layout checks a run cannot recover from; ``InputError`` naming the robot.

    - no MAV starts inside (or within ``clearance_m`` of) an obstacle box, no UGV's
      footprint (``UGV_RADIUS_M``) meets one;
    - no two robots overlap (MAV ``body_radius_m``, UGV ``UGV_RADIUS_M``);
    - every robot and static node starts inside the room (when the world has one).

    ``prefix`` is put before the field (``scenario.`` for a demo config).
    """
    robots: list[tuple[str, str, np.ndarray, float]] = []   # field, id, xyz, radius
    for i, u in enumerate(scenario.ugvs):
        robots.append((f"ugvs[{i}]", u.id, np.array([u.x, u.y, scenario.ground_z]), UGV_RADIUS_M))
    for j, m in enumerate(scenario.mavs):
        robots.append((f"mavs[{j}]", m.id, m.start_xyz, m.body_radius_m))
    kind = {"ugvs": "UGV", "mavs": "MAV"}
    box_lo = np.array([b.min_xyz for b in scenario.boxes], dtype=float).reshape(-1, 3)
    box_hi = np.array([b.max_xyz for b in scenario.boxes], dtype=float).reshape(-1, 3)
    for field, rid, p, radius in robots:
        what = kind[field.split("[")[0]]
        margin = clearance_m if what == "MAV" else radius
        inside = np.all((p >= box_lo - margin) & (p <= box_hi + margin), axis=1)
        if np.any(inside):
            raise InputError(f"{what} {rid!r} starts inside (or within {margin:g} m of) "
                             f"obstacles[{int(np.argmax(inside))}]", source=source,
                             field=prefix + field)
    for a, (_, ida, pa, ra) in enumerate(robots):
        for fb, idb, pb, rb in robots[a + 1:]:
            d = float(np.linalg.norm(pa[:2] - pb[:2]))
            if d < ra + rb:
                raise InputError(f"{ida!r} and {idb!r} start {d:.2f} m apart, inside each "
                                 f"other (radii {ra:g} + {rb:g} m)", source=source,
                                 field=prefix + fb)
    if scenario.room_half_size_m is not None:
        c = np.array(scenario.room_center_xy)
        half = np.array(scenario.room_half_size_m)
        nodes = robots + [(f"static_nodes[{i}]", s.id, s.position_xyz, 0.0)
                          for i, s in enumerate(scenario.static_nodes)]
        for field, rid, p, radius in nodes:
            if np.any(np.abs(p[:2] - c) > half - radius):
                raise InputError(
                    f"{rid!r} at ({p[0]:g}, {p[1]:g}) starts outside the room "
                    f"(centre ({c[0]:g}, {c[1]:g}), half size ({half[0]:g}, {half[1]:g}) m)",
                    source=source, field=prefix + field)


def default_scenario(seed: int = 0, **overrides: Any) -> SimScenario:
    """The design's experiment, laid out to show the planning claim: 1 UGV, 2 MAVs in its
    FoV, 2 ground UWB nodes, a low box stack ahead and low boxes to both sides.

    The UGV is at the origin facing +x with its lidar 0.4 m up. The stack (0.4 m base,
    0.2 m top, jittered by the seed) stands 5.5 m ahead; two low boxes (0.5-0.6 m) stand
    4.6 m to the left and right. Every stack reaches above the lidar, so it casts a
    shadow to the wall of the 15 x 15 m room, and the shadows spread over about 180
    degrees of bearing (the lidar's FoV is 81.7): an unconstrained plan sends the MAVs to
    different sides, out of the FoV; ours turns the UGV and keeps both in it. The boxes
    are low enough that every shadow can be observed from within line of sight and the
    vertical FoV (no neighbourhood skipped).
    """
    rng = np.random.default_rng(seed)

    def jit(n: int, m: float = 0.15) -> np.ndarray:
        return rng.uniform(-m, m, size=n)

    base_c = np.array([5.5, 0.0]) + jit(2)
    base_half = (np.array([1.2, 1.2]) + jit(2)) / 2
    top_c = base_c + jit(2) / 2
    top_half = (np.array([0.8, 0.8]) + jit(2) / 2) / 2
    boxes = [BoxSpec(min=(*(base_c - base_half), 0.0), max=(*(base_c + base_half), 0.4)),
             BoxSpec(min=(*(top_c - top_half), 0.4), max=(*(top_c + top_half), 0.6))]
    for cx, cy, sx, sy in ((-0.5, 4.6, 1.4, 0.9), (0.0, -4.6, 1.4, 0.9)):
        c = np.array([cx, cy]) + jit(2)
        half = np.array([sx, sy]) / 2
        boxes.append(BoxSpec(min=(*(c - half), 0.0),
                             max=(*(c + half), float(rng.uniform(0.5, 0.6)))))
    fields: dict[str, Any] = dict(
        name="default",
        seed=seed,
        boxes=tuple(boxes),
        room_half_size_m=(7.5, 7.5),
        room_center_xy=(1.0, 0.0),
        wall_height_m=3.0,
        ugvs=(SimUgv(id="ugv0", x=0.0, y=0.0, yaw_rad=0.0),),
        mavs=(
            SimMav(id="mav0", x=3.5, y=1.2, yaw_rad=0.0, start_in_view_of="ugv0"),
            SimMav(id="mav1", x=3.5, y=-1.2, yaw_rad=0.0, start_in_view_of="ugv0"),
        ),
        static_nodes=(
            StaticNodeSpec(id="uwb0", x=1.0, y=3.5),
            StaticNodeSpec(id="uwb1", x=1.5, y=-3.5),
        ),
        duration_s=150.0,
    )
    fields.update(overrides)
    return SimScenario(**fields)


def _random_stacks(rng: np.random.Generator, n: int, x_range: tuple[float, float],
                   y_range: tuple[float, float], keep_clear_xy: np.ndarray,
                   clearance_m: float) -> list[Box]:
    """``n`` non-overlapping box stacks (1 or 2 levels) by rejection sampling."""
    boxes: list[Box] = []
    footprints: list[tuple[np.ndarray, np.ndarray]] = []
    tries = 0
    while len(footprints) < n and tries < 2000:
        tries += 1
        c = np.array([rng.uniform(*x_range), rng.uniform(*y_range)])
        size = rng.uniform(0.8, 1.6, size=2)
        lo, hi = c - size / 2, c + size / 2
        if np.any(np.linalg.norm(keep_clear_xy - c, axis=1) < clearance_m + size.max()):
            continue
        if any(np.all(lo < h + 1.5) and np.all(hi > lo2 - 1.5) for lo2, h in footprints):
            continue
        footprints.append((lo, hi))
        h0 = rng.uniform(0.6, 1.2)
        boxes.append(Box(np.array([lo[0], lo[1], 0.0]), np.array([hi[0], hi[1], h0])))
        if rng.random() < 0.5:
            shrink = size * rng.uniform(0.25, 0.4)
            top_lo = np.array([lo[0] + shrink[0], lo[1] + shrink[1], h0])
            top_hi = np.array([hi[0] - shrink[0], hi[1] - shrink[1], h0 + rng.uniform(0.4, 0.8)])
            boxes.append(Box(top_lo, top_hi))
    return boxes


def large_scenario(seed: int = 0, **overrides: Any) -> SimScenario:
    """Scaling scenario: 3 UGVs, 12 MAVs (4 in front of each UGV), 4 ground nodes, 32 x 24 m room."""
    rng = np.random.default_rng(seed)
    ugvs = (
        SimUgv(id="ugv0", x=0.0, y=0.0, yaw_rad=0.0),
        SimUgv(id="ugv1", x=1.0, y=7.0, yaw_rad=-0.3),
        SimUgv(id="ugv2", x=1.0, y=-7.0, yaw_rad=0.3),
    )
    mavs: list[SimMav] = []
    for u in ugvs:
        c, s = np.cos(u.yaw_rad), np.sin(u.yaw_rad)
        for k, lateral in enumerate((-1.8, -0.6, 0.6, 1.8)):
            fwd = 3.5 + 0.3 * (k % 2)
            mavs.append(SimMav(id=f"mav{len(mavs)}", x=u.x + c * fwd - s * lateral,
                                y=u.y + s * fwd + c * lateral, yaw_rad=u.yaw_rad,
                                start_in_view_of=u.id))
    static = (
        StaticNodeSpec(id="uwb0", x=-1.5, y=3.5),
        StaticNodeSpec(id="uwb1", x=-1.5, y=-3.5),
        StaticNodeSpec(id="uwb2", x=2.5, y=11.0),
        StaticNodeSpec(id="uwb3", x=2.5, y=-11.0),
    )
    keep = np.array([[u.x, u.y] for u in ugvs] + [[m.x, m.y] for m in mavs]
                    + [[s.x, s.y] for s in static])
    boxes = _random_stacks(rng, 9, (8.0, 26.0), (-10.0, 10.0), keep, 1.0)
    fields: dict[str, Any] = dict(
        name="large",
        seed=seed,
        boxes=tuple(BoxSpec(min=tuple(b.min_xyz), max=tuple(b.max_xyz)) for b in boxes),
        room_half_size_m=(16.0, 12.0),
        room_center_xy=(13.0, 0.0),
        ugvs=ugvs,
        mavs=tuple(mavs),
        static_nodes=static,
        duration_s=300.0,
    )
    fields.update(overrides)
    return SimScenario(**fields)


def allround_scenario(seed: int = 0, **overrides: Any) -> SimScenario:
    """The paper's planning claim: blind spots all around one UGV, three MAVs.

    Four low box stacks (0.7-1.0 m, jittered by the seed) stand 4.5-5.5 m from the UGV
    ahead, to its left, to its right and behind-left, so the neighbourhoods behind them
    spread over far more bearing than the lidar's 81.7 degrees; three MAVs start in front
    of the UGV. An unconstrained plan sends the MAVs in different directions (out of the
    FoV); ours turns the UGV and keeps the MAVs together in its FoV.
    """
    rng = np.random.default_rng(seed)
    boxes = []
    for cx, cy, sx, sy in ((5.5, 0.0, 1.2, 1.6), (0.5, 5.0, 1.6, 1.0),
                           (0.5, -5.0, 1.6, 1.0), (-4.0, 3.0, 1.2, 1.2)):
        c = np.array([cx, cy]) + rng.uniform(-0.15, 0.15, size=2)
        h = float(rng.uniform(0.7, 1.0))
        half = np.array([sx, sy]) / 2
        boxes.append(BoxSpec(min=(*(c - half), 0.0), max=(*(c + half), h)))
    fields: dict[str, Any] = dict(
        name="allround",
        seed=seed,
        boxes=tuple(boxes),
        room_half_size_m=(9.0, 8.0),
        room_center_xy=(0.5, 0.0),
        wall_height_m=3.0,
        ugvs=(SimUgv(id="ugv0", x=0.0, y=0.0, yaw_rad=0.0),),
        mavs=(
            SimMav(id="mav0", x=3.5, y=1.4, yaw_rad=0.0, start_in_view_of="ugv0"),
            SimMav(id="mav1", x=3.5, y=-1.4, yaw_rad=0.0, start_in_view_of="ugv0"),
            SimMav(id="mav2", x=4.3, y=0.0, yaw_rad=0.0, start_in_view_of="ugv0"),
        ),
        static_nodes=(
            StaticNodeSpec(id="uwb0", x=-1.5, y=3.0),
            StaticNodeSpec(id="uwb1", x=-1.5, y=-3.0),
        ),
        duration_s=240.0,
    )
    fields.update(overrides)
    return SimScenario(**fields)


_BUILDERS = {"default": default_scenario, "large": large_scenario,
             "allround": allround_scenario}


def scenario_by_name(name: str, seed: int = 0) -> SimScenario:
    """``default``, ``large`` or ``allround``; InputError naming the choices otherwise."""
    try:
        return _BUILDERS[name](seed)
    except KeyError:
        raise InputError(f"unknown scenario {name!r}; choose one of {sorted(_BUILDERS)}",
                         field="scenario") from None


def load_scenario(path: Path) -> SimScenario:
    """A scenario from YAML: either a full SimScenario, or ``base: default|large`` plus
    overrides of top-level fields (e.g. ``uwb: {sigma_m: 0.2}``)."""
    data = read_yaml_mapping(Path(path))   # a key given twice is an error too
    try:
        base = data.pop("base", None)
        if base is None:
            return SimScenario.model_validate(data)
        seed = data.pop("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError(f"must be a non-negative integer (value {seed!r})",
                             source=str(path), field="seed")
        if not isinstance(base, str) or base not in _BUILDERS:
            raise InputError(f"unknown scenario {base!r}; choose one of {sorted(_BUILDERS)}",
                             source=str(path), field="base")
        start = scenario_by_name(base, seed).model_dump(by_alias=True)
        for key, value in data.items():
            if isinstance(value, dict) and isinstance(start.get(key), dict):
                start[key] = {**start[key], **value}
            else:
                start[key] = value
        return SimScenario.model_validate(start)
    except ValidationError as exc:
        err = first_error(exc)
        unknown = unknown_key_error(err, SimScenario, source=str(path))
        if unknown is not None:
            raise unknown from None
        loc = ".".join(str(p) for p in err["loc"])
        raise InputError(f"{err['msg']} (value {err.get('input')!r})", source=str(path),
                         field=loc or None) from None
