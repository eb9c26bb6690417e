"""The live ``/team/health`` record's ``rigidity_eigenvalue``: empty while the localizer has
computed none (no layout yet), ``0`` for a computed flexible framework, the value else:
the same field as ``rigidity.csv`` and the demo's MCAP health record."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest

from covis.localization.types import HealthRecord, LocalizationResult, LocalizerState
from covis.mission.messages import MissionOutput, MissionPhase, SensorRequest
from covis.runtime.convert import health_fields
from covis.runtime.nodes import TeamNode


def _output(n_nodes: int, n_edges: int, lam: float, positions: dict[str, np.ndarray]
            ) -> MissionOutput:
    health = HealthRecord(t_s=1.0, n_nodes=n_nodes, n_edges=n_edges, connected=n_edges > 0,
                          algebraic_connectivity=0.0, rigidity_eigenvalue=lam,
                          infinitesimally_rigid=lam > 0.0,
                          state=LocalizerState.WAIT_CONNECTED, crlb_rmse_m=None)
    loc = LocalizationResult(t_s=1.0, state=health.state, health=health,
                             positions_xy=positions, poses={}, orientation_rad=None,
                             mirrored=None)
    return MissionOutput(t_s=1.0, phase=MissionPhase.LOCALIZE, localization=loc,
                         localization_raw=loc, mav_commands={}, ugv_commands={},
                         request=SensorRequest())


def _team_fields(out: MissionOutput) -> dict[str, str]:
    """``TeamNode._health`` of ``out`` on a node that holds only what the record reads."""
    node = SimpleNamespace(
        name="team-a", error=None, term=1, _sending=threading.Event(),
        layout=SimpleNamespace(ids=("ugv0", "mav0", "mav1")),
        source=SimpleNamespace(dropped=dict, stats=SimpleNamespace(skipped=0)))
    msg = TeamNode._health(node, out, 0, (), "OK")   # type: ignore[arg-type]
    team, robots = health_fields(msg)
    assert set(robots) == {"ugv0", "mav0", "mav1"}
    return team


TRIANGLE = {"ugv0": np.array([0.0, 0.0]), "mav0": np.array([3.0, 0.0]),
            "mav1": np.array([0.0, 4.0])}


@pytest.mark.parametrize(("n_nodes", "n_edges", "lam", "positions", "expected"), [
    (0, 0, 0.0, {}, ""),               # first epochs: no node, no pair, nothing computed
    (3, 2, 0.0, {}, ""),               # pairs but no layout yet: the 0 is no eigenvalue
    (3, 2, 0.0, TRIANGLE, "0"),        # a layout of a path of 2 edges: computed, flexible
    (3, 3, 0.25, TRIANGLE, "0.25"),    # a rigid triangle
])
def test_rigidity_eigenvalue_is_empty_until_computed(
        n_nodes: int, n_edges: int, lam: float, positions: dict[str, np.ndarray],
        expected: str) -> None:
    assert _team_fields(_output(n_nodes, n_edges, lam, positions))["rigidity_eigenvalue"] \
        == expected
