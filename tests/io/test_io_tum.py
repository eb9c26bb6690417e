"""TUM trajectory write -> read roundtrip and malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from covis.errors import InputError
from covis.io.tum import read_tum, write_tum


def test_tum_roundtrip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 100, 20)) + 1.7e9
    p = rng.normal(size=(20, 3))
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    write_tum(tmp_path / "a.tum", t, p, q)
    t2, p2, q2 = read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(t2, t, atol=1e-6)
    np.testing.assert_allclose(p2, p, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(q2, q, rtol=1e-8, atol=1e-8)
    # TUM order on disk: t x y z qx qy qz qw
    first = (tmp_path / "a.tum").read_text().splitlines()[0].split()
    assert float(first[7]) == pytest.approx(q[0, 0], abs=1e-8)
    assert float(first[4]) == pytest.approx(q[0, 1], abs=1e-8)


def test_tum_bad_lines(tmp_path: Path) -> None:
    f = tmp_path / "bad.tum"
    f.write_text("# comment\n1 2 3\n")
    with pytest.raises(InputError, match="line 2"):
        read_tum(f)
    f.write_text("1 2 3 4 5 6 7 x\n")
    with pytest.raises(InputError, match="not a number"):
        read_tum(f)
    with pytest.raises(InputError, match="differ in length"):
        write_tum(tmp_path / "c.tum", np.zeros(2), np.zeros((3, 3)), np.zeros((2, 4)))
