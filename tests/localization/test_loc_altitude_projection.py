"""Altitude fusion switching and the planar projection closed form."""

from __future__ import annotations

import numpy as np
import pytest

from covis.localization import AltitudeSource, fuse_altitude, project_ranges
from covis.localization.altitude import uwb_height_m


def test_fusion_prefers_rangefinder_when_it_agrees() -> None:
    est = fuse_altitude(2.3, 2.0)
    assert est.source is AltitudeSource.RANGEFINDER and est.height_m == 2.3
    assert est.disagreement_m == pytest.approx(0.3)


def test_fusion_switches_to_uwb_vio_on_disagreement_and_dropout() -> None:
    est = fuse_altitude(0.4, 2.0)                # e.g. flying over a box: 1.6 m mismatch
    assert est.source is AltitudeSource.UWB_VIO and est.height_m == 2.0
    assert fuse_altitude(0.4, 2.0, threshold_m=2.0).source is AltitudeSource.RANGEFINDER
    assert fuse_altitude(None, 1.5).source is AltitudeSource.UWB_VIO
    assert fuse_altitude(float("nan"), 1.5).height_m == 1.5
    assert fuse_altitude(1.2, None).source is AltitudeSource.RANGEFINDER
    assert fuse_altitude(None, None).source is AltitudeSource.NONE
    # exactly at the threshold the range finder is still trusted
    assert fuse_altitude(3.0, 2.0, threshold_m=1.0).source is AltitudeSource.RANGEFINDER


def test_uwb_height_from_3d_ranges() -> None:
    rng = np.random.default_rng(0)
    others = rng.uniform(-5, 5, (6, 2))
    h_others = rng.uniform(0, 0.5, 6)
    p, h = np.array([1.0, 2.0]), 3.2
    dxy = np.linalg.norm(others - p, axis=1)
    d = np.hypot(dxy, h - h_others)
    assert uwb_height_m(d, dxy, h_others, min_ratio=0.0) == pytest.approx(h, abs=1e-9)
    assert uwb_height_m(dxy, dxy, h_others) is None   # no vertical component at all


def test_projection_closed_form_and_flags() -> None:
    rng = np.random.default_rng(1)
    dxy = rng.uniform(0.5, 20, 100)
    dh = rng.uniform(-3, 3, 100)
    d = np.hypot(dxy, dh)
    pr = project_ranges(d, dh, 0.1)
    np.testing.assert_allclose(pr.d_xy_m, dxy, rtol=1e-12)
    np.testing.assert_allclose(pr.sigma_xy_m, 0.1 * d / dxy, rtol=1e-12)
    assert np.array_equal(pr.ill_conditioned, np.abs(dh) / d > 0.9)
    # near vertical: flagged; range shorter than the height gap: clamped to 0
    pr = project_ranges(np.array([2.0, 1.0]), np.array([1.95, 1.5]))
    assert pr.ill_conditioned.all()
    assert pr.d_xy_m[1] == 0.0 and np.isinf(pr.sigma_xy_m[1])
    assert pr.d_xy_m[0] == pytest.approx(np.sqrt(4 - 1.95**2))
