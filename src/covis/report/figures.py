"""Figures of the demo report (matplotlib, Agg backend), each returned as PNG bytes.

The figures render result objects (the run record, the plan, the metrics); they
recompute nothing of the pipeline.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from covis.evaluation.demo import DemoMetrics
from covis.sim.mission_driver import SimRun

__all__ = [
    "fig_estimate_vs_truth",
    "fig_merged_top",
    "fig_paths",
    "fig_profiles",
    "fig_rigidity",
    "fig_scene",
    "fig_separation",
    "mav_bearings_separation",
]

_STATE_COLORS = {
    "WAIT_CONNECTED": "#dddddd", "WAIT_RIGID": "#f3d9a4", "LOCALIZED": "#c9e4f5",
    "ORIENTED": "#b9f0c0", "TRACKING": "#e0f7e3", "DEGRADED": "#f7b3b3",
}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> bytes:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _draw_boxes(ax: Any, boxes: Sequence[tuple[Any, Any]], **kw: Any) -> None:
    from matplotlib.patches import Rectangle

    for lo, hi in boxes:
        ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], **kw))


def _world_boxes(run: SimRun) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(b.min_xyz, b.max_xyz) for b in run.world.boxes]


def _start_xy(run: SimRun) -> dict[str, np.ndarray]:
    return {r: xyz[0, :2] for r, xyz in run.true_xyz.items()}


def fig_scene(run: SimRun) -> bytes:
    """Top view: true obstacles, the UGV cloud, the blind cells and the neighbourhoods."""
    plt = _plt()
    res = run.result
    fig, ax = plt.subplots(figsize=(8, 6))
    cloud = res.ugv_cloud_world
    if cloud.shape[0]:
        sub = cloud[:: max(1, cloud.shape[0] // 40000)]
        ax.scatter(sub[:, 0], sub[:, 1], s=0.3, c=sub[:, 2], cmap="viridis", alpha=0.6,
                   label="UGV lidar cloud (estimated frame)")
    _draw_boxes(ax, _world_boxes(run), facecolor="none", edgecolor="k", lw=1.5)
    _draw_boxes(ax, [(b.min_xyz, b.max_xyz) for b in res.obstacles], facecolor="tab:red",
                alpha=0.15, edgecolor="tab:red", lw=0.5)
    for k, nb in enumerate(res.neighborhoods):
        if nb.cells_xy.shape[0]:
            ax.scatter(nb.cells_xy[:, 0], nb.cells_xy[:, 1], s=2, c="tab:orange", marker="s")
        ax.add_patch(plt.Circle((nb.x, nb.y), nb.radius, fill=False, color="tab:orange", lw=1.5))
        ax.annotate(str(k), (nb.x, nb.y), ha="center", va="center", fontsize=8)
    for rid, xy in _start_xy(run).items():
        marker = "s" if rid in run.team.ugv_ids else ("^" if rid in run.team.mav_ids else "D")
        ax.plot(xy[0], xy[1], marker, ms=8, label=rid)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Scene: true boxes (black), mapped obstacles (red), blind spots (orange)")
    ax.legend(loc="upper right", fontsize=7, markerscale=2)
    return _png(fig)


def _plan_xy(plan: Any) -> dict[str, np.ndarray]:
    return {m.id: np.asarray(m.samples, dtype=float) for m in plan.mavs}


def fig_paths(run: SimRun) -> bytes:
    """MAV paths of our LoS-FoV plan and of the unconstrained baseline."""
    plt = _plt()
    plan = run.result.plan
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharex=True, sharey=True)
    for ax, title, p in ((axes[0], "ours (LoS-FoV)", plan.ours if plan else None),
                         (axes[1], "baseline (no LoS-FoV)", plan.baseline if plan else None)):
        _draw_boxes(ax, _world_boxes(run), facecolor="0.85", edgecolor="k")
        for nb in run.result.neighborhoods:
            ax.add_patch(plt.Circle((nb.x, nb.y), nb.radius, fill=False, color="tab:orange"))
        if p is not None:
            for mid, s in _plan_xy(p).items():
                ax.plot(s[:, 1], s[:, 2], lw=1.5, label=mid)
            for u in p.ugvs:
                s = np.asarray(u.samples, dtype=float)
                ax.plot(s[0, 1], s[0, 2], "ks", ms=8)
        ax.set_title(f"{title}, makespan {p.makespan_s:.1f} s" if p is not None else title)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    axes[0].set_ylabel("y (m)")
    return _png(fig)


def _speed_accel(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = s[:, 0]
    p = s[:, 1:4]
    if len(t) < 3:
        return t, np.zeros_like(t), np.zeros_like(t)
    v = np.gradient(p, t, axis=0)
    a = np.gradient(v, t, axis=0)
    return t, np.linalg.norm(v, axis=1), np.linalg.norm(a, axis=1)


def fig_profiles(run: SimRun) -> bytes:
    """Speed and acceleration magnitude of each MAV along our plan and the baseline."""
    plt = _plt()
    plan = run.result.plan
    fig, axes = plt.subplots(2, 2, figsize=(12, 6), sharex="col")
    cfg = run.mission_config
    for col, (name, p) in enumerate((("ours", plan.ours if plan else None),
                                     ("baseline", plan.baseline if plan else None))):
        if p is None:
            continue
        for mid, s in _plan_xy(p).items():
            t, v, a = _speed_accel(s)
            axes[0, col].plot(t, v, label=mid)
            axes[1, col].plot(t, a, label=mid)
        axes[0, col].axhline(cfg.max_speed_m_s, color="r", ls="--", lw=1)
        axes[1, col].axhline(cfg.max_accel_m_s2, color="r", ls="--", lw=1)
        axes[0, col].set_title(name)
        axes[1, col].set_xlabel("plan time (s)")
    axes[0, 0].set_ylabel("speed (m/s)")
    axes[1, 0].set_ylabel("|acceleration| (m/s²)")
    axes[0, 0].legend(fontsize=7)
    return _png(fig)


def mav_bearings_separation(plan: Any) -> np.ndarray:
    """Per sample, the angular spread of each tracker's MAVs seen from it (rad), pooled."""
    ugv = {u.id: np.asarray(u.samples, dtype=float) for u in plan.ugvs}
    by_tracker: dict[str, list[np.ndarray]] = {}
    for m in plan.mavs:
        s = np.asarray(m.samples, dtype=float)
        u = ugv[m.tracker]
        n = min(len(s), len(u))
        by_tracker.setdefault(m.tracker, []).append(
            np.arctan2(s[:n, 2] - u[:n, 2], s[:n, 1] - u[:n, 1])
        )
    out = []
    for bearings in by_tracker.values():
        if len(bearings) < 2:
            continue
        n = min(len(b) for b in bearings)
        B = np.stack([b[:n] for b in bearings])
        ref = B[0]
        rel = np.angle(np.exp(1j * (B - ref)))  # relative to the first MAV, wrapped
        out.append(rel.max(axis=0) - rel.min(axis=0))
    return np.concatenate(out) if out else np.zeros(0)


