"""Figures of the demo report (matplotlib, Agg backend), each returned as PNG bytes.

The figures render result objects (the run record, the plan, the metrics, the per-node
CRLB comparison); they recompute nothing of the pipeline.  Legends sit outside the data,
every robot keeps one colour (``covis.report.style``, 12 distinct), every PNG is at least
1000 px wide.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from covis.evaluation.demo import DemoMetrics
from covis.evaluation.node_crlb import NodeCrlbComparison
from covis.report.style import (
    BLIND_SPOT_COLOR,
    MAPPED_OBSTACLE_COLOR,
    NEIGHBOURHOOD_STYLE,
    legend_outside,
    png_bytes,
    pyplot,
    robot_color,
)
from covis.rotations import wrap_angle
from covis.sim.mission_driver import SimRun

__all__ = [
    "fig_estimate_vs_truth",
    "fig_merged_top",
    "fig_node_crlb",
    "fig_paths",
    "fig_profiles",
    "fig_rigidity",
    "fig_scene",
    "fig_separation",
    "label_rows",
    "mav_bearings_separation",
]

_STATE_COLORS = {
    "WAIT_CONNECTED": "#dddddd", "WAIT_RIGID": "#f3d9a4", "LOCALIZED": "#c9e4f5",
    "ORIENTED": "#b9f0c0", "TRACKING": "#e0f7e3", "DEGRADED": "#f7b3b3",
}


def _plt() -> Any:
    return pyplot()


def _png(fig: Any) -> bytes:
    return png_bytes(fig)


def _colors(run: SimRun) -> dict[str, str]:
    """One colour per robot: MAVs first (12 distinct), then UGVs and static nodes."""
    ids = list(run.team.mav_ids) + list(run.team.ugv_ids) + list(run.team.static_nodes)
    return {rid: robot_color(k) for k, rid in enumerate(ids)}


def _draw_boxes(ax: Any, boxes: Sequence[tuple[Any, Any]], **kw: Any) -> None:
    from matplotlib.patches import Rectangle

    for lo, hi in boxes:
        ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], **kw))


def _world_boxes(run: SimRun) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(b.min_xyz, b.max_xyz) for b in run.world.boxes]


def _start_xy(run: SimRun) -> dict[str, np.ndarray]:
    return {r: xyz[0, :2] for r, xyz in run.true_xyz.items()}


def _height_image(ax: Any, cloud: np.ndarray, cell_m: float = 0.05, **kw: Any) -> Any:
    """Top view of a cloud as an image: per ``cell_m`` cell the highest point's z (cells
    without points transparent). One image instead of tens of thousands of markers:
    the same picture, drawn several times faster."""
    lo = cloud[:, :2].min(axis=0)
    ij = np.floor((cloud[:, :2] - lo) / cell_m).astype(np.int64)
    n = ij.max(axis=0) + 1
    z = np.full((int(n[0]), int(n[1])), -np.inf)
    np.maximum.at(z, (ij[:, 0], ij[:, 1]), cloud[:, 2])
    z[~np.isfinite(z)] = np.nan
    extent = (lo[0], lo[0] + n[0] * cell_m, lo[1], lo[1] + n[1] * cell_m)
    return ax.imshow(z.T, origin="lower", extent=extent, cmap="viridis",
                     interpolation="nearest", **kw)


def fig_scene(run: SimRun) -> bytes:
    """Top view: true obstacles, the UGV cloud, the blind cells and the neighbourhoods."""
    plt = _plt()
    res = run.result
    fig, ax = plt.subplots(figsize=(8, 6))
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    cloud = res.ugv_cloud_world
    handles: list[Any] = []
    if cloud.shape[0]:
        image = _height_image(ax, cloud, alpha=0.6)
        fig.colorbar(image, ax=ax, location="bottom", shrink=0.6, pad=0.1,
                     label="lidar cloud height z (m)")
        handles.append(Patch(facecolor=plt.get_cmap("viridis")(0.5), alpha=0.6,
                             label="UGV lidar cloud (estimated frame)"))
    _draw_boxes(ax, _world_boxes(run), facecolor="none", edgecolor="k", lw=1.5, zorder=3)
    _draw_boxes(ax, [(b.min_xyz, b.max_xyz) for b in res.obstacles], facecolor="none",
                edgecolor=MAPPED_OBSTACLE_COLOR, hatch="///", lw=0.8, zorder=3)
    handles += [Patch(facecolor="none", edgecolor="k", lw=1.5, label="true boxes"),
                Patch(facecolor="none", edgecolor=MAPPED_OBSTACLE_COLOR, hatch="///",
                      label="mapped obstacles")]
    for k, nb in enumerate(res.neighborhoods):
        if nb.cells_xy.shape[0]:
            ax.scatter(nb.cells_xy[:, 0], nb.cells_xy[:, 1], s=2, c=BLIND_SPOT_COLOR,
                       marker="s", zorder=4)
        ax.add_patch(plt.Circle((nb.x, nb.y), nb.radius, zorder=4, **NEIGHBOURHOOD_STYLE))
        ax.annotate(str(k), (nb.x, nb.y), ha="center", va="center", fontsize=9, zorder=5)
    if res.neighborhoods:
        handles += [Line2D([], [], ls="none", marker="s", color=BLIND_SPOT_COLOR,
                           label="blind-spot cells"),
                    Line2D([], [], ls="--", color="k", label="neighbourhoods (numbered)")]
    colors = _colors(run)
    for rid, xy in _start_xy(run).items():
        marker = "s" if rid in run.team.ugv_ids else ("^" if rid in run.team.mav_ids else "D")
        handles += ax.plot(xy[0], xy[1], marker, ms=8, color=colors.get(rid), mec="k",
                           label=rid, zorder=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Scene: true boxes, mapped obstacles, blind spots, robots at start")
    legend_outside(ax, handles=handles)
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
            ax.add_patch(plt.Circle((nb.x, nb.y), nb.radius, **NEIGHBOURHOOD_STYLE))
        if p is not None:
            for mid, s in _plan_xy(p).items():
                ax.plot(s[:, 1], s[:, 2], lw=1.5, color=_colors(run).get(mid), label=mid)
            for u in p.ugvs:
                s = np.asarray(u.samples, dtype=float)
                ax.plot(s[0, 1], s[0, 2], "ks", ms=8)
        ax.set_title(f"{title}, makespan {p.makespan_s:.1f} s" if p is not None else title)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    legend_outside(axes[1])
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
            axes[0, col].plot(t, v, color=_colors(run).get(mid), label=mid)
            axes[1, col].plot(t, a, color=_colors(run).get(mid), label=mid)
        axes[0, col].axhline(cfg.max_speed_m_s, color="r", ls="--", lw=1, label="limit")
        axes[1, col].axhline(cfg.max_accel_m_s2, color="r", ls="--", lw=1, label="limit")
        axes[0, col].set_title(f"{name}: speed and |acceleration|")
        axes[1, col].set_xlabel("plan time (s)")
    axes[0, 0].set_ylabel("speed (m/s)")
    axes[1, 0].set_ylabel("|acceleration| (m/s²)")
    legend_outside(axes[0, 1] if plan is not None and plan.baseline is not None else axes[0, 0])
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
        rel = wrap_angle(B - ref)  # relative to the first MAV, wrapped to [-pi, pi)
        out.append(rel.max(axis=0) - rel.min(axis=0))
    return np.concatenate(out) if out else np.zeros(0)


def fig_separation(run: SimRun) -> bytes:
    """Box plot of the MAVs' angular separation seen from their tracker, with the FoV."""
    plt = _plt()
    plan = run.result.plan
    fig, ax = plt.subplots(figsize=(8, 4.5))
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
    legend_outside(ax)
    return _png(fig)


