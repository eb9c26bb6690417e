"""covis: collaborative localization (UWB + VIO + lidar) and LoS/FoV-constrained
collaborative scene reconstruction for heterogeneous UGV + MAV teams.

The public surface (imported lazily: ``import covis`` loads only the error classes):

- ``CollaborativeLocalizer``, ``LocalizerConfig``, ``LocalizationEpoch``,
  ``RangeMeasurement``: Algorithm 1 on your own ranges (``covis.localization``,
  ``covis.graph``);
- ``Mission``, ``MissionConfig``: Algorithms 1 and 2 as one streaming component
  (``covis.mission``);
- ``solve_dtspn``: Dubins TSP with disk neighbourhoods (``covis.planning``);
- ``CovisError`` and one subclass per package (``covis.errors``).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from covis._lazy import lazy_exports
from covis.errors import (
    CovisError,
    GraphError,
    InputError,
    LocalizationError,
    PlanningError,
    ReconstructionError,
    SimulationError,
)

if TYPE_CHECKING:
    from covis.graph import RangeMeasurement
    from covis.localization import CollaborativeLocalizer, LocalizationEpoch, LocalizerConfig
    from covis.mission import Mission, MissionConfig
    from covis.planning import solve_dtspn

__version__ = "0.1.0"

__all__ = [
    "CollaborativeLocalizer",
    "CovisError",
    "GraphError",
    "InputError",
    "LocalizationEpoch",
    "LocalizationError",
    "LocalizerConfig",
    "Mission",
    "MissionConfig",
    "PlanningError",
    "RangeMeasurement",
    "ReconstructionError",
    "SimulationError",
    "__version__",
    "solve_dtspn",
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), {
    "CollaborativeLocalizer": "covis.localization",
    "LocalizationEpoch": "covis.localization",
    "LocalizerConfig": "covis.localization",
    "RangeMeasurement": "covis.graph",
    "Mission": "covis.mission",
    "MissionConfig": "covis.mission",
    "solve_dtspn": "covis.planning",
})

# Logging belongs to the application: the library only installs a NullHandler.
logging.getLogger(__name__).addHandler(logging.NullHandler())
