"""Point-cloud geometry: rigid transforms, depth back-projection, voxel downsampling.

Frames: ``T_a_b`` is a 4x4 homogeneous matrix mapping points expressed in frame ``b``
into frame ``a`` (``p_a = T_a_b @ p_b``). Camera frames follow OpenCV: x right, y down,
z forward; pixel ``(u, v)`` = (column, row) with integer coordinates at pixel centres.
"""

from __future__ import annotations

import numpy as np

from covis.errors import ReconstructionError

__all__ = [
    "as_points",
    "as_transform",
    "backproject_depth",
    "invert_transform",
    "make_transform",
    "rotation_angle_rad",
    "transform_error",
    "transform_points",
    "voxel_downsample",
    "voxel_keys",
]


def as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """Validate an ``(n, 3)`` array of finite coordinates and return it as float64."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ReconstructionError(f"{name} must have shape (n, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ReconstructionError(f"{name} contains non-finite coordinates")
    return arr


def as_transform(T: np.ndarray, name: str = "T") -> np.ndarray:
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise ReconstructionError(f"{name} must be a finite 4x4 matrix, got shape {arr.shape}")
    return arr


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous 4x4 matrix from a 3x3 rotation and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, using R^T instead of a general inverse."""
    T = as_transform(T)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply ``T`` (4x4) to ``points`` (n, 3): ``R p + t`` for every row."""
    T = as_transform(T)
    pts = as_points(points)
    return np.asarray(pts @ T[:3, :3].T + T[:3, 3], dtype=np.float64)


def rotation_angle_rad(R: np.ndarray) -> float:
    """Angle of a rotation matrix (geodesic distance to the identity), in radians."""
    R = np.asarray(R, dtype=np.float64)
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(rotation error rad, translation error m) of ``T_est`` against ``T_true``."""
    T_est = as_transform(T_est, "T_est")
    T_true = as_transform(T_true, "T_true")
    dR = T_est[:3, :3].T @ T_true[:3, :3]
    return rotation_angle_rad(dR), float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))


def backproject_depth(
    depth_m: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    *,
    max_depth_m: float | None = None,
    min_depth_m: float = 0.0,
    stride: int = 1,
) -> np.ndarray:
    """Back-project a depth image (H, W) in metres to camera-frame points (n, 3).

    ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``, ``z = depth``. Pixels with depth
    ``<= min_depth_m`` (0 = no return), non-finite, or above ``max_depth_m`` are dropped.
    ``stride`` keeps every stride-th row and column. Points come out row-major.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise ReconstructionError(f"depth image must be 2D (H, W), got shape {depth.shape}")
    if not (fx > 0 and fy > 0 and np.isfinite(cx) and np.isfinite(cy)):
        raise ReconstructionError(f"bad intrinsics fx={fx} fy={fy} cx={cx} cy={cy}")
    if stride < 1:
        raise ReconstructionError(f"stride must be >= 1, got {stride}")
    v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[::stride, ::stride]
    keep = np.isfinite(z) & (z > min_depth_m)
    if max_depth_m is not None:
        keep &= z <= max_depth_m
    z = z[keep]
    x = (u[keep] - cx) * z / fx
    y = (v[keep] - cy) * z / fy
    return np.column_stack((x, y, z))


def voxel_keys(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Integer voxel index (n, 3) int64 of each point: ``floor(p / voxel_m)``."""
    if not voxel_m > 0:
        raise ReconstructionError(f"voxel size must be positive, got {voxel_m}")
    return np.floor(as_points(points) / voxel_m).astype(np.int64)


def _packed_keys(keys: np.ndarray) -> tuple[np.ndarray, int]:
    """One int64 per voxel index row (a bijection on the occupied index range, increasing
    with the lexicographic order of the rows) and the size of that range."""
    lo = keys.min(axis=0)
    span = keys.max(axis=0) - lo + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= 2.0**62:
        raise ReconstructionError("voxel grid too large for the cloud extent; use a larger voxel")
    k = keys - lo
    packed = np.asarray((k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2], dtype=np.int64)
    return packed, int(span[0]) * int(span[1]) * int(span[2])


# Dense voxel table (one bin per cell of the bounding grid) while the grid has at most
# this many cells per point plus a constant; sort-based (np.unique) beyond.
_DENSE_CELLS_PER_POINT = 4
_DENSE_CELLS_MIN = 1 << 16


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point per occupied voxel: the centroid of the points that fall in it.

    Voxels are ``floor(p / voxel_m)`` cells; output rows are sorted by voxel index.
    Per-voxel sums are accumulated in input order: by a compiled kernel (numba) on a
    dense table of the bounding grid when it is small enough (no sort), else on
    ``np.unique`` labels with ``np.bincount``; both give the same bits.
    """
    pts = as_points(points)
    if pts.shape[0] == 0:
        return pts.copy()
    if not voxel_m > 0:
        raise ReconstructionError(f"voxel size must be positive, got {voxel_m}")
    from covis.reconstruction._voxel_jit import dense_centroids, key_bounds

    pts = np.ascontiguousarray(pts, dtype=np.float64)
    lo, hi = key_bounds(pts, float(voxel_m))
    span = hi - lo + 1
    n_cells = float(span[0]) * float(span[1]) * float(span[2])
    if n_cells <= _DENSE_CELLS_PER_POINT * pts.shape[0] + _DENSE_CELLS_MIN:
        return np.asarray(dense_centroids(pts, float(voxel_m), lo, span))
    packed, _ = _packed_keys(voxel_keys(pts, voxel_m))
    uniq, inverse, counts = np.unique(packed, return_inverse=True, return_counts=True)
    out = np.empty((uniq.size, 3))
    for axis in range(3):
        out[:, axis] = np.bincount(inverse, weights=pts[:, axis], minlength=uniq.size)
    return np.asarray(out / counts[:, None], dtype=np.float64)
