"""`covis rigidity FILE.json` without typer: the input reader, the JSON document, a fast start.

:func:`covis.cli.main` runs ``covis rigidity FILE`` (one path, no options) through
:func:`run_file` directly: the command needs neither typer nor pydantic (together about
0.3 s of start-up on this machine), so the plain form starts in numpy's import time. Any
other form (``--help``, options, a missing argument) goes through the typer command in
:mod:`covis.cli.rigidity`, which reads and prints with the same functions.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from covis.errors import CovisError, InputError

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

__all__ = ["MAX_COORDINATE", "FrameworkFile", "load_framework", "rigidity_document", "run_file"]

MAX_COORDINATE = 1e9
"""As :data:`covis.cli._errors.MAX_COORDINATE` (that module imports typer; a test checks
that the two agree)."""

EXIT_USER_ERROR = 2


@dataclass(frozen=True)
class FrameworkFile:
    """A parsed rigidity input file."""

    nodes: tuple[str, ...]
    positions: npt.NDArray[np.float64]
    edges: npt.NDArray[np.int64]
    sigmas_m: npt.NDArray[np.float64] | None


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _positive(value: Any, src: str, fld: str) -> float:
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        raise InputError(f"must be a finite number > 0, got {value!r}", source=src, field=fld)
    return float(value)


class _DuplicateKey(Exception):
    pass


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


FRAMEWORK_KEYS = ("dim", "positions", "edges", "sigma_m", "sigmas_m")
"""The top-level keys of a framework file; any other key is an error."""


def load_framework(path: Path) -> FrameworkFile:
    """Read and validate a framework JSON file; InputError names file, field and value."""
    import numpy as np

    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("file not found", source=src) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a framework (JSON) file", source=src) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text (UTF-8 JSON) file: byte {exc.object[exc.start]:#04x} at "
                         f"offset {exc.start}", source=src) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc}", source=src) from None
    if not text.strip():
        raise InputError("the file is empty: expected a JSON object", source=src)
    try:
        doc = json.loads(text, object_pairs_hook=_unique_keys)
    except _DuplicateKey as exc:
        raise InputError(f"key {exc.args[0]!r} appears twice in one object", source=src) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}",
                         source=src) from None
    if not isinstance(doc, dict):
        raise InputError(f"top level must be a JSON object, got {type(doc).__name__}", source=src)
    unknown = [k for k in doc if k not in FRAMEWORK_KEYS]
    if unknown:
        raise InputError(f"unknown key (expected one of {', '.join(FRAMEWORK_KEYS)})",
                         source=src, field=unknown[0])

    dim = doc.get("dim")
    if dim is None:
        raise InputError("missing (2 or 3)", source=src, field="dim")
    if not _is_number(dim) or dim not in (2, 3):
        raise InputError(f"must be 2 or 3, got {dim!r}", source=src, field="dim")
    dim = int(dim)

    pos = doc.get("positions")
    if not isinstance(pos, dict) or not pos:
        raise InputError("must be a non-empty object {id: [x, y(, z)]}", source=src,
                         field="positions")
    nodes = tuple(pos)
    positions = np.zeros((len(nodes), dim))
    for i, node in enumerate(nodes):
        xy = pos[node]
        fld = f"positions.{node}"
        if not isinstance(xy, list) or len(xy) != dim:
            raise InputError(f"must be a list of {dim} numbers (dim {dim}), got {xy!r}",
                             source=src, field=fld)
        for c in xy:
            if not _is_number(c):
                raise InputError(f"coordinate {c!r} is not a number", source=src, field=fld)
            if not math.isfinite(c):
                raise InputError(f"coordinate {c!r} is not finite", source=src, field=fld)
            if abs(c) > MAX_COORDINATE:
                raise InputError(f"coordinate {c!r} is beyond {MAX_COORDINATE:g} in magnitude "
                                 "(squared distances would overflow or lose all precision)",
                                 source=src, field=fld)
        positions[i] = xy

    raw_edges = doc.get("edges", [])
    if not isinstance(raw_edges, list):
        raise InputError(f"must be a list of [id, id] pairs, got {raw_edges!r}", source=src,
                         field="edges")
    index = {n: i for i, n in enumerate(nodes)}
    edges = np.zeros((len(raw_edges), 2), dtype=np.int64)
    seen: dict[tuple[int, int], int] = {}
    for k, pair in enumerate(raw_edges):
        fld = f"edges[{k}]"
        if not isinstance(pair, list) or len(pair) != 2 or not all(isinstance(x, str) for x in pair):
            raise InputError(f"must be a pair of node ids, got {pair!r}", source=src, field=fld)
        for end in pair:
            if end not in index:
                raise InputError(f"unknown node {end!r} (not in positions)", source=src, field=fld)
        a, b = pair
        if a == b:
            raise InputError(f"self-loop on node {a!r}", source=src, field=fld)
        key = (min(index[a], index[b]), max(index[a], index[b]))
        if key in seen:
            raise InputError(f"duplicate edge ({a!r}, {b!r}), first given as edges[{seen[key]}]",
                             source=src, field=fld)
        seen[key] = k
        edges[k] = (index[a], index[b])

    if "sigma_m" in doc and "sigmas_m" in doc:
        raise InputError("give either sigma_m or sigmas_m, not both", source=src, field="sigmas_m")
    sigmas: npt.NDArray[np.float64] | None = None
    if doc.get("sigma_m") is not None:
        sigmas = np.full(len(edges), _positive(doc["sigma_m"], src, "sigma_m"))
    elif doc.get("sigmas_m") is not None:
        raw = doc["sigmas_m"]
        if not isinstance(raw, list):
            raise InputError(f"must be a list of numbers, got {raw!r}", source=src,
                             field="sigmas_m")
        if len(raw) != len(edges):
            raise InputError(f"has {len(raw)} entries for {len(edges)} edges", source=src,
                             field="sigmas_m")
        sigmas = np.array([_positive(s, src, f"sigmas_m[{k}]") for k, s in enumerate(raw)])
    if sigmas is not None and len(edges):
        same = np.flatnonzero(np.all(positions[edges[:, 0]] == positions[edges[:, 1]], axis=1))
        if same.size:
            k = int(same[0])
            a, b = raw_edges[k]
            raise InputError(f"nodes {a!r} and {b!r} share one position, so the range direction "
                             "and the Cramer-Rao bound are undefined", source=src,
                             field=f"edges[{k}]")
    return FrameworkFile(nodes=nodes, positions=positions, edges=edges, sigmas_m=sigmas)


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


_NUMPY_UNUSED_BY_SCIPY = ("f2py", "testing", "ma", "polynomial", "char", "rec", "ctypeslib",
                          "strings")
"""NumPy submodules that scipy's vendored array-API namespace imports only because it copies
every public NumPy name (``from numpy import *`` and ``dir(numpy)``); none is an array-API
name and none is used by the analysis (together about a third of scipy's import time)."""


def _import_scipy_lean() -> None:
    """Import scipy (sparse, its linalg and csgraph) without the NumPy submodules above.

    NumPy's ``__all__`` and ``__dir__`` leave those names out while scipy first imports,
    and are restored right after; the submodules stay importable as usual (``numpy.ma``
    still imports on first use). Nothing happens when scipy is already imported.
    """
    import sys

    if "scipy.sparse" in sys.modules:
        return
    import numpy

    names_all = numpy.__all__
    dir_fn = getattr(numpy, "__dir__", None)
    skip = {n for n in _NUMPY_UNUSED_BY_SCIPY if f"numpy.{n}" not in sys.modules}
    try:
        numpy.__all__ = [n for n in names_all if n not in skip]
        if dir_fn is not None:
            numpy.__dir__ = lambda: [n for n in dir_fn() if n not in skip]  # type: ignore[method-assign]
        import scipy.sparse
        import scipy.sparse.csgraph
        import scipy.sparse.linalg  # noqa: F401
    finally:
        numpy.__all__ = names_all
        if dir_fn is not None:
            numpy.__dir__ = dir_fn  # type: ignore[method-assign]


def rigidity_document(fw: FrameworkFile) -> dict[str, Any]:
    """The JSON object `covis rigidity` prints for one framework."""
    import numpy as np

    from covis.graph._tridiag import EIGEN_MAX_NODES

    if fw.positions.shape[0] > EIGEN_MAX_NODES:
        _import_scipy_lean()  # beyond the NumPy-only sizes the eigenvalues need scipy
    from covis.graph.report import analyze_framework

    rep = analyze_framework(fw.positions, fw.edges, sigmas_m=fw.sigmas_m, nodes=fw.nodes)
    crlb: dict[str, float | None] | None = None
    total: float | None = None
    if rep.crlb_rmse_m is not None and np.isfinite(rep.crlb_rmse_m).all():
        crlb = {n: float(v) for n, v in zip(rep.nodes, rep.crlb_rmse_m, strict=True)}
        total = float(np.sqrt(np.sum(rep.crlb_rmse_m**2)))
    return {
        "dim": rep.dim,
        "n_nodes": rep.n_nodes,
        "n_edges": rep.n_edges,
        "connected": rep.connected,
        "algebraic_connectivity": rep.algebraic_connectivity,
        "rank": rep.rank,
        "expected_rank": rep.expected_rank,
        "infinitesimally_rigid": rep.infinitesimally_rigid,
        "rigidity_eigenvalue": (None if rep.rigidity_eigenvalue is None
                                else _finite_or_none(rep.rigidity_eigenvalue)),
        "generically_rigid": rep.generically_rigid,
        "redundantly_rigid": rep.redundantly_rigid,
        "globally_rigid": rep.globally_rigid,
        "three_connected": rep.three_connected,
        "rigid_components": rep.rigid_component_ids(),
        "crlb_rmse_m": crlb,
        "crlb_total_rmse_m": total,
        "crlb_skipped": rep.crlb_skipped,
    }


def dumps(doc: dict[str, Any]) -> str:
    """The printed form (as :func:`covis.cli._common.print_json`)."""
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def run_file(file: str) -> int:
    """`covis rigidity FILE` without typer: prints the JSON (exit status 0), or one
    ``covis: error:`` line on stderr (exit status 2) as the typer command does."""
    try:
        text = dumps(rigidity_document(load_framework(Path(file))))
    except CovisError as exc:
        message = str(exc)
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        message = f"{exc.filename}: {exc.strerror}"
    else:
        sys.stdout.write(text)
        sys.stdout.flush()
        return 0
    print(f"covis: error: {' '.join(message.split())}", file=sys.stderr)
    return EXIT_USER_ERROR
