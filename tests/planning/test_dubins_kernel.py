"""The compiled Dubins kernel's inline sin/cos/atan2 against libm (math)."""

from __future__ import annotations

import math

import numpy as np


def test_inline_sincos_and_atan2_match_libm() -> None:
    from covis.planning._dubins_jit import _atan2, _sincos

    rng = np.random.default_rng(5)
    xs = np.concatenate((rng.uniform(-8.0, 8.0, 1500), rng.uniform(-1e5, 1e5, 300),
                         np.arange(-8, 9) * (math.pi / 4), [0.0, -0.0, 2 * math.pi]))
    for x in xs.tolist():
        s, c = _sincos(x)
        assert abs(s - math.sin(x)) <= 4e-16
        assert abs(c - math.cos(x)) <= 4e-16
    pts = np.vstack((rng.normal(size=(1500, 2)), rng.normal(size=(200, 2)) * 1e-200,
                     [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 1.0],
                      [-1.0, -1.0], [math.tan(math.pi / 8), 1.0]]))
    for y, x in pts.tolist():
        assert abs(_atan2(y, x) - math.atan2(y, x)) <= 6e-16
    # signed zeros count as positive: coincident configurations give angle 0, not -pi
    assert _atan2(-0.0, -0.0) == 0.0
    assert _atan2(-0.0, -1.0) == math.pi