def fig_estimate_vs_truth(run: SimRun, metrics: DemoMetrics) -> bytes:
    """Estimated MAV trajectories against the truth (top view) and the error over time."""
    plt = _plt()
    colors = _colors(run)
    fig, axes = plt.subplots(1, 2, figsize=(14, 5))
    ax = axes[0]
    _draw_boxes(ax, _world_boxes(run), facecolor="0.9", edgecolor="0.5")
    for m in run.team.mav_ids:
        tr = run.true_xyz[m]
        es = run.est_xyz[m]
        ax.plot(tr[:, 0], tr[:, 1], lw=2, alpha=0.6, color=colors[m], label=f"{m} truth")
        ax.plot(es[:, 0], es[:, 1], ".", ms=2, color=colors[m], label=f"{m} estimate")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("MAV trajectory: estimate (dots) vs truth (line)")
    ax = axes[1]
    for m, e in metrics.mav_error_m.items():
        ax.plot(metrics.mav_error_t_s, e, color=colors.get(m), label=m)
    ax.axhline(0.15, color="r", ls=":", lw=1, label="target 0.15 m")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("3D position error (m)")
    ax.set_title("MAV position error over time (the poses the team acts on)")
    legend_outside(ax)
    return _png(fig)


def fig_node_crlb(run: SimRun, cmp: NodeCrlbComparison) -> bytes:
    """Per MAV: horizontal error of the localizer's position (solid) and its own per-node
    CRLB (dashed, same colour), on the same epochs."""
    plt = _plt()
    colors = _colors(run)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    for m in run.team.mav_ids:
        if m not in cmp.error_xy_m:
            continue
        ratio = cmp.ratio(m)
        tag = f" (RMSE/CRLB {ratio:.2f})" if ratio is not None else ""
        ax.plot(cmp.t_s, cmp.error_xy_m[m], color=colors[m], lw=1.2, label=f"{m} error{tag}")
        ax.plot(cmp.t_s, cmp.crlb_m[m], color=colors[m], lw=1.2, ls="--", label=f"{m} CRLB")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("horizontal error / bound (m)")
    head = cmp.mav_ratio
    ax.set_title("Per-node horizontal error of the localizer (solid) and its per-node CRLB "
                 "(dashed)" + (f"; all MAVs RMSE/CRLB {head:.2f}" if head is not None else ""))
    ax.set_ylim(bottom=0.0)
    legend_outside(ax)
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


