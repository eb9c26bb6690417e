"""covis.graph: the ranging graph, its Laplacian, rigidity and Cramer-Rao bounds."""

from covis.graph.connectivity import algebraic_connectivity, is_connected, laplacian
from covis.graph.crlb import crlb_anchor_free, crlb_gauge_fixed, fisher_information, gauge_frame
from covis.graph.generators import random_disk_framework
from covis.graph.health import HealthAnalyzer, HealthReport
from covis.graph.measurements import RangeMeasurement, RangingGraph
from covis.graph.pebble import (
    PebbleGameResult,
    generically_rigid,
    globally_rigid,
    is_three_connected,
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

__all__ = [
    "FrameworkReport",
    "HealthAnalyzer",
    "HealthReport",
    "PebbleGameResult",
    "RangeMeasurement",
    "RangingGraph",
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
    "random_disk_framework",
    "redundantly_rigid",
    "rigid_components",
    "rigidity_eigenvalue",
    "rigidity_gram",
    "rigidity_matrix",
    "rigidity_rank",
    "trivial_motions",
]
