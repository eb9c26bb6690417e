"""The planning scenario of ``covis plan``: a frozen, validated pydantic model.

The YAML schema (issue 4) is::

    fov_h_rad: 1.5708
    fov_v_rad: 0.438
    ugvs: [{id, x, y, yaw, lidar_height_m, max_yaw_rate_rad_s}]
    mavs: [{id, x, y, altitude_m}]
    limits: {max_speed_m_s, max_accel_m_s2, turning_radius_m, min_altitude_m, max_altitude_m}
    obstacles: [{min: [x, y, z], max: [x, y, z]}]      # axis-aligned boxes
    neighborhoods: [{x, y, radius}]
    planner: {...}                                     # optional knobs, see PlannerOptions

Unknown keys are errors everywhere (a free-form top-level ``notes:`` may hold text). Numbers must be finite and of the
right type (no strings for numbers). ``parse_scenario`` turns pydantic's errors into
one-line ``InputError`` messages naming the item (``neighborhoods[3].radius: ...``);
``validate_scenario`` adds the geometric checks of the formulation (neighbourhoods
beyond the UGVs' convex hull, at least as many neighbourhoods as MAVs, every MAV
starting inside the FoV of some UGV, unique ids, ...).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, ValidationError, model_validator

from covis._validation import first_error, unknown_key_error
from covis.errors import InputError
from covis.rotations import wrap_angle

__all__ = [
    "BoxObstacle",
    "Limits",
    "MavStart",
    "NeighborhoodSpec",
    "PlannerOptions",
    "PlanningScenario",
    "UgvStart",
    "parse_scenario",
    "validate_scenario",
]

# unknown keys are errors (a typo must not be silently ignored)
_CONFIG = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)


class UgvStart(BaseModel):
    """A ground robot: fixed position, initial yaw, lidar height and yaw-rate limit."""

    model_config = _CONFIG
    id: str = Field(min_length=1)
    x: float
    y: float
    yaw: float = 0.0
    lidar_height_m: float = Field(default=0.4, ge=0.0)
    max_yaw_rate_rad_s: float = Field(default=0.6, gt=0.0)


class MavStart(BaseModel):
    """A MAV's start: position, altitude and optional heading (default: away from the UGV)."""

    model_config = _CONFIG
    id: str = Field(min_length=1)
    x: float
    y: float
    altitude_m: float
    yaw: float | None = None


class Limits(BaseModel):
    """Dynamic limits shared by all MAVs."""

    model_config = _CONFIG
    max_speed_m_s: float = Field(gt=0.0)
    max_accel_m_s2: float = Field(gt=0.0)
    turning_radius_m: float = Field(gt=0.0)
    min_altitude_m: float = Field(ge=0.0)
    max_altitude_m: float = Field(gt=0.0)

    @model_validator(mode="after")
    def _altitudes(self) -> Limits:
        if self.min_altitude_m >= self.max_altitude_m:
            raise ValueError(
                f"min_altitude_m ({self.min_altitude_m}) must be below max_altitude_m "
                f"({self.max_altitude_m})"
            )
        return self


