"""The localizer's per-epoch graph health comes from one incremental HealthAnalyzer; every
value it reports equals the library function's on the same inputs (1e-9 relative)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import pytest

import covis.graph as g
import covis.localization.gauge_estimate as stage
from covis.graph import RangeMeasurement
from covis.graph.health import HealthAnalyzer
from covis.localization import CollaborativeLocalizer, LocalizationEpoch, LocalizerConfig

NODES = ("a", "b", "c", "d", "e", "f", "h")


class _Recording(HealthAnalyzer):
    """Records every call (arguments copied) and what the analyzer answered."""

    calls: ClassVar[list[tuple[str, tuple[Any, ...], Any]]] = []

    def _rec(self, name: str, args: tuple[Any, ...], out: Any) -> Any:
        _Recording.calls.append((name, tuple(a if isinstance(a, int) else np.array(a, copy=True)
                                             for a in args), out))
        return out

    def is_connected(self, n_nodes: int, edges: Any) -> bool:
        return bool(self._rec("is_connected", (n_nodes, edges),
                              super().is_connected(n_nodes, edges)))

    def algebraic_connectivity(self, n_nodes: int, edges: Any) -> float:
        return float(self._rec("algebraic_connectivity", (n_nodes, edges),
                               super().algebraic_connectivity(n_nodes, edges)))

    def generically_rigid(self, n_nodes: int, edges: Any) -> bool:
        return bool(self._rec("generically_rigid", (n_nodes, edges),
                              super().generically_rigid(n_nodes, edges)))

    def rigidity_eigenvalue(self, positions: Any, edges: Any) -> float:
        return float(self._rec("rigidity_eigenvalue", (positions, edges),
                               super().rigidity_eigenvalue(positions, edges)))

    def is_infinitesimally_rigid(self, positions: Any, edges: Any) -> bool:
        return bool(self._rec("is_infinitesimally_rigid", (positions, edges),
                              super().is_infinitesimally_rigid(positions, edges)))

    def crlb_anchor_free(self, positions: Any, edges: Any, sigmas_m: Any) -> Any:
        return self._rec("crlb_anchor_free", (positions, edges, sigmas_m),
                         super().crlb_anchor_free(positions, edges, sigmas_m))


def _truth(t: float) -> dict[str, np.ndarray]:
    p = {"a": np.array([0.0, 0.0]), "b": np.array([6.0, 1.0]), "c": np.array([2.0, 6.0]),
         "d": np.array([8.0, 7.0]), "e": np.array([4.0, -2.0])}
    p["f"] = np.array([3 + 2 * math.cos(0.3 * t), 3 + 2 * math.sin(0.3 * t)])
    p["h"] = np.array([5 + 0.4 * t, 2.0])
    return p


def test_localizer_health_equals_library_functions(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(stage, "HealthAnalyzer", _Recording)
    _Recording.calls = []
    loc = CollaborativeLocalizer(NODES, "a", "b", ugvs=("h",), mavs=(), config=
                                 LocalizerConfig.model_validate({"bias": {"mode": "none"}}))
    rng = np.random.default_rng(3)
    pairs = [(x, y) for i, x in enumerate(NODES) for y in NODES[i + 1:]]
    for k in range(60):
        t = 0.1 * k
        p = _truth(t)
        use = [e for e in pairs if not (20 <= k < 35 and "h" in e)]   # h goes silent a while
        if k < 3:
            use = use[: 4 + 3 * k]                                   # the graph fills in
        ranges = tuple(RangeMeasurement(x, y, float(np.linalg.norm(p[x] - p[y])
                                                    + rng.normal(0, 0.05)), t_s=t)
                       for x, y in use)
        loc.step(LocalizationEpoch(t, ranges, {}, {}))
    names = {c[0] for c in _Recording.calls}
    assert names == {"is_connected", "algebraic_connectivity", "generically_rigid",
                     "rigidity_eigenvalue", "is_infinitesimally_rigid", "crlb_anchor_free"}
    lib = {"is_connected": g.is_connected, "algebraic_connectivity": g.algebraic_connectivity,
           "generically_rigid": g.generically_rigid, "rigidity_eigenvalue": g.rigidity_eigenvalue,
           "is_infinitesimally_rigid": g.is_infinitesimally_rigid,
           "crlb_anchor_free": g.crlb_anchor_free}
    edge_sets = set()
    for name, args, out in _Recording.calls:
        want = lib[name](*args)
        edge_sets.add(np.asarray(args[1]).tobytes())
        if isinstance(want, bool | np.bool_):
            assert bool(out) == bool(want), name
        else:
            np.testing.assert_allclose(out, want, rtol=1e-9, atol=1e-12, err_msg=name)
    assert len(edge_sets) >= 3   # the edge set changed along the run (caches exercised)
