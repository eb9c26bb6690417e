"""One self-contained ``report.html``: base64 PNG figures, an inline plotly 3D view.

The page opens offline (plotly.js is embedded); the 3D view shows the merged cloud
downsampled to at most ``max_points_3d`` points with the robots (start markers and
estimated trajectories), the planned MAV paths, the neighbourhoods and the mapped
obstacles, all in the common frame.
"""

from __future__ import annotations

import base64
import html
import json
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from covis.evaluation.demo import DemoMetrics
from covis.evaluation.node_crlb import NodeCrlbComparison, node_crlb_comparison
from covis.report import figures
from covis.report.epoch_log import EpochLog
from covis.report.style import robot_color
from covis.sim.mission_driver import SimRun

__all__ = ["cloud_3d_div", "node_crlb_of", "render_report", "scene_3d_div"]

log = logging.getLogger(__name__)

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1300px;
margin:2em auto;padding:0 1em;color:#222}
h1{margin-bottom:0}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
img{max-width:100%;border:1px solid #eee}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.3em .7em;
text-align:left;font-size:.92em}th{background:#f4f4f4}
.ok{color:#0a7a25;font-weight:600}.bad{color:#b00020;font-weight:600}
.note{color:#555;font-size:.9em}
"""


def _img(png: bytes, alt: str) -> str:
    b64 = base64.b64encode(png).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">'


def cloud_3d_div(points_xyz: np.ndarray, *, max_points: int = 30000, div_id: str = "cloud3d",
                 rng: np.random.Generator | None = None) -> str:
    """An interactive plotly scatter3d of a cloud as an HTML div with plotly.js inline."""
    import plotly.graph_objects as go

    pts = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] > max_points:
        gen = rng if rng is not None else np.random.default_rng(0)
        pts = pts[np.sort(gen.choice(pts.shape[0], max_points, replace=False))]
    pts = np.round(pts, 3)
    fig = go.Figure(
        data=[go.Scatter3d(
            x=pts[:, 0], y=pts[:, 1], z=pts[:, 2], mode="markers",
            marker={"size": 1.5, "color": pts[:, 2], "colorscale": "Viridis",
                    "colorbar": {"title": "z (m)"}},
        )],
        layout={"scene": {"aspectmode": "data", "xaxis_title": "x (m)", "yaxis_title": "y (m)",
                          "zaxis_title": "z (m)"},
                "margin": {"l": 0, "r": 0, "t": 30, "b": 0}, "height": 650,
                "title": f"Merged cloud ({pts.shape[0]} points shown)"},
    )
    return str(fig.to_html(full_html=False, include_plotlyjs=True, div_id=div_id))


def _ring(x: float, y: float, r: float, z: float, n: int = 48
          ) -> tuple[list[float | None], ...]:
    a = np.linspace(0.0, 2.0 * math.pi, n)
    return (list(x + r * np.cos(a)), list(y + r * np.sin(a)), [z] * n)


def _box_edges(lo: Any, hi: Any) -> tuple[list[float | None], ...]:
    """The 12 edges of a box as one polyline with None breaks."""
    x0, y0, z0 = (float(v) for v in lo)
    x1, y1, z1 = (float(v) for v in hi)
    c = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    xs: list[float | None] = []
    ys: list[float | None] = []
    zs: list[float | None] = []
    for z in (z0, z1):
        xs += [p[0] for p in c] + [None]
        ys += [p[1] for p in c] + [None]
        zs += [z] * 5 + [None]
    for px, py in c[:4]:
        xs += [px, px, None]
        ys += [py, py, None]
        zs += [z0, z1, None]
    return xs, ys, zs


def scene_3d_div(run: SimRun, *, max_points: int = 30000, div_id: str = "cloud3d",
                 rng: np.random.Generator | None = None) -> str:
    """The 3D view of the run (common frame): merged cloud, robots and their estimated
    trajectories, planned MAV paths, neighbourhoods (rings at the ground) and the mapped
    obstacles (wireframes), as an HTML div with plotly.js inline."""
    import plotly.graph_objects as go

    res = run.result
    pts = np.asarray(res.merged_cloud, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] > max_points:
        gen = rng if rng is not None else np.random.default_rng(0)
        pts = pts[np.sort(gen.choice(pts.shape[0], max_points, replace=False))]
    pts = np.round(pts, 3)
    data: list[Any] = [go.Scatter3d(
        x=pts[:, 0], y=pts[:, 1], z=pts[:, 2], mode="markers", name="merged cloud",
        marker={"size": 1.5, "color": pts[:, 2], "colorscale": "Viridis",
                "colorbar": {"title": "z (m)", "x": -0.05}},
    )]
    ids = list(run.team.mav_ids) + list(run.team.ugv_ids) + list(run.team.static_nodes)
    color = {rid: robot_color(k) for k, rid in enumerate(ids)}
    for rid in ids:
        est = run.est_xyz[rid]
        ok = np.all(np.isfinite(est), axis=1)
        if not ok.any():
            continue
        e = np.round(est[ok], 3)
        kind = ("UGV" if rid in run.team.ugv_ids else "MAV" if rid in run.team.mav_ids
                else "UWB node")
        symbol = "square" if kind == "UGV" else ("diamond" if kind == "MAV" else "cross")
        data.append(go.Scatter3d(x=[e[0, 0]], y=[e[0, 1]], z=[e[0, 2]], mode="markers+text",
                                 text=[rid], name=f"{rid} ({kind})", legendgroup=rid,
                                 marker={"size": 6, "symbol": symbol, "color": color[rid]}))
        if rid not in run.team.static_nodes:
            data.append(go.Scatter3d(x=e[:, 0], y=e[:, 1], z=e[:, 2], mode="lines",
                                     name=f"{rid} estimated path", legendgroup=rid,
                                     line={"width": 3, "color": color[rid]}))
    plan = res.plan
    if plan is not None:
        for m in plan.ours.mavs:
            s = np.asarray(m.samples, dtype=float)[:: 4]
            data.append(go.Scatter3d(x=s[:, 1], y=s[:, 2], z=s[:, 3], mode="lines",
                                     name=f"{m.id} plan (ours)", legendgroup=m.id,
                                     line={"width": 2, "color": color.get(m.id, "black"),
                                           "dash": "dash"}))
    for k, nb in enumerate(res.neighborhoods):
        x, y, z = _ring(nb.x, nb.y, nb.radius, 0.02)
        data.append(go.Scatter3d(x=x, y=y, z=z, mode="lines", name=f"neighbourhood {k}",
                                 legendgroup="neighbourhoods", showlegend=k == 0,
                                 line={"width": 4, "color": "orange"}))
    for k, b in enumerate(res.obstacles):
        x, y, z = _box_edges(b.min_xyz, b.max_xyz)
        data.append(go.Scatter3d(x=x, y=y, z=z, mode="lines", name="mapped obstacles",
                                 legendgroup="obstacles", showlegend=k == 0,
                                 line={"width": 2, "color": "firebrick"}))
    fig = go.Figure(
        data=data,
        layout={"scene": {"aspectmode": "data", "xaxis_title": "x (m)", "yaxis_title": "y (m)",
                          "zaxis_title": "z (m)"},
                "legend": {"x": 1.02, "y": 1.0},
                "margin": {"l": 0, "r": 0, "t": 30, "b": 0}, "height": 700,
                "title": f"Common frame: merged cloud ({pts.shape[0]} points shown), robots, "
                         "paths, neighbourhoods"},
    )
    return str(fig.to_html(full_html=False, include_plotlyjs=True, div_id=div_id))


def node_crlb_of(run: SimRun, log: EpochLog) -> NodeCrlbComparison:
    """The per-node error / CRLB comparison of a run from its epoch log."""
    origin = run.team.origin
    return node_crlb_comparison(run.t_s, [item.output.localization_raw for item in log],
                                run.true_xyz, origin=origin,
                                origin_start_yaw_rad=float(run.true_yaw[origin][0]),
                                mavs=run.team.mav_ids)


def _node_crlb_table(cmp: NodeCrlbComparison, nodes: list[str]) -> str:
    rows = []
    for n in nodes:
        if not cmp.samples.get(n):
            continue
        r = cmp.ratio(n)
        rows.append(f"<tr><td>{html.escape(n)}</td><td>{cmp.samples[n]}</td>"
                    f"<td>{_fmt(cmp.rmse_xy_m.get(n))}</td><td>{_fmt(cmp.crlb_rms_m.get(n))}</td>"
                    f"<td>{_fmt(r)}</td></tr>")
    rows.append(f"<tr><th>all MAVs</th><th>{cmp.mav_samples}</th>"
                f"<th>{_fmt(cmp.mav_rmse_xy_m)}</th><th>{_fmt(cmp.mav_crlb_rms_m)}</th>"
                f"<th>{_fmt(cmp.mav_ratio)}</th></tr>")
    return ("<table><tr><th>node</th><th>epochs</th><th>RMSE xy (m)</th>"
            "<th>RMS CRLB (m)</th><th>RMSE / CRLB</th></tr>" + "".join(rows) + "</table>")


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.4g}"
    if isinstance(v, list | dict):
        return html.escape(json.dumps(v))
    return html.escape(str(v))


def _targets_table(metrics: DemoMetrics) -> str:
    rows = []
    for r in metrics.target_rows():
        cls = "ok" if r["met"] else ("bad" if r["met"] is False else "")
        verdict = {True: "met", False: "NOT met", None: "n/a"}[r["met"]]
        rows.append(
            f"<tr><td>{html.escape(r['metric'])}</td><td>{_fmt(r['value'])}</td>"
            f"<td>{html.escape(r['target'])}</td><td class='{cls}'>{verdict}</td></tr>"
        )
    return ("<table><tr><th>metric</th><th>value</th><th>target</th><th></th></tr>"
            + "".join(rows) + "</table>")


def _metrics_table(metrics: DemoMetrics) -> str:
    rows = []
    for group, vals in metrics.as_dict().items():
        if isinstance(vals, dict):
            for k, v in vals.items():
                rows.append(f"<tr><td>{html.escape(group)}.{html.escape(k)}</td>"
                            f"<td>{_fmt(v)}</td></tr>")
        else:
            rows.append(f"<tr><td>{html.escape(group)}</td><td>{_fmt(vals)}</td></tr>")
    return "<table><tr><th>metric</th><th>value</th></tr>" + "".join(rows) + "</table>"


def _planning_figures(run: SimRun) -> list[tuple[str, bytes]]:
    """Paths, profiles and separation: the planning package's own figures when both plans
    exist (rendered into a temporary folder and embedded), the report's otherwise."""
    plan = run.result.plan
    scenario = run.result.scenario
    if plan is None:
        return []
    if plan.baseline is not None and plan.baseline_report is not None:
        try:
            return _planning_package_figures(run)
        except Exception as exc:  # the report falls back to its own figures
            log.warning("planning figures failed (%s); using the report's own", exc)
    del scenario
    return [
        ("MAV paths: ours vs baseline", figures.fig_paths(run)),
        ("Speed and acceleration profiles", figures.fig_profiles(run)),
        ("Angular separation seen from the tracker", figures.fig_separation(run)),
    ]


def _planning_package_figures(run: SimRun) -> list[tuple[str, bytes]]:
    import tempfile
    from pathlib import Path

    from covis.planning.results import PlanPair
    from covis.report import planning_figures as pf

    plan = run.result.plan
    assert plan is not None and plan.baseline is not None and plan.baseline_report is not None
    pair = PlanPair(plan.ours, plan.baseline, plan.ours.skipped)
    scenario = run.result.scenario
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        pf.plot_paths(pair, scenario, d / "paths.png")
        pf.plot_profiles(plan.ours, scenario, d / "profiles_ours.png",
                         name="LoS-FoV constrained plan (ours)")
        pf.plot_profiles(plan.baseline, scenario, d / "profiles_baseline.png",
                         name="unconstrained baseline plan")
        pf.plot_separation(plan.ours_report, plan.baseline_report, run.team.fov_h_rad,
                           d / "separation.png")
        return [
            ("MAV paths: ours vs baseline", (d / "paths.png").read_bytes()),
            ("Speed and acceleration profiles (ours)", (d / "profiles_ours.png").read_bytes()),
            ("Speed and acceleration profiles (baseline)",
             (d / "profiles_baseline.png").read_bytes()),
            ("Angular separation seen from the tracker", (d / "separation.png").read_bytes()),
        ]


def _section(title: str, body: str, note: str = "") -> str:
    n = f"<p class='note'>{html.escape(note)}</p>" if note else ""
    return f"<section><h2>{html.escape(title)}</h2>{n}{body}</section>"


def render_report(run: SimRun, metrics: DemoMetrics, *, max_points_3d: int = 30000,
                  epoch_log: EpochLog | None = None) -> str:
    """The whole report as one HTML string (with the ``epoch_log``: the per-node CRLB
    section)."""
    def safe(make: Callable[[], bytes], alt: str) -> str:
        try:
            return _img(make(), alt)
        except Exception as exc:  # a figure failing must not lose the report
            log.warning("figure %r failed: %s", alt, exc)
            return f"<p class='bad'>figure {html.escape(alt)} failed: {html.escape(str(exc))}</p>"

    m = metrics.as_dict()
    scn = m.get("scenario", {})
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>covis demo: {html.escape(str(scn.get('name')))}</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>covis demo report</h1>",
        f"<p>Scenario <b>{html.escape(str(scn.get('name')))}</b>, seed {scn.get('seed')}: "
        f"{scn.get('ugvs')} UGV, {scn.get('mavs')} MAV, {scn.get('static_nodes')} static UWB "
        f"nodes; {scn.get('simulated_s', 0.0):.1f} s simulated in "
        f"{m.get('runtime_s', 0.0):.1f} s.</p>",
        _section("Targets", _targets_table(metrics),
                 "All numbers are computed against the simulator's ground truth, which the "
                 "mission never reads."),
        _section("Scene and neighbourhoods", safe(lambda: figures.fig_scene(run), "scene"),
                 "Blind spots are found in the elevation map of the UGV lidar sweep; each "
                 "neighbourhood is a disc the MAVs must visit."),
    ]
    for title, png in _planning_figures(run):
        parts.append(_section(title, _img(png, title)))
    plan = run.result.plan
    if plan is not None and (plan.skipped or plan.baseline_error):
        items = "".join(f"<li>{html.escape(str(s))}</li>" for s in plan.skipped)
        if plan.baseline_error:
            items += f"<li>no baseline: {html.escape(plan.baseline_error)}</li>"
        parts.append(_section("Planning notes", f"<ul>{items}</ul>",
                              "Regions the planner skipped or could not reach (they still count "
                              "in the blind-spot coverage)."))
    parts += [
        _section("Estimated MAV trajectory vs truth",
                 safe(lambda: figures.fig_estimate_vs_truth(run, metrics), "trajectory")),
    ]
    if epoch_log is not None and len(epoch_log) == run.t_s.size:
        cmp = node_crlb_of(run, epoch_log)
        parts.append(_section(
            "Per-node error and CRLB",
            safe(lambda: figures.fig_node_crlb(run, cmp), "node crlb")
            + _node_crlb_table(cmp, list(run.team.nodes)),
            "Horizontal error of the localizer's own position of each node (before the "
            "VIO-aided tracking) against the truth mapped into the common frame through the "
            "origin UGV's true start pose, next to the localizer's per-node Cramér-Rao bound, "
            "on the same epochs (oriented, bound available). The last row pools the MAVs: "
            "RMSE and RMS CRLB over the same (epoch, MAV) samples."))
    parts += [
        _section("Rigidity eigenvalue over time", safe(lambda: figures.fig_rigidity(run),
                                                       "rigidity")),
        _section("Merged cloud: top view", safe(lambda: figures.fig_merged_top(run), "merged")),
        _section("Merged cloud: interactive 3D",
                 scene_3d_div(run, max_points=max_points_3d),
                 "Common frame: the merged cloud, each robot's start and estimated path, the "
                 "planned MAV paths (dashed), the neighbourhoods (orange rings) and the mapped "
                 "obstacles (red wireframes). Legend entries toggle the layers."),
        _section("All metrics", _metrics_table(metrics)),
        "</body></html>",
    ]
    return "\n".join(parts)
