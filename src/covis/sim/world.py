"""The simulated world: a ground plane, axis-aligned boxes and optional room walls.

Everything is in the world frame (z up, metres). Boxes are solid; the ground is the
plane ``z = ground_z``; the optional room is four wall boxes around a rectangle, open
at the top (no ceiling), so upward lidar rays that clear the walls return nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from covis.errors import SimulationError

__all__ = ["Box", "Sphere", "World", "stacked_boxes_room"]


def _vec3(value: Any, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise SimulationError(f"{name} must be 3 finite numbers, got {value!r}")
    return arr


@dataclass(frozen=True, eq=False)
class Box:
    """A solid axis-aligned box ``min_xyz <= p <= max_xyz`` (world frame, m)."""

    min_xyz: np.ndarray
    max_xyz: np.ndarray

    def __post_init__(self) -> None:
        lo = _vec3(self.min_xyz, "box min_xyz")
        hi = _vec3(self.max_xyz, "box max_xyz")
        if not np.all(hi > lo):
            raise SimulationError(f"box max_xyz {hi.tolist()} must exceed min_xyz {lo.tolist()}")
        object.__setattr__(self, "min_xyz", lo)
        object.__setattr__(self, "max_xyz", hi)

    @classmethod
    def from_center(cls, center_xyz: Any, size_xyz: Any) -> Box:
        """Box from its centre and its full edge lengths."""
        c = _vec3(center_xyz, "box center_xyz")
        s = _vec3(size_xyz, "box size_xyz")
        return cls(c - s / 2.0, c + s / 2.0)

    @property
    def center_xyz(self) -> np.ndarray:
        return np.asarray((self.min_xyz + self.max_xyz) / 2.0)

    @property
    def size_xyz(self) -> np.ndarray:
        return np.asarray(self.max_xyz - self.min_xyz)

    def contains(self, points_xyz: np.ndarray) -> np.ndarray:
        """(n,) bool: points strictly inside the box."""
        p = np.atleast_2d(np.asarray(points_xyz, dtype=np.float64))
        return np.asarray(np.all((p > self.min_xyz) & (p < self.max_xyz), axis=1))

    def to_dict(self) -> dict[str, list[float]]:
        """The ``{min: [x,y,z], max: [x,y,z]}`` form used by the planning scenario."""
        return {"min": self.min_xyz.tolist(), "max": self.max_xyz.tolist()}


@dataclass(frozen=True, eq=False)
class Sphere:
    """A solid sphere, used for MAV bodies so that they show up in lidar clouds."""

    center_xyz: np.ndarray
    radius_m: float
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_xyz", _vec3(self.center_xyz, "sphere center_xyz"))
        if not (np.isfinite(self.radius_m) and self.radius_m > 0):
            raise SimulationError(f"sphere radius_m must be > 0, got {self.radius_m!r}")


@dataclass(frozen=True, eq=False)
class World:
    """Ground plane, obstacle boxes and an optional walled room (open top).

    ``boxes`` are the obstacles (what a planner must avoid and a reconstruction should
    find); the walls, if ``room_half_size_m`` is given, are generated as four extra
    boxes of ``wall_height_m`` around the rectangle centred at ``room_center_xy``.
    """

    boxes: tuple[Box, ...]
    ground_z: float = 0.0
    room_half_size_m: tuple[float, float] | None = None
    room_center_xy: tuple[float, float] = (0.0, 0.0)
    wall_height_m: float = 3.0
    wall_thickness_m: float = 0.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "boxes", tuple(self.boxes))
        if not np.isfinite(self.ground_z):
            raise SimulationError(f"ground_z must be finite, got {self.ground_z!r}")
        if self.room_half_size_m is not None:
            hx, hy = (float(v) for v in self.room_half_size_m)
            if not (hx > 0 and hy > 0):
                raise SimulationError(f"room_half_size_m must be positive, got {self.room_half_size_m}")
            object.__setattr__(self, "room_half_size_m", (hx, hy))
        if not (self.wall_height_m > 0 and self.wall_thickness_m > 0):
            raise SimulationError("wall_height_m and wall_thickness_m must be positive")

    @cached_property
    def walls(self) -> tuple[Box, ...]:
        """The four wall boxes (empty without a room); their inner faces bound the room."""
        if self.room_half_size_m is None:
            return ()
        hx, hy = self.room_half_size_m
        cx, cy = self.room_center_xy
        t, z0, z1 = self.wall_thickness_m, self.ground_z, self.ground_z + self.wall_height_m
        return (
            Box(np.array([cx - hx - t, cy - hy - t, z0]), np.array([cx - hx, cy + hy + t, z1])),
            Box(np.array([cx + hx, cy - hy - t, z0]), np.array([cx + hx + t, cy + hy + t, z1])),
            Box(np.array([cx - hx, cy - hy - t, z0]), np.array([cx + hx, cy - hy, z1])),
            Box(np.array([cx - hx, cy + hy, z0]), np.array([cx + hx, cy + hy + t, z1])),
        )

    @cached_property
    def solid_boxes(self) -> tuple[Box, ...]:
        """Obstacles followed by walls: everything a ray or a line of sight can hit."""
        return self.boxes + self.walls

    @cached_property
    def box_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(B,3) minima and maxima of :attr:`solid_boxes` (for the vectorized slab test)."""
        if not self.solid_boxes:
            empty = np.zeros((0, 3))
            return empty, empty.copy()
        lo = np.stack([b.min_xyz for b in self.solid_boxes])
        hi = np.stack([b.max_xyz for b in self.solid_boxes])
        lo.setflags(write=False)
        hi.setflags(write=False)
        return lo, hi

    def inside_room(self, points_xyz: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """(n,) bool: xy inside the room (always True without walls)."""
        p = np.atleast_2d(np.asarray(points_xyz, dtype=np.float64))
        if self.room_half_size_m is None:
            return np.ones(len(p), dtype=bool)
        h = np.asarray(self.room_half_size_m) - margin_m
        d = np.abs(p[:, :2] - np.asarray(self.room_center_xy))
        return np.asarray(np.all(d < h, axis=1))

    def in_free_space(self, points_xyz: np.ndarray, clearance_m: float = 0.0) -> np.ndarray:
        """(n,) bool: above the ground and at least ``clearance_m`` away from every solid box."""
        p = np.atleast_2d(np.asarray(points_xyz, dtype=np.float64))
        ok = p[:, 2] >= self.ground_z
        lo, hi = self.box_bounds
        if len(lo):
            if clearance_m > 0:
                gap = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - hi[None]), 0.0)
                ok &= np.all(np.linalg.norm(gap, axis=2) > clearance_m, axis=1)
            else:
                inside = np.all((p[:, None] > lo[None]) & (p[:, None] < hi[None]), axis=2)
                ok &= ~np.any(inside, axis=1)
        return np.asarray(ok, dtype=bool)

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(n,) top surface height (ground or highest obstacle box covering xy)."""
        q = np.atleast_2d(np.asarray(xy, dtype=np.float64))[:, :2]
        h = np.full(len(q), self.ground_z)
        for b in self.boxes:
            inside = np.all((q >= b.min_xyz[:2]) & (q <= b.max_xyz[:2]), axis=1)
            h = np.where(inside, np.maximum(h, b.max_xyz[2]), h)
        return h


def stacked_boxes_room(
    rng: np.random.Generator,
    *,
    center_xy: tuple[float, float] = (5.5, 0.0),
    room_half_size_m: tuple[float, float] | None = (8.0, 6.0),
    room_center_xy: tuple[float, float] = (4.5, 0.0),
    jitter_m: float = 0.15,
) -> World:
    """The design's experiment scene: two stacked boxes in the middle of a room.

    A large base box with a smaller one on top, plus two lower side boxes, all jittered
    by up to ``jitter_m`` (position) from ``rng``, so that every seed gives a slightly
    different scene with lidar shadows behind the stack.
    """
    cx, cy = center_xy

    def jit(n: int) -> np.ndarray:
        return rng.uniform(-jitter_m, jitter_m, size=n)

    base_size = np.array([1.2, 1.2, 0.8]) + np.r_[jit(2), 0.0]
    base_c = np.array([cx, cy, 0.0]) + np.r_[jit(2), 0.0]
    base = Box.from_center(base_c + np.array([0, 0, base_size[2] / 2]), base_size)
    top_size = np.array([0.8, 0.8, 0.6]) + np.r_[jit(2) / 2, 0.0]
    top_c = base_c + np.r_[jit(2) / 2, 0.0]
    top = Box.from_center(top_c + np.array([0, 0, base_size[2] + top_size[2] / 2]), top_size)
    side_a_c = np.array([cx + 1.5, cy + 2.6, 0.0]) + np.r_[jit(2), 0.0]
    side_a = Box.from_center(side_a_c + np.array([0, 0, 0.35]), [0.8, 1.0, 0.7])
    side_b_c = np.array([cx + 2.0, cy - 2.4, 0.0]) + np.r_[jit(2), 0.0]
    side_b = Box.from_center(side_b_c + np.array([0, 0, 0.5]), [1.0, 0.8, 1.0])
    return World(
        boxes=(base, top, side_a, side_b),
        room_half_size_m=room_half_size_m,
        room_center_xy=room_center_xy,
    )
