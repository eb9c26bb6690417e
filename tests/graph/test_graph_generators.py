"""random_disk_framework: seeded, rigid as promised, degree respected."""

from __future__ import annotations

import numpy as np
import pytest

from covis.errors import GraphError
from covis.graph import expected_rank, random_disk_framework, rigidity_matrix


@pytest.mark.parametrize("n", [4, 10, 30])
def test_framework_is_rigid_and_seeded(n: int) -> None:
    p, e = random_disk_framework(np.random.default_rng(n), n)
    assert p.shape == (n, 2) and np.all((p >= 0) & (p <= 20.0))
    assert np.all(e[:, 0] < e[:, 1]) and len({tuple(r) for r in e}) == len(e)
    # infinitesimal rigidity by an independent dense SVD rank
    s = np.linalg.svd(rigidity_matrix(p, e, unit=True).toarray(), compute_uv=False)
    assert int(np.sum(s > 1e-9 * s[0])) == expected_rank(n, 2)
    deg = np.bincount(e.ravel(), minlength=n)
    assert deg.min() >= min(6, n - 1)
    p2, e2 = random_disk_framework(np.random.default_rng(n), n)
    np.testing.assert_array_equal(p, p2)
    np.testing.assert_array_equal(e, e2)


def test_too_few_nodes_is_an_error() -> None:
    with pytest.raises(GraphError):
        random_disk_framework(np.random.default_rng(0), 2)
