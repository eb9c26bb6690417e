"""Fixtures shared by the graph tests."""

from __future__ import annotations

import pytest


@pytest.fixture(params=["numpy", "sparse-lu"])
def eigen_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Forces the sparse eigenvalues onto the NumPy block-tridiagonal path or onto the
    sparse LU and ARPACK, whichever modules the test process happens to hold."""
    import covis.graph._tridiag as tridiag

    forced = request.param == "numpy"
    monkeypatch.setattr(tridiag, "numpy_path",
                        lambda n: forced and n <= tridiag.EIGEN_MAX_NODES)
    return str(request.param)
