"""A YAML config file read into a validated pydantic model, errors as one ``InputError``.

Every config loader reads the same way: the file must exist, be text, parse as YAML and hold
a mapping (:func:`read_yaml_mapping`; text read elsewhere: :func:`yaml_mapping`), a key given
twice in one mapping being an error (:func:`safe_load_unique`: every YAML covis reads goes
through it); validation errors report an unknown key first, with the closest known key, else
the first error with its field and value (:func:`validation_input_error`). Loaders add their
own cross-field checks after :func:`load_config`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from covis._validation import dotted, first_error, unknown_key_error
from covis.errors import InputError

__all__ = ["load_config", "read_yaml_mapping", "safe_load_unique", "validation_input_error",
           "yaml_kind", "yaml_mapping"]

M = TypeVar("M", bound=BaseModel)


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key: object, first_line: int, line: int) -> None:
        super().__init__(f"duplicate key {key!r} (line {line}; first given on line "
                         f"{first_line})")


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping (PyYAML keeps the
    last one silently: ``origin: 1`` then ``origin: 2`` would read as 2)."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            first = seen.setdefault(key, key_node.start_mark.line + 1)
        except TypeError:       # an unhashable key: construct_mapping reports it
            continue
        if first != key_node.start_mark.line + 1:
            raise _DuplicateKey(key, first, key_node.start_mark.line + 1)
    return loader.construct_mapping(node, deep=True)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                                 _unique_mapping)


def safe_load_unique(text: str, *, source: str | None) -> Any:
    """``yaml.safe_load`` of a config's text; a key given twice in one mapping and invalid
    YAML are ``InputError`` naming ``source`` (and the lines)."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)   # a SafeLoader subclass
    except _DuplicateKey as exc:
        raise InputError(str(exc), source=source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "parse error"
        problem = getattr(exc, "problem", None)
        column = f" (column {mark.column + 1})" if mark is not None else ""
        detail = f": {' '.join(str(problem).split())}{column}" if problem else ""
        raise InputError(f"invalid YAML ({where}){detail}", source=source) from None


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """The top-level mapping of a YAML file (an empty file, a key given twice are errors)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("config file not found", source=str(path)) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a config file", source=str(path)) from None
    except UnicodeDecodeError:
        raise InputError("not a text file", source=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", source=str(path)) from None
    return yaml_mapping(text, source=str(path))


def yaml_mapping(text: str, *, source: str | None) -> dict[str, Any]:
    """The top-level mapping of a YAML document (:func:`safe_load_unique`); an empty
    document or one that holds something else is an ``InputError`` naming ``source``."""
    raw = safe_load_unique(text, source=source)
    if raw is None:
        raise InputError("the file is empty: expected a mapping at the top level",
                         source=source)
    if not isinstance(raw, dict):
        raise InputError(f"expected a mapping at the top level, got a {yaml_kind(raw)}",
                         source=source)
    return raw


def yaml_kind(value: object) -> str:
    """What a YAML document holds instead of a mapping, as a user wrote it."""
    if isinstance(value, list):
        return "list"
    if isinstance(value, str):
        return "string"
    if isinstance(value, bool):
        return "boolean"
    return "number" if isinstance(value, int | float) else type(value).__name__


def validation_input_error(exc: ValidationError, model: type[BaseModel], *,
                           source: str | None) -> InputError:
    """pydantic's error as covis reports it: ``FILE: FIELD: message (value ...)``."""
    err = first_error(exc)
    unknown = unknown_key_error(err, model, source=source)
    if unknown is not None:
        return unknown
    msg = str(err["msg"]).removeprefix("Value error, ")
    loc = tuple(err["loc"])
    if err.get("type") == "missing" and loc and isinstance(loc[-1], int):
        # a fixed-length list (e.g. [x, y, z]) given too short: name the list, not the item
        return InputError(f"too few values: item {loc[-1] + 1} is missing "
                          f"(value {err.get('input')!r})", source=source,
                          field=dotted(loc[:-1]) or "(root)")
    return InputError(f"{msg} (value {err.get('input')!r})", source=source,
                      field=dotted(loc) or "(root)")


def load_config(model: type[M], path: Path) -> M:
    """Read ``path`` and validate it as ``model``; one ``InputError`` naming file and field."""
    raw = read_yaml_mapping(path)
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        raise validation_input_error(exc, model, source=str(Path(path))) from None
