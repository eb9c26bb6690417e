"""Report building blocks against closed forms: 3D view, figures, metric helpers."""

from __future__ import annotations

import base64
import math
from html.parser import HTMLParser
from types import SimpleNamespace

import numpy as np

from covis.evaluation.alignment import kabsch_angle_rad
from covis.evaluation.demo import DemoMetrics
from covis.report.figures import mav_bearings_separation
from covis.report.html import _img, cloud_3d_div


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))


def test_cloud_3d_div_is_inline_and_downsampled() -> None:
    pts = np.random.default_rng(0).uniform(-5, 5, size=(50_000, 3))
    div = cloud_3d_div(pts, max_points=1000, div_id="c3")
    p = _Tags()
    p.feed(div)
    assert any(t == "div" and a.get("id") == "c3" for t, a in p.tags)
    assert not any(t == "script" and a.get("src") for t, a in p.tags)  # no CDN: offline
    assert "1000 points shown" in div
    assert len(div) > 1_000_000  # plotly.js itself is embedded


def test_img_tag_decodes_to_the_png() -> None:
    png = b"\x89PNG\r\n\x1a\n" + bytes(range(40))
    p = _Tags()
    p.feed(_img(png, "x"))
    (tag, attrs), = p.tags
    src = attrs["src"] or ""
    assert tag == "img" and src.startswith("data:image/png;base64,")
    assert base64.b64decode(src.split(",", 1)[1]) == png


def test_kabsch_angle_recovers_a_rotation_and_flags_a_mirror() -> None:
    rng = np.random.default_rng(1)
    true = rng.normal(size=(6, 2)) * 4
    for angle in (0.0, 0.01, -0.3, 2.5):
        c, s = math.cos(angle), math.sin(angle)
        est = (true - 1.0) @ np.array([[c, -s], [s, c]])  # est rotated by -angle, shifted
        a, mirrored = kabsch_angle_rad(est, true)
        assert math.isclose(a, abs(angle), abs_tol=1e-9) and not mirrored
    a, mirrored = kabsch_angle_rad(true * np.array([1.0, -1.0]), true)
    assert mirrored


def _plan(mav_xy: dict[str, np.ndarray]) -> SimpleNamespace:
    t = np.arange(len(next(iter(mav_xy.values()))))
    ugv = SimpleNamespace(id="u", samples=np.column_stack([t, 0 * t, 0 * t, 0 * t]))
    mavs = [SimpleNamespace(id=k, tracker="u",
                            samples=np.column_stack([t, v, np.ones_like(t), 0 * t, 0 * t]))
            for k, v in mav_xy.items()]
    return SimpleNamespace(ugvs=[ugv], mavs=mavs)


def test_angular_separation_closed_form() -> None:
    # Two MAVs at bearings +a and -a from the UGV at the origin: separation 2a.
    a = np.linspace(0.1, 1.4, 20)
    plan = _plan({"m0": np.column_stack([np.cos(a), np.sin(a)]),
                  "m1": np.column_stack([np.cos(-a), np.sin(-a)])})
    np.testing.assert_allclose(mav_bearings_separation(plan), 2 * a, atol=1e-12)
    # Across the +-pi cut the separation stays small.
    b = np.full(5, math.pi - 0.05)
    plan = _plan({"m0": np.column_stack([np.cos(b), np.sin(b)]),
                  "m1": np.column_stack([np.cos(-b), np.sin(-b)])})
    np.testing.assert_allclose(mav_bearings_separation(plan), 0.1, atol=1e-12)


def test_target_rows_judge_each_metric() -> None:
    values = {
        "localization": {"rmse_m": 0.1, "orientation_error_deg": 2.5},
        "planning": {"realized_fov_violation_fraction": 0.0,
                     "baseline_realized_fov_violation_fraction": 0.05,  # target > 10%
                     "min_mav_separation_m": 1.2},
        "reconstruction": {"alignment_rmse_m": None, "blind_spot_coverage": 0.81},
    }
    rows = {r["metric"]: r["met"] for r in DemoMetrics(values, np.zeros(0), {}).target_rows()}
    judged = {
        "localization.rmse_m": True,
        "localization.orientation_error_deg": False,
        "planning.realized_fov_violation_fraction": True,
        "planning.baseline_realized_fov_violation_fraction": False,
        "planning.min_mav_separation_m": True,
        "reconstruction.alignment_rmse_m": None,
        "reconstruction.blind_spot_coverage": True,
    }
    assert {k: rows[k] for k in judged} == judged
    # a target whose metric the run did not produce is not judged (neither met nor missed)
    assert all(rows[k] is None for k in set(rows) - set(judged))
    assert len(rows) > len(judged)
