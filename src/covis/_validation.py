"""Unknown keys in a config or scenario file: one error naming the key and the file.

Every pydantic config and scenario of covis forbids unknown keys (``extra="forbid"``):
a typo such as ``range_sigma:`` for ``range_sigma_m:`` must not be silently ignored.
The loaders report pydantic's errors through :func:`unknown_key_error` first, so the
message names the misspelt key (with the closest known key) rather than, say, the
required field the typo left missing.
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, ValidationError

from covis.errors import InputError

__all__ = ["dotted", "first_error", "known_keys", "unknown_key_error"]


def dotted(loc: Sequence[int | str]) -> str:
    """``("nodes", "1", "truth")`` -> ``nodes.1.truth``; ``("ugvs", 0, "x")`` -> ``ugvs[0].x``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def first_error(exc: ValidationError) -> Any:
    """The error to report: an unknown key before anything else (it is usually the cause)."""
    errors = exc.errors()
    for err in errors:
        if err.get("type") == "extra_forbidden":
            return err
    return errors[0]


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """Pydantic models an annotation can hold directly (``X``, ``X | None``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return [m for a in typing.get_args(annotation) for m in _models_in(a)]
    return []


def _step(annotation: Any, part: int | str) -> Any:
    """The annotation one ``loc`` step further down (into a model, tuple, list or dict)."""
    for model in _models_in(annotation):
        for name, info in model.model_fields.items():
            if part in (name, info.alias):
                return info.annotation
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        for a in args:
            if a is not type(None):
                return _step(a, part)
    if origin in (tuple, list) and args:
        return args[0]
    if origin is dict and len(args) == 2:
        return args[1]
    return None


def known_keys(model: type[BaseModel], loc: Sequence[int | str]) -> list[str]:
    """The keys allowed at ``loc`` (the location of the mapping) in ``model``."""
    annotation: Any = model
    for part in loc:
        annotation = _step(annotation, part)
        if annotation is None:
            return []
    keys: list[str] = []
    for m in _models_in(annotation):
        keys += [info.alias or name for name, info in m.model_fields.items()]
    return keys


def unknown_key_error(
    err: Any, model: type[BaseModel], *, source: str | None
) -> InputError | None:
    """An ``InputError`` for pydantic's ``extra_forbidden`` error, else ``None``.

    ``covis: error: cfg.yaml: localizer.smoothing.range_sigma: unknown key (did you mean
    'range_sigma_m'?)``.
    """
    if err.get("type") != "extra_forbidden":
        return None
    loc = tuple(err["loc"])
    key = str(loc[-1])
    known = known_keys(model, loc[:-1])
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    if close:
        hint = f" (did you mean {close[0]!r}?)"
    elif known:
        shown = ", ".join(known[:12]) + (", ..." if len(known) > 12 else "")
        hint = f" (known keys: {shown})"
    else:
        hint = ""
    return InputError(f"unknown key{hint}", source=source, field=dotted(loc))
