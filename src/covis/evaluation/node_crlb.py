"""Per-node localization error next to the localizer's per-node CRLB (simulated runs).

For every node and epoch where the localizer reports both a position in the common
frame (after orientation) and a per-node bound (``LocalizationResult.crlb_m``), the
horizontal error of that position against the truth, the truth mapped into the common
frame through the origin UGV's true start pose (the common frame is the origin UGV's
odometry frame at launch).  The headline ratio is RMS(error) / RMS(CRLB) over exactly
the same (epoch, node) samples of the MAVs, so bound and error describe the same thing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from covis.localization import LocalizationResult

__all__ = ["NodeCrlbComparison", "node_crlb_comparison", "world_to_common_xy"]


@dataclass(frozen=True, eq=False)
class NodeCrlbComparison:
    """Per node: error and bound on the epochs ``t_s`` (NaN where one of them is missing)."""

    t_s: np.ndarray
    error_xy_m: dict[str, np.ndarray]
    crlb_m: dict[str, np.ndarray]
    rmse_xy_m: dict[str, float]
    crlb_rms_m: dict[str, float]
    samples: dict[str, int]
    mav_rmse_xy_m: float | None
    mav_crlb_rms_m: float | None
    mav_samples: int

    @property
    def mav_ratio(self) -> float | None:
        """RMS error / RMS CRLB over the same MAV samples (None without samples)."""
        if self.mav_rmse_xy_m is None or not self.mav_crlb_rms_m:
            return None
        return self.mav_rmse_xy_m / self.mav_crlb_rms_m

    def ratio(self, node: str) -> float | None:
        c = self.crlb_rms_m.get(node)
        e = self.rmse_xy_m.get(node)
        return None if c is None or e is None or not c or math.isnan(e) else e / c


def world_to_common_xy(points_xy: np.ndarray, origin_start_xy: np.ndarray,
                       origin_start_yaw_rad: float) -> np.ndarray:
    """World-frame points in the common frame (the origin UGV's start pose)."""
    c, s = math.cos(origin_start_yaw_rad), math.sin(origin_start_yaw_rad)
    d = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2) - np.asarray(origin_start_xy)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def node_crlb_comparison(
    t_s: np.ndarray,
    results: Sequence[LocalizationResult],
    true_xyz: Mapping[str, np.ndarray],
    *,
    origin: str,
    origin_start_yaw_rad: float,
    mavs: Sequence[str],
) -> NodeCrlbComparison:
    """Error vs bound per node; ``results[i]`` is the localizer's output at ``t_s[i]`` and
    ``true_xyz[node][i]`` the truth (world frame) at the same epoch."""
    t_s = np.asarray(t_s, dtype=np.float64)
    if len(results) != t_s.size:
        raise ValueError(f"{len(results)} results for {t_s.size} epochs")
    o_xy = np.asarray(true_xyz[origin][0][:2], dtype=np.float64)
    err: dict[str, np.ndarray] = {}
    bound: dict[str, np.ndarray] = {}
    for node, truth in true_xyz.items():
        tc = world_to_common_xy(np.asarray(truth)[:, :2], o_xy, origin_start_yaw_rad)
        e = np.full(t_s.size, np.nan)
        b = np.full(t_s.size, np.nan)
        for i, res in enumerate(results):
            p = res.positions_xy.get(node)
            c = res.crlb_m.get(node)
            if res.orientation_rad is None or p is None or c is None or not math.isfinite(c):
                continue
            e[i] = float(np.hypot(*(np.asarray(p, dtype=np.float64)[:2] - tc[i])))
            b[i] = float(c)
        err[node], bound[node] = e, b
    rmse, crms, n = {}, {}, {}
    for node in err:
        ok = np.isfinite(err[node]) & np.isfinite(bound[node])
        n[node] = int(ok.sum())
        if n[node]:
            rmse[node] = float(np.sqrt(np.mean(err[node][ok] ** 2)))
            crms[node] = float(np.sqrt(np.mean(bound[node][ok] ** 2)))
    e_all = np.concatenate([err[m][np.isfinite(err[m]) & np.isfinite(bound[m])] for m in mavs
                            if m in err] or [np.zeros(0)])
    b_all = np.concatenate([bound[m][np.isfinite(err[m]) & np.isfinite(bound[m])] for m in mavs
                            if m in err] or [np.zeros(0)])
    return NodeCrlbComparison(
        t_s=t_s, error_xy_m=err, crlb_m=bound, rmse_xy_m=rmse, crlb_rms_m=crms, samples=n,
        mav_rmse_xy_m=float(np.sqrt(np.mean(e_all**2))) if e_all.size else None,
        mav_crlb_rms_m=float(np.sqrt(np.mean(b_all**2))) if b_all.size else None,
        mav_samples=int(e_all.size),
    )
