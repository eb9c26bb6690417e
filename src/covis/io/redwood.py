"""Redwood / Open3D-style RGB-D folders: 16-bit depth PNGs, pinhole JSON, trajectory log.

Layout: ``depth/*.png`` (uint16, millimetres, 0 = no return), ``camera_primesense.json``
(``width``, ``height``, ``intrinsic_matrix`` = 3x3 in column-major order) and
``trajectory.log`` (per frame a line ``id id next`` then 4 rows of a row-major 4x4
camera-to-world pose, metres). The camera frame is OpenCV's (x right, y down, z forward).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from covis.errors import InputError

__all__ = [
    "PinholeIntrinsics",
    "RedwoodSequence",
    "TrajectoryEntry",
    "read_depth_png",
    "read_pinhole_json",
    "read_redwood",
    "read_trajectory_log",
]


@dataclass(frozen=True)
class PinholeIntrinsics:
    """Pinhole camera model (pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class TrajectoryEntry:
    """One pose of a trajectory log: the header ids and ``T_world_cam`` (4x4)."""

    ids: tuple[int, ...]
    T_world_cam: np.ndarray = field(repr=False)


@dataclass(frozen=True, eq=False)
class RedwoodSequence:
    """Depth frames (metres) with their camera-to-world poses and the intrinsics."""

    intrinsics: PinholeIntrinsics
    frame_names: tuple[str, ...]
    depth_m: tuple[np.ndarray, ...] = field(repr=False)
    T_world_cam: tuple[np.ndarray, ...] = field(repr=False)


def read_pinhole_json(path: Path | str) -> PinholeIntrinsics:
    """Intrinsics from an Open3D ``PinholeCameraIntrinsic`` JSON (column-major matrix)."""
    path = Path(path)
    source = str(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror}", source=source) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON at line {exc.lineno}", source=source) from None
    if not isinstance(doc, dict):
        raise InputError("expected a JSON object", source=source)
    for key in ("width", "height", "intrinsic_matrix"):
        if key not in doc:
            raise InputError("missing key", source=source, field=key)
    m = doc["intrinsic_matrix"]
    if not (isinstance(m, list) and len(m) == 9 and all(isinstance(v, int | float) for v in m)):
        raise InputError("must be a list of 9 numbers", source=source, field="intrinsic_matrix")
    K = np.asarray(m, dtype=np.float64).reshape(3, 3).T   # column-major -> row-major
    w, h = doc["width"], doc["height"]
    if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
        raise InputError(f"width/height must be positive integers, got {w}, {h}", source=source,
                         field="width")
    if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1])
            and K[1, 0] == 0 and K[0, 1] == 0):
        raise InputError(f"not a pinhole matrix: {K.tolist()}", source=source,
                         field="intrinsic_matrix")
    return PinholeIntrinsics(w, h, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))


def read_trajectory_log(path: Path | str) -> list[TrajectoryEntry]:
    """Poses of a ``.log`` trajectory (5 lines per pose); checks each rotation is proper."""
    path = Path(path)
    source = str(path)
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror}", source=source) from None
    if not lines or len(lines) % 5:
        raise InputError(f"{len(lines)} non-empty lines, expected a multiple of 5", source=source)
    out: list[TrajectoryEntry] = []
    for k in range(0, len(lines), 5):
        try:
            ids = tuple(int(v) for v in lines[k].split())
            T = np.array([[float(v) for v in lines[k + r].split()] for r in range(1, 5)])
        except ValueError:
            raise InputError("non-numeric value", source=source, field=f"line {k + 1}") from None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError("expected 4 rows of 4 numbers", source=source, field=f"line {k + 2}")
        R = T[:3, :3]
        if (not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(R.T @ R, np.eye(3), atol=1e-4)
                or np.linalg.det(R) < 0):
            raise InputError("pose is not a rigid transform", source=source,
                             field=f"line {k + 2}")
        out.append(TrajectoryEntry(ids=ids, T_world_cam=T))
    return out


def read_depth_png(path: Path | str, *, depth_scale: float = 1000.0) -> np.ndarray:
    """A 16-bit depth PNG as metres (float64, 0 = no return): ``value / depth_scale``."""
    from PIL import Image  # imported here: only depth-image users need Pillow

    path = Path(path)
    source = str(path)
    try:
        with Image.open(path) as img:
            mode = img.mode
            arr = np.asarray(img)
    except OSError as exc:
        raise InputError(f"cannot read image: {exc}", source=source) from None
    if arr.ndim != 2 or mode not in ("I;16", "I;16B", "I;16L", "I"):
        raise InputError(f"expected a single-channel 16-bit depth image, got mode {mode}",
                         source=source, field="mode")
    if not depth_scale > 0:
        raise InputError(f"depth_scale must be positive, got {depth_scale}", field="depth_scale")
    return np.asarray(arr, dtype=np.float64) / depth_scale


def read_redwood(folder: Path | str, *, depth_scale: float = 1000.0,
                 intrinsics_name: str = "camera_primesense.json",
                 trajectory_name: str = "trajectory.log") -> RedwoodSequence:
    """Read every ``depth/*.png`` (sorted) with the i-th pose of the trajectory log."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder", source=str(folder))
    intr = read_pinhole_json(folder / intrinsics_name)
    poses = read_trajectory_log(folder / trajectory_name)
    frames = sorted((folder / "depth").glob("*.png"))
    if not frames:
        raise InputError("no depth/*.png frames", source=str(folder), field="depth")
    if len(frames) != len(poses):
        raise InputError(f"{len(frames)} depth frames but {len(poses)} poses",
                         source=str(folder / trajectory_name))
    depths = []
    for f in frames:
        d = read_depth_png(f, depth_scale=depth_scale)
        if d.shape != (intr.height, intr.width):
            raise InputError(f"image is {d.shape[1]}x{d.shape[0]}, intrinsics say "
                             f"{intr.width}x{intr.height}", source=str(f), field="size")
        depths.append(d)
    return RedwoodSequence(intrinsics=intr, frame_names=tuple(f.stem for f in frames),
                           depth_m=tuple(depths), T_world_cam=tuple(p.T_world_cam for p in poses))
