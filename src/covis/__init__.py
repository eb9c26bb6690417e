"""covis: collaborative localization (UWB + VIO + lidar) and LoS/FoV-constrained
collaborative scene reconstruction for heterogeneous UGV + MAV teams."""

from __future__ import annotations

import logging

from covis.errors import (
    CovisError,
    GraphError,
    InputError,
    LocalizationError,
    PlanningError,
    ReconstructionError,
    SimulationError,
)

__version__ = "0.1.0"

__all__ = [
    "CovisError",
    "GraphError",
    "InputError",
    "LocalizationError",
    "PlanningError",
    "ReconstructionError",
    "SimulationError",
    "__version__",
]

# Logging belongs to the application: the library only installs a NullHandler.
logging.getLogger(__name__).addHandler(logging.NullHandler())
