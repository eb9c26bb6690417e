"""The one error family of covis: every user-facing failure is a ``CovisError``.

Library code raises these with a message a user can act on (which file, which field,
which value); only the CLI turns them into a one-line message and exit status 2.
"""

from __future__ import annotations

__all__ = [
    "CovisError",
    "EvaluationError",
    "GraphError",
    "InputError",
    "LocalizationError",
    "PlanningError",
    "ReconstructionError",
    "SimulationError",
]


class CovisError(Exception):
    """Base class of all errors covis raises on purpose."""


class InputError(CovisError):
    """Bad user input: a file, a field or a value that cannot be used.

    ``source`` names the file (or stream), ``field`` the offending key or item.
    """

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.source = source
        self.field = field
        parts = [p for p in (source, field) if p]
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class EvaluationError(CovisError):
    """Scoring against ground truth cannot be done with the given estimates and truth."""


class GraphError(CovisError):
    """An invalid ranging graph or framework (unknown node, self-loop, bad coordinates)."""


class LocalizationError(CovisError):
    """Collaborative localization cannot proceed with the given data."""


class PlanningError(CovisError):
    """A planning instance or scenario that cannot be planned as asked."""


class ReconstructionError(CovisError):
    """Scene reconstruction input that cannot be used (empty cloud, bad intrinsics...)."""


class SimulationError(CovisError):
    """An invalid simulated scenario."""