class BoxObstacle(BaseModel):
    """An axis-aligned box ``{min: [x, y, z], max: [x, y, z]}`` with min < max on every axis."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True,
                              populate_by_name=True)
    min_xyz: tuple[StrictFloat, StrictFloat, StrictFloat] = Field(alias="min", strict=False)
    max_xyz: tuple[StrictFloat, StrictFloat, StrictFloat] = Field(alias="max", strict=False)

    @model_validator(mode="after")
    def _ordered(self) -> BoxObstacle:
        for axis, lo, hi in zip("xyz", self.min_xyz, self.max_xyz, strict=True):
            if not lo < hi:
                raise ValueError(f"min {axis} ({lo}) must be smaller than max {axis} ({hi})")
        return self


class NeighborhoodSpec(BaseModel):
    """A disk ``{x, y, radius}`` to survey."""

    model_config = _CONFIG
    x: float
    y: float
    radius: float = Field(gt=0.0)


class PlannerOptions(BaseModel):
    """Knobs of the planner (all optional; defaults are the documented behaviour)."""

    model_config = _CONFIG
    fov_margin_rad: float = Field(default=0.03, ge=0.0)
    """Margin kept inside each half of the horizontal FoV (and of the vertical FoV); a
    mission sets it from its predicted localization uncertainty
    (``covis.planning.margins.fov_margin_rad``)."""
    dtspn_time_limit_s: float = Field(default=5.0, gt=0.0)
    """Limit of every single-MAV DTSPN solve in CPU seconds of the planning process
    (``time.process_time``: other processes' load does not shorten it), which is also
    bounded by a round budget (one local-search round, LKH's trials). Only when those
    budgets end first (a limit of a few seconds for tens of regions) does the DTSPN tour
    depend on the scenario and the seed alone; the benchmark families use 0.2 s (all
    around) and 0.1 s (+-1 rad), which bind: their DTSPN candidates then vary with the
    CPU's speed. The baseline's DTSPN solves are capped at the larger of this and 10 s."""
    max_iterations: int = Field(default=20, ge=0)
    """Iteration limit of the assignment improvement loop."""
    clearance_m: float = Field(default=0.25, ge=0.0)
    """MAV body clearance kept from every box (box inflation for the MAV and its LoS)."""
    altitude_step_m: float = Field(default=0.05, gt=0.0)
    """Resolution of the altitude search."""
    grid_m: float = Field(default=0.1, gt=0.0)
    """Cell size of the detour grid (paths around obstacles and LoS shadows)."""
    min_separation_m: float = Field(default=1.0, ge=0.0)
    """MAV-MAV separation (3D, centre to centre) kept at every instant (0: none)."""
    free_heading: bool = False
    """A MAV without a given start ``yaw`` leaves straight toward its first configuration
    (a multirotor at rest yaws in place: no turning loop at the start), in ours and the
    baseline alike; off: it leaves along the bearing from its tracker (outward). Off by
    default: the mission's plans keep the formation the localization health targets were
    measured on (with it on, the demo's MAVs pass an anchor in a formation whose lambda_4
    estimate misses the true one by more than 10 %); the benchmark families turn it on."""


class PlanningScenario(BaseModel):
    """The whole planning problem (issue 4's YAML)."""

    model_config = _CONFIG
    fov_h_rad: float = Field(gt=0.0, lt=math.pi)
    fov_v_rad: float = Field(gt=0.0, lt=math.pi)
    ugvs: tuple[UgvStart, ...] = Field(min_length=1, strict=False)
    mavs: tuple[MavStart, ...] = Field(min_length=1, strict=False)
    limits: Limits
    obstacles: tuple[BoxObstacle, ...] = Field(default=(), strict=False)
    neighborhoods: tuple[NeighborhoodSpec, ...] = Field(min_length=1, strict=False)
    planner: PlannerOptions = PlannerOptions()
    notes: str | None = Field(default=None, strict=False)
    """Free-form text (the only key not checked)."""

    # convenience arrays -------------------------------------------------------------
    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Obstacle boxes as ``(min (m,3), max (m,3))`` arrays."""
        if not self.obstacles:
            return np.zeros((0, 3)), np.zeros((0, 3))
        lo = np.array([b.min_xyz for b in self.obstacles], dtype=np.float64)
        hi = np.array([b.max_xyz for b in self.obstacles], dtype=np.float64)
        return lo, hi

    def regions(self) -> np.ndarray:
        """Neighbourhoods as ``(n, 3)`` rows ``x, y, radius``."""
        return np.array([[n.x, n.y, n.radius] for n in self.neighborhoods], dtype=np.float64)


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "scenario"


def parse_scenario(data: object, *, source: str | None = None) -> PlanningScenario:
    """Validate plain data (e.g. from YAML) into a ``PlanningScenario``.

    Raises ``InputError`` with one line naming the first bad item, e.g.
    ``scenario.yaml: neighborhoods[3].radius: Input should be greater than 0 (got -1.0)``.
    """
    if not isinstance(data, dict):
        raise InputError(f"expected a mapping at the top level, got {type(data).__name__}",
                         source=source)
    try:
        return PlanningScenario.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        first = first_error(exc)
        unknown = unknown_key_error(first, PlanningScenario, source=source)
        if unknown is not None:
            raise unknown from None
        msg = str(first.get("msg", "invalid value"))
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if first.get("type") != "missing" and "input" in first:
            shown = repr(first["input"])
            if len(shown) <= 60:
                msg += f" (got {shown})"
        more = len(errors) - 1
        if more:
            msg += f" (and {more} more problem{'s' if more > 1 else ''})"
        raise InputError(msg, source=source, field=_loc(tuple(first["loc"]))) from None


def _point_in_hull(p: np.ndarray, pts: np.ndarray, radius: float) -> bool:
    """Whether the disk (p, radius) meets the convex hull of ``pts`` (k, 2).

    A single point: distance <= radius; two points: distance to the segment <= radius;
    more: inside the hull (scipy ConvexHull) or within radius of its boundary.
    """
    if pts.shape[0] == 1:
        return bool(np.linalg.norm(p - pts[0]) <= radius)
    if pts.shape[0] == 2 or np.linalg.matrix_rank(pts - pts[0]) < 2:
        # segment (or collinear set): distance to the farthest-apart pair's segment
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        i, j = np.unravel_index(int(np.argmax(d)), d.shape)
        return _dist_to_segment(p, pts[i], pts[j]) <= radius
    from scipy.spatial import ConvexHull

    hull = ConvexHull(pts)
    eq = hull.equations  # a.x + b <= 0 inside
    signed = eq[:, :2] @ p + eq[:, 2]
    if np.all(signed <= 0.0):
        return True
    verts = pts[hull.vertices]
    return any(
        _dist_to_segment(p, verts[k], verts[(k + 1) % len(verts)]) <= radius
        for k in range(len(verts))
    )


def _dist_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    den = float(ab @ ab)
    t = 0.0 if den == 0.0 else float(np.clip((p - a) @ ab / den, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def mav_in_fov(ugv: UgvStart, x: float, y: float, fov_h_rad: float) -> bool:
    """Whether (x, y) is within ``fov_h/2`` of the UGV's initial yaw."""
    bearing = math.atan2(y - ugv.y, x - ugv.x)
    return bool(abs(float(wrap_angle(float(bearing - ugv.yaw)))) <= fov_h_rad / 2.0)


def validate_scenario(scenario: PlanningScenario, *, source: str | None = None) -> None:
    """Geometric checks of the formulation; raises ``InputError`` naming the item.

    - ids are unique (UGVs and MAVs together);
    - at least as many neighbourhoods as MAVs;
    - no neighbourhood meets the convex hull of the UGVs (they must lie beyond it);
    - every MAV starts inside the horizontal FoV of at least one UGV at its initial yaw,
      within the altitude limits and outside every (clearance-inflated) obstacle;
    - the MAVs start at least ``planner.min_separation_m`` apart.
    """
    ids = [u.id for u in scenario.ugvs] + [m.id for m in scenario.mavs]
    seen: set[str] = set()
    for k, rid in enumerate(ids):
        if rid in seen:
            kind, idx = ("ugvs", k) if k < len(scenario.ugvs) else ("mavs", k - len(scenario.ugvs))
            raise InputError(f"duplicate robot id {rid!r}", source=source,
                             field=f"{kind}[{idx}].id")
        seen.add(rid)
    n_mav, n_nbh = len(scenario.mavs), len(scenario.neighborhoods)
    if n_nbh < n_mav:
        raise InputError(
            f"{n_nbh} neighbourhood(s) for {n_mav} MAVs: the formulation needs at least as "
            "many neighbourhoods as MAVs", source=source, field="neighborhoods")
    ugv_xy = np.array([[u.x, u.y] for u in scenario.ugvs], dtype=np.float64)
    for i, nb in enumerate(scenario.neighborhoods):
        if _point_in_hull(np.array([nb.x, nb.y]), ugv_xy, nb.radius):
            what = ("the UGV position" if len(ugv_xy) == 1 else
                    "the segment between the UGVs" if len(ugv_xy) == 2 else
                    "the convex hull of the UGVs")
            raise InputError(
                f"disk at ({nb.x:g}, {nb.y:g}) radius {nb.radius:g} meets {what}; "
                "neighbourhoods must lie beyond the UGVs", source=source,
                field=f"neighborhoods[{i}]")
    sep = scenario.planner.min_separation_m
    for j, a in enumerate(scenario.mavs):
        for b in scenario.mavs[j + 1:]:
            d = math.dist((a.x, a.y, a.altitude_m), (b.x, b.y, b.altitude_m))
            if d < sep:
                raise InputError(
                    f"MAVs {a.id!r} and {b.id!r} start {d:.3f} m apart, closer than the "
                    f"separation to keep (planner.min_separation_m = {sep:g} m)",
                    source=source, field=f"mavs[{j}]")
    lo, hi = scenario.boxes()
    c = scenario.planner.clearance_m
    lim = scenario.limits
    for j, m in enumerate(scenario.mavs):
        if not any(mav_in_fov(u, m.x, m.y, scenario.fov_h_rad) for u in scenario.ugvs):
            raise InputError(
                f"MAV {m.id!r} at ({m.x:g}, {m.y:g}) starts outside the horizontal FoV "
                f"({scenario.fov_h_rad:g} rad) of every UGV at its initial yaw",
                source=source, field=f"mavs[{j}]")
        if not lim.min_altitude_m <= m.altitude_m <= lim.max_altitude_m:
            raise InputError(
                f"MAV {m.id!r} altitude {m.altitude_m:g} m is outside the limits "
                f"[{lim.min_altitude_m:g}, {lim.max_altitude_m:g}] m",
                source=source, field=f"mavs[{j}].altitude_m")
        p = np.array([m.x, m.y, m.altitude_m])
        inside = np.all((p >= lo - c) & (p <= hi + c), axis=1)
        if np.any(inside):
            raise InputError(
                f"MAV {m.id!r} starts inside (or within {c:g} m of) obstacles[{int(np.argmax(inside))}]",
                source=source, field=f"mavs[{j}]")


def random_scenario(rng: np.random.Generator, *, n_ugvs: int, n_mavs: int, n_regions: int,
                    n_boxes: int, span_rad: float = 1.0, max_tries: int = 200) -> PlanningScenario:
    """A random valid scenario: UGVs facing +x, MAVs near their UGV inside its FoV,
    boxes in front, neighbourhoods beyond the UGVs and observable from one of them
    (some altitude in LoS inside the vertical FoV at the disk centre).

    ``span_rad`` is the half-width of the bearing sector (from a UGV's heading) in which
    neighbourhoods are drawn. Used by the benchmark and the tests.
    """
    from covis.planning.visibility import altitude_table

    fov_h, fov_v = math.pi / 2, 0.438
    limits = Limits(max_speed_m_s=1.0, max_accel_m_s2=0.5, turning_radius_m=0.5,
                    min_altitude_m=0.5, max_altitude_m=4.0)
    opts = PlannerOptions(dtspn_time_limit_s=0.1, max_iterations=10, free_heading=True)
    ugvs = [UgvStart(id="ugv1", x=0.0, y=0.0, yaw=0.0)]
    if n_ugvs >= 2:
        side = float(rng.choice([-1.0, 1.0]))
        ugvs.append(UgvStart(id="ugv2", x=float(rng.uniform(-1.0, 1.0)),
                            y=side * float(rng.uniform(7.0, 10.0)), yaw=0.0))
    owners = [k % len(ugvs) for k in range(n_mavs)]
    z_grid = np.arange(limits.min_altitude_m, limits.max_altitude_m + 1e-9, 0.05)
    for _ in range(max_tries):
        boxes = []
        for _b in range(n_boxes):
            u = ugvs[int(rng.integers(len(ugvs)))]
            cx = u.x + float(rng.uniform(3.5, 9.0))
            cy = u.y + float(rng.uniform(-5.0, 5.0))
            sx, sy = rng.uniform(0.4, 1.2, 2)
            h = float(rng.uniform(0.4, 1.6))
            boxes.append(BoxObstacle.model_validate(
                {"min": [cx - sx / 2, cy - sy / 2, 0.0], "max": [cx + sx / 2, cy + sy / 2, h]}))
        lo = np.array([b.min_xyz for b in boxes]).reshape(-1, 3)
        hi = np.array([b.max_xyz for b in boxes]).reshape(-1, 3)
        mavs: list[MavStart] = []
        for k, o in enumerate(owners):
            u = ugvs[o]
            for _m in range(100):  # at least 1.2 m apart (the separation can hold at t = 0)
                b = float(rng.uniform(-0.6, 0.6))
                d = float(rng.uniform(2.0, 3.5))
                x, y = u.x + d * math.cos(b), u.y + d * math.sin(b)
                if all(math.hypot(x - q.x, y - q.y) >= 1.2 for q in mavs):
                    break
            mavs.append(MavStart(id=f"mav{k + 1}", x=x, y=y, altitude_m=0.8))
        if any(math.hypot(a.x - q.x, a.y - q.y) < 1.2 for i, a in enumerate(mavs)
               for q in mavs[i + 1:]):
            continue
        start_ok = True
        for mv, o in zip(mavs, owners, strict=True):
            u = ugvs[o]
            ztab = altitude_table(np.array([u.x, u.y, u.lidar_height_m]), np.array([[mv.x, mv.y]]),
                                  np.array([mv.altitude_m]), lo, hi, half_fov_v_rad=fov_v / 2 - 0.05,
                                  clearance_m=0.4, los_margin_m=0.2)
            start_ok &= bool(ztab[0, 0])
        if not start_ok:
            continue
        regions: list[NeighborhoodSpec] = []
        attempts = 0
        while len(regions) < n_regions and attempts < 50 * n_regions:
            attempts += 1
            u = ugvs[int(rng.integers(len(ugvs)))]
            b = float(rng.uniform(-span_rad, span_rad))
            d = float(rng.uniform(3.5, 10.0))
            x, y = u.x + d * math.cos(b), u.y + d * math.sin(b)
            table = altitude_table(np.array([u.x, u.y, u.lidar_height_m]), np.array([[x, y]]),
                                   z_grid, lo, hi, half_fov_v_rad=fov_v / 2 - 0.05,
                                   clearance_m=0.4, los_margin_m=0.2)
            if table.sum() >= 5:
                regions.append(NeighborhoodSpec(x=x, y=y, radius=float(rng.uniform(0.3, 0.7))))
        if len(regions) < n_regions:
            continue
        scenario = PlanningScenario(fov_h_rad=fov_h, fov_v_rad=fov_v, ugvs=tuple(ugvs),
                                    mavs=tuple(mavs), limits=limits, obstacles=tuple(boxes),
                                    neighborhoods=tuple(regions), planner=opts)
        try:
            validate_scenario(scenario)
        except InputError:
            continue
        return scenario
    raise InputError("could not draw a valid random scenario")
