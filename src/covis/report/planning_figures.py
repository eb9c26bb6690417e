"""Figures of `covis plan`: paths, speed/acceleration profiles, angular separation.

matplotlib (Agg) is imported inside each function; the figures render result objects
(``PlanPair``, ``ConstraintReport``) and recompute only finite differences for display.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from covis.io.atomic import write_atomic
from covis.planning.checker import ConstraintReport
from covis.planning.results import MissionPlan, PlanPair
from covis.planning.scenario import PlanningScenario
from covis.report.style import (
    FOV_WEDGE_COLOR,
    NEIGHBOURHOOD_STYLE,
    UGV_COLOR,
    legend_outside,
    png_bytes,
    pyplot,
    robot_color,
)

__all__ = ["plot_paths", "plot_profiles", "plot_separation", "write_planning_figures"]


def _plt() -> Any:
    return pyplot()


def _save(fig: Any, path: Path) -> None:
    write_atomic(path, png_bytes(fig))


def _draw_world(ax: Any, scenario: PlanningScenario, skipped: set[int]) -> None:
    from matplotlib.patches import Circle, Rectangle, Wedge

    for b in scenario.obstacles:
        (x0, y0, _), (x1, y1, z1) = b.min_xyz, b.max_xyz
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.35",
                               alpha=min(0.25 + 0.25 * z1, 0.9), zorder=1))
    for i, nb in enumerate(scenario.neighborhoods):
        if i in skipped:
            ax.add_patch(Circle((nb.x, nb.y), nb.radius, fill=False, ls=":", color="0.5", zorder=2))
        else:
            ax.add_patch(Circle((nb.x, nb.y), nb.radius, zorder=2, **NEIGHBOURHOOD_STYLE))
        ax.annotate(str(i), (nb.x, nb.y), ha="center", va="center", fontsize=6, zorder=5)
    for u in scenario.ugvs:
        half = math.degrees(scenario.fov_h_rad / 2)
        ax.add_patch(Wedge((u.x, u.y), 1.5, math.degrees(u.yaw) - half, math.degrees(u.yaw) + half,
                           color=FOV_WEDGE_COLOR, alpha=0.2, zorder=1))
        ax.plot(u.x, u.y, "s", color=UGV_COLOR, ms=8, zorder=6)
        ax.annotate(u.id, (u.x, u.y), textcoords="offset points", xytext=(4, -10), fontsize=7)


def plot_paths(pair: PlanPair, scenario: PlanningScenario, path: Path) -> None:
    """Both solutions side by side with neighbourhoods, obstacles and UGVs."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), sharex=True, sharey=True)
    skipped = {s.index for s in pair.skipped}
    for ax, plan, title in ((axes[0], pair.ours, "LoS-FoV constrained (ours)"),
                            (axes[1], pair.baseline, "baseline DMTSPN")):
        _draw_world(ax, scenario, skipped)
        for k, m in enumerate(plan.mavs):
            s = m.samples
            ax.plot(s[:, 1], s[:, 2], color=robot_color(k), lw=1.4, zorder=4,
                    label=f"{m.id} ({m.tracker})")
            ax.plot(s[0, 1], s[0, 2], "o", color=robot_color(k), ms=4, zorder=6)
        ax.set_title(f"{title}: makespan {plan.makespan_s:.1f} s")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    legend_outside(axes[1])
    axes[0].set_ylabel("y (m)")
    _save(fig, path)


def _fd(plan: MissionPlan) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for m in plan.mavs:
        s = m.samples
        t, p = s[:, 0], s[:, 1:4]
        dt = np.diff(t)
        v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
        a = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1) / (dt[1:] * dt[:-1])
        out.append((m.id, t, v, a))
    return out


def plot_profiles(plan: MissionPlan, scenario: PlanningScenario, path: Path,
                  *, name: str | None = None) -> None:
    """Speed and |acceleration| of each MAV (finite differences of the samples), limits drawn;
    the title names the plan (``name``; default from ``plan.constrained``)."""
    plt = _plt()
    if name is None:
        name = "LoS-FoV constrained plan (ours)" if plan.constrained else "baseline plan"
    fig, (ax_v, ax_a) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for k, (mid, t, v, a) in enumerate(_fd(plan)):
        ax_v.plot(t[1:], v, color=robot_color(k), lw=1.0, label=mid)
        ax_a.plot(t[1:-1], a, color=robot_color(k), lw=0.8, label=mid)
    lim = scenario.limits
    ax_v.axhline(lim.max_speed_m_s, color="k", ls="--", lw=1, label="limit")
    ax_a.axhline(lim.max_accel_m_s2, color="k", ls="--", lw=1, label="limit")
    ax_v.set_ylabel("speed (m/s)")
    ax_a.set_ylabel("|acceleration| (m/s²)")
    ax_a.set_xlabel("t (s)")
    ax_v.set_title(f"MAV speed and acceleration: {name}")
    for ax in (ax_v, ax_a):
        ax.grid(alpha=0.3)
    legend_outside(ax_v)
    _save(fig, path)


def plot_separation(ours: ConstraintReport, baseline: ConstraintReport, fov_h_rad: float,
                    path: Path) -> None:
    """Box plot of the MAVs' largest pairwise bearing separation seen from their tracker."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 5))
    data = []
    for rep in (ours, baseline):
        vals = [v for v in rep.separation_rad.values()]
        data.append(np.concatenate(vals) if vals else np.zeros(1))
    ax.boxplot(data, tick_labels=["LoS-FoV", "Baseline"], whis=(0, 100))
    ax.axhline(fov_h_rad, color="tab:red", ls="--", lw=1, label=f"FoV {fov_h_rad:.3f} rad")
    ax.set_ylabel("angular separation (rad)")
    ax.set_ylim(-0.1, max(math.pi, float(max(d.max() for d in data))) + 0.1)
    ax.grid(alpha=0.3, axis="y")
    ax.set_title("Largest bearing separation of a tracker's MAVs")
    legend_outside(ax)
    _save(fig, path)


def write_planning_figures(pair: PlanPair, scenario: PlanningScenario, ours: ConstraintReport,
                           baseline: ConstraintReport, out_dir: Path) -> list[Path]:
    """paths.png, profiles.png and separation.png in ``out_dir``; returns their paths."""
    paths = [out_dir / "paths.png", out_dir / "profiles.png", out_dir / "separation.png"]
    plot_paths(pair, scenario, paths[0])
    plot_profiles(pair.ours, scenario, paths[1])
    plot_separation(ours, baseline, scenario.fov_h_rad, paths[2])
    return paths