def fig_separation(run: SimRun) -> bytes:
    """Box plot of the MAVs' angular separation seen from their tracker, with the FoV."""
    plt = _plt()
    plan = run.result.plan
    fig, ax = plt.subplots(figsize=(6, 4.5))
    data, labels = [], []
    if plan is not None:
        for name, p in (("ours", plan.ours), ("baseline", plan.baseline)):
            if p is not None:
                data.append(np.degrees(mav_bearings_separation(p)))
                labels.append(name)
    if data and all(d.size for d in data):
        ax.boxplot(data, tick_labels=labels)
    ax.axhline(math.degrees(run.team.fov_h_rad), color="r", ls="--",
               label=f"FoV {math.degrees(run.team.fov_h_rad):.1f}°")
    ax.set_ylabel("angular separation (deg)")
    ax.set_title("Angular separation of the MAVs seen from the tracker")
    ax.legend()
    return _png(fig)


def fig_estimate_vs_truth(run: SimRun, metrics: DemoMetrics) -> bytes:
    """Estimated MAV trajectories against the truth (top view) and the error over time."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    ax = axes[0]
    _draw_boxes(ax, _world_boxes(run), facecolor="0.9", edgecolor="0.5")
    for m in run.team.mav_ids:
        tr = run.true_xyz[m]
        es = run.est_xyz[m]
        (line,) = ax.plot(tr[:, 0], tr[:, 1], lw=2, alpha=0.6, label=f"{m} truth")
        ax.plot(es[:, 0], es[:, 1], ".", ms=2, color=line.get_color(), label=f"{m} estimate")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7)
    ax.set_title("MAV trajectory: estimate (dots) vs truth (line)")
    ax = axes[1]
    for m, e in metrics.mav_error_m.items():
        ax.plot(metrics.mav_error_t_s, e, label=m)
    crlb = [(t, h.crlb_rmse_m) for t, h in zip(run.t_s, run.health, strict=True)
            if h.crlb_rmse_m is not None and math.isfinite(h.crlb_rmse_m)]
    if crlb:
        c = np.array(crlb)
        ax.plot(c[:, 0], c[:, 1], "k--", lw=1, label="CRLB (predicted, all nodes)")
    ax.axhline(0.15, color="r", ls=":", lw=1, label="target 0.15 m")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("3D position error (m)")
    ax.legend(fontsize=7)
    ax.set_title("Localization error over time")
    return _png(fig)


def _spans(t: np.ndarray, labels: Sequence[str]) -> list[tuple[float, float, str]]:
    out = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            end = t[i] if i < len(labels) else t[-1]
            out.append((float(t[start]), float(end), labels[start]))
            start = i
    return out


def fig_rigidity(run: SimRun) -> bytes:
    """Rigidity eigenvalue over time, background coloured by the localizer state."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 4))
    lam = np.array([h.rigidity_eigenvalue for h in run.health], dtype=float)
    seen = set()
    for t0, t1, s in _spans(run.t_s, [str(x).upper() for x in run.states]):
        ax.axvspan(t0, t1, color=_STATE_COLORS.get(s, "#eeeeee"), alpha=0.7,
                   label=None if s in seen else s)
        seen.add(s)
    ax.plot(run.t_s, lam, "k", lw=1.2, label="rigidity eigenvalue λ₄")
    for t0, _t1, phase in _spans(run.t_s, list(run.phases)):
        ax.axvline(t0, color="0.4", lw=0.5)
        ax.text(t0, ax.get_ylim()[1] if np.isfinite(lam).any() else 1.0, phase, rotation=90,
                va="top", ha="right", fontsize=7)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("λ₄ of RᵀR")
    ax.legend(fontsize=7, loc="lower right", ncol=3)
    ax.set_title("Rigidity eigenvalue with the localizer state (background) and mission phases")
    return _png(fig)


def fig_merged_top(run: SimRun) -> bytes:
    """Top view of the merged cloud: UGV points and MAV points coloured by height."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 6))
    cloud = run.result.merged_cloud
    if cloud.shape[0]:
        sub = cloud[:: max(1, cloud.shape[0] // 60000)]
        sc = ax.scatter(sub[:, 0], sub[:, 1], s=0.3, c=sub[:, 2], cmap="viridis")
        fig.colorbar(sc, ax=ax, label="z (m)")
    for nb in run.result.neighborhoods:
        ax.add_patch(plt.Circle((nb.x, nb.y), nb.radius, fill=False, color="tab:orange"))
    _draw_boxes(ax, _world_boxes(run), facecolor="none", edgecolor="k", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Merged cloud (UGV lidar + MAV depth), top view; blind spots in orange")
    return _png(fig)
