"""covis.rotations against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.rotations import quat_mul_wxyz, wxyz_to_matrix, wxyz_to_yaw, yaw_to_wxyz


@pytest.mark.parametrize("yaw", [-3.0, -1.2, 0.0, 0.4, 1.5707963, 3.1])
def test_yaw_roundtrip_and_matrix_is_rz(yaw: float) -> None:
    q = yaw_to_wxyz(yaw)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert wxyz_to_yaw(q) == pytest.approx(yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    np.testing.assert_allclose(wxyz_to_matrix(q), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-12)
    # scale-free: a non-unit quaternion gives the same rotation
    assert wxyz_to_yaw(3.0 * q) == pytest.approx(yaw)


def test_product_composes_rotations() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=4), rng.normal(size=4)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        np.testing.assert_allclose(wxyz_to_matrix(quat_mul_wxyz(a, b)),
                                   wxyz_to_matrix(a) @ wxyz_to_matrix(b), atol=1e-12)
    assert wxyz_to_yaw(quat_mul_wxyz(yaw_to_wxyz(0.3), yaw_to_wxyz(0.5))) == pytest.approx(0.8)


def test_wrap_angle_matches_repeated_turns_and_keeps_the_type() -> None:
    from covis.rotations import wrap_angle

    rng = np.random.default_rng(3)
    for a in rng.uniform(-40.0, 40.0, 200):
        b = float(a)
        while b >= math.pi:        # the brute-force definition: whole turns off
            b -= 2 * math.pi
        while b < -math.pi:
            b += 2 * math.pi
        w = wrap_angle(float(a))
        assert isinstance(w, float) and -math.pi <= w < math.pi
        assert abs(w - b) < 1e-12
    arr = rng.uniform(-40.0, 40.0, 50)
    out = wrap_angle(arr)
    assert isinstance(out, np.ndarray) and out.shape == arr.shape
    np.testing.assert_allclose(out, [wrap_angle(float(x)) for x in arr], atol=0, rtol=0)
    assert wrap_angle(math.pi) == -math.pi and wrap_angle(-math.pi) == -math.pi
