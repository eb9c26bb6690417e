"""Lazy re-exports: a package names its public objects without importing their modules.

``import covis`` and ``covis --help`` stay fast although ``covis`` re-exports the
localizer, the mission and the planner: a name's module is imported on first access
(PEP 562 module ``__getattr__``) and the object is cached in the package namespace.
Packages also import the same names under ``typing.TYPE_CHECKING`` so that type
checkers and IDEs see the real types.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, namespace: dict[str, Any], exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package`` re-exporting ``exports``.

    ``exports`` maps each public name to the module that defines it (absolute, e.g.
    ``"covis.mission"``). ``namespace`` is the package's ``globals()``: a resolved name
    is stored there, so later lookups do not come back to ``__getattr__``.
    """

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
