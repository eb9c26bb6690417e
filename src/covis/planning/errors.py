"""Errors of the planning package (all ``PlanningError``, a ``CovisError``)."""

from __future__ import annotations

from covis.errors import PlanningError

__all__ = ["PlanningError", "UnreachableRegionError"]


class UnreachableRegionError(PlanningError):
    """No admissible path reaches a neighbourhood; ``region`` is its index in the
    scenario's ``neighborhoods`` list (so a caller can drop it and plan again)."""

    def __init__(self, message: str, *, region: int) -> None:
        super().__init__(message)
        self.region = int(region)
