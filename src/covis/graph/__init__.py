"""covis.graph: the ranging graph, its Laplacian, rigidity and Cramer-Rao bounds.

Submodules load on first use (PEP 562), so ``import covis.graph`` and light users such as
``from covis.graph import RangeMeasurement`` do not import scipy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from covis.graph.connectivity import algebraic_connectivity, is_connected, laplacian
    from covis.graph.crlb import (
        crlb_anchor_free,
        crlb_gauge_fixed,
        fisher_information,
        gauge_frame,
    )
    from covis.graph.generators import random_disk_framework
    from covis.graph.health import HealthAnalyzer, HealthReport
    from covis.graph.measurements import RangeMeasurement, RangingGraph
    from covis.graph.pebble import (
        PebbleGameResult,
        generically_rigid,
        globally_rigid,
        pebble_game,
        redundantly_rigid,
        rigid_components,
    )
    from covis.graph.report import FrameworkReport, analyze_framework
    from covis.graph.rigidity import (
        expected_rank,
        is_infinitesimally_rigid,
        rigidity_eigenvalue,
        rigidity_gram,
        rigidity_matrix,
        rigidity_rank,
        trivial_motions,
    )
    from covis.graph.schedule import RangingSchedule, ScheduleQuality, plan_schedule
    from covis.graph.triconnectivity import is_three_connected

_WHERE = {
    "algebraic_connectivity": "connectivity",
    "is_connected": "connectivity",
    "laplacian": "connectivity",
    "crlb_anchor_free": "crlb",
    "crlb_gauge_fixed": "crlb",
    "fisher_information": "crlb",
    "gauge_frame": "crlb",
    "random_disk_framework": "generators",
    "HealthAnalyzer": "health",
    "HealthReport": "health",
    "RangeMeasurement": "measurements",
    "RangingGraph": "measurements",
    "PebbleGameResult": "pebble",
    "generically_rigid": "pebble",
    "globally_rigid": "pebble",
    "pebble_game": "pebble",
    "redundantly_rigid": "pebble",
    "rigid_components": "pebble",
    "FrameworkReport": "report",
    "analyze_framework": "report",
    "expected_rank": "rigidity",
    "is_infinitesimally_rigid": "rigidity",
    "rigidity_eigenvalue": "rigidity",
    "rigidity_gram": "rigidity",
    "rigidity_matrix": "rigidity",
    "rigidity_rank": "rigidity",
    "trivial_motions": "rigidity",
    "RangingSchedule": "schedule",
    "ScheduleQuality": "schedule",
    "plan_schedule": "schedule",
    "is_three_connected": "triconnectivity",
}

__all__ = [
    "FrameworkReport",
    "HealthAnalyzer",
    "HealthReport",
    "PebbleGameResult",
    "RangeMeasurement",
    "RangingGraph",
    "RangingSchedule",
    "ScheduleQuality",
    "algebraic_connectivity",
    "analyze_framework",
    "crlb_anchor_free",
    "crlb_gauge_fixed",
    "expected_rank",
    "fisher_information",
    "gauge_frame",
    "generically_rigid",
    "globally_rigid",
    "is_connected",
    "is_infinitesimally_rigid",
    "is_three_connected",
    "laplacian",
    "pebble_game",
    "plan_schedule",
    "random_disk_framework",
    "redundantly_rigid",
    "rigid_components",
    "rigidity_eigenvalue",
    "rigidity_gram",
    "rigidity_matrix",
    "rigidity_rank",
    "trivial_motions",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'covis.graph' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"covis.graph.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