def label_rows(extents: list[tuple[float, float]], *, n_rows: int, gap_px: float) -> list[int]:
    """Row of each label (``(x0, x1)`` extents in pixels) so that labels of one row keep
    ``gap_px`` apart. Labels are placed from left to right by their start, each on the
    first row whose last label ends ``gap_px`` before it (interval colouring in start
    order: no overlap whenever at most ``n_rows`` labels, widened by the gap, cover any
    point); when no row is free, on the row whose last label ends first."""
    ends = [-np.inf] * n_rows
    rows = [0] * len(extents)
    for i in sorted(range(len(extents)), key=lambda i: extents[i][0]):
        x0, x1 = extents[i]
        free = [r for r in range(n_rows) if ends[r] + gap_px <= x0]
        r = free[0] if free else int(np.argmin(ends))
        ends[r] = max(ends[r], x1)
        rows[i] = r
    return rows


def fig_rigidity(run: SimRun) -> bytes:
    """Rigidity eigenvalue over time, background coloured by the localizer state, the
    mission phases in a strip above (labels horizontal, inside the strip, on as many rows
    (up to five) as keep them apart: :func:`label_rows`)."""
    plt = _plt()
    fig, (ax_p, ax) = plt.subplots(2, 1, figsize=(13, 4.8), sharex=True,
                                   gridspec_kw={"height_ratios": [1, 5], "hspace": 0.05})
    lam = np.array([h.rigidity_eigenvalue for h in run.health], dtype=float)
    seen = set()
    for t0, t1, s in _spans(run.t_s, [str(x).upper() for x in run.states]):
        ax.axvspan(t0, t1, color=_STATE_COLORS.get(s, "#eeeeee"), alpha=0.7,
                   label=None if s in seen else f"state {s}")
        seen.add(s)
    ax.plot(run.t_s, lam, "k", lw=1.2, label="rigidity eigenvalue λ₄")
    spans = _spans(run.t_s, list(run.phases))
    texts = []
    for k, (t0, t1, phase) in enumerate(spans):
        ax_p.axvspan(t0, t1, color="0.85" if k % 2 else "0.7", lw=0)
        ax.axvline(t0, color="0.4", lw=0.5)
        texts.append(ax_p.text(0.5 * (t0 + t1), 0.5, phase.replace("_", " "), ha="center",
                               va="center", fontsize=8))
    ax_p.set_yticks([])
    ax_p.set_ylim(0, 1)
    if run.t_s.size > 1:
        ax_p.set_xlim(float(run.t_s[0]), float(run.t_s[-1]))
    ax_p.set_ylabel("phase", rotation=0, ha="right", va="center")
    ax_p.set_title("Rigidity eigenvalue with the localizer state (background) and the mission "
                   "phases (top)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("λ₄ of RᵀR")
    legend_outside(ax)
    fig.canvas.draw()                 # label extents in pixels, with the final layout
    renderer = fig.canvas.get_renderer()
    box = ax_p.get_window_extent(renderer)
    for text, (t0, t1, _) in zip(texts, spans, strict=True):   # keep labels inside the strip
        b = text.get_window_extent(renderer)
        if b.x0 < box.x0:
            text.set_x(t0)
            text.set_horizontalalignment("left")
        elif b.x1 > box.x1:
            text.set_x(t1)
            text.set_horizontalalignment("right")
    extents = [(b.x0, b.x1) for b in (t.get_window_extent(renderer) for t in texts)]
    rows = label_rows(extents, n_rows=5, gap_px=4.0)
    n_used = max(rows, default=0) + 1
    for text, row in zip(texts, rows, strict=True):
        text.set_y(1.0 - (row + 0.5) / n_used)
    return _png(fig)


def fig_merged_top(run: SimRun) -> bytes:
    """Top view of the merged cloud: UGV points and MAV points coloured by height."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 6))
    cloud = run.result.merged_cloud
    if cloud.shape[0]:
        fig.colorbar(_height_image(ax, cloud), ax=ax, label="highest z per 5 cm cell (m)")
    for nb in run.result.neighborhoods:
        ax.add_patch(plt.Circle((nb.x, nb.y), nb.radius, **NEIGHBOURHOOD_STYLE))
    _draw_boxes(ax, _world_boxes(run), facecolor="none", edgecolor="k", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Merged cloud (UGV lidar + MAV depth), top view; neighbourhoods dashed")
    return _png(fig)
