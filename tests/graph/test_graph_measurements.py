"""RangingGraph construction and its errors."""

from __future__ import annotations

import numpy as np
import pytest

from covis.errors import GraphError
from covis.graph import RangeMeasurement, RangingGraph


def test_from_measurements_orders_and_canonicalises() -> None:
    ms = [
        RangeMeasurement("b", "a", 1.5, 0.1),
        RangeMeasurement("b", "c", 2.0, 0.2, t_s=3.0),
    ]
    g = RangingGraph.from_measurements(ms)
    assert g.nodes == ("b", "a", "c")
    assert g.n_nodes == 3 and g.n_edges == 2
    np.testing.assert_array_equal(g.edges, [[0, 1], [0, 2]])
    assert g.edges.dtype == np.int64
    np.testing.assert_array_equal(g.ranges_m, [1.5, 2.0])
    assert g.sigmas_m is not None
    np.testing.assert_array_equal(g.sigmas_m, [0.1, 0.2])
    assert g.index("c") == 2
    with pytest.raises(GraphError, match="unknown node 'z'"):
        g.index("z")


def test_given_nodes_and_missing_sigma() -> None:
    ms = [RangeMeasurement("c", "a", 1.0), RangeMeasurement("a", "b", 2.0, 0.1)]
    g = RangingGraph.from_measurements(ms, nodes=["a", "b", "c", "d"])
    assert g.nodes == ("a", "b", "c", "d")
    np.testing.assert_array_equal(g.edges, [[0, 2], [0, 1]])
    assert g.sigmas_m is None
    empty = RangingGraph.from_measurements([], nodes=["x"])
    assert empty.n_edges == 0 and empty.edges.shape == (0, 2)


@pytest.mark.parametrize(
    ("ms", "nodes", "match"),
    [
        ([RangeMeasurement("a", "a", 1.0)], None, "self-loop on node 'a'"),
        (
            [RangeMeasurement("a", "b", 1.0), RangeMeasurement("b", "a", 1.1)],
            None,
            r"duplicates the pair \('b', 'a'\)",
        ),
        ([RangeMeasurement("a", "q", 1.0)], ["a", "b"], "unknown node 'q'"),
        ([RangeMeasurement("a", "b", float("nan"))], None, "invalid range_m"),
        ([RangeMeasurement("a", "b", float("inf"))], None, "invalid range_m"),
        ([RangeMeasurement("a", "b", -1.0)], None, "invalid range_m"),
        ([RangeMeasurement("a", "b", 1.0, 0.0)], None, "invalid sigma_m"),
        ([RangeMeasurement("a", "b", 1.0)], ["a", "b", "a"], "duplicate node id"),
    ],
)
def test_errors(ms: list[RangeMeasurement], nodes: list[str] | None, match: str) -> None:
    with pytest.raises(GraphError, match=match):
        RangingGraph.from_measurements(ms, nodes=nodes)
