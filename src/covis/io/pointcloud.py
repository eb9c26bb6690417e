"""PLY and PCD point clouds: x y z (float32) with optional 8-bit colour.

Writers produce binary files (little-endian PLY, ``DATA binary`` PCD) atomically; the
readers accept binary and ASCII files, any extra per-point properties (ignored) and
raise :class:`covis.errors.InputError` naming the file and the field on bad input.
PCD colour follows the PCL convention: ``rgb`` is a 4-byte field whose bits are
``0x00RRGGBB`` (stored as type F or U). Points with non-finite coordinates are kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from covis.errors import InputError
from covis.io.atomic import write_atomic

__all__ = ["PointCloudData", "lzf_decompress", "read_pcd", "read_ply", "write_pcd", "write_ply"]


@dataclass(frozen=True, eq=False)
class PointCloudData:
    """A point cloud read from a file: ``points_xyz`` (n, 3) float64, optional colours."""

    points_xyz: np.ndarray = field(repr=False)
    colors_rgb: np.ndarray | None = field(default=None, repr=False)  # (n, 3) uint8

    @property
    def n_points(self) -> int:
        return int(self.points_xyz.shape[0])


def _check_cloud(points_xyz: np.ndarray, colors_rgb: np.ndarray | None, source: str
                 ) -> tuple[np.ndarray, np.ndarray | None]:
    pts = np.asarray(points_xyz)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {pts.shape}", source=source,
                         field="points")
    if colors_rgb is None:
        return pts.astype("<f4"), None
    rgb = np.asarray(colors_rgb)
    if rgb.shape != pts.shape:
        raise InputError(f"colors must have shape {pts.shape}, got {rgb.shape}", source=source,
                         field="colors")
    if rgb.dtype != np.uint8:
        if np.any((rgb < 0) | (rgb > 255)):
            raise InputError("colors must be integers in 0..255", source=source, field="colors")
        rgb = rgb.astype(np.uint8)
    return pts.astype("<f4"), rgb


# ----------------------------------------------------------------------------- PLY

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def write_ply(path: Path | str, points_xyz: np.ndarray, colors_rgb: np.ndarray | None = None
              ) -> None:
    """Write a binary little-endian PLY: ``float x y z`` [+ ``uchar red green blue``]."""
    path = Path(path)
    pts, rgb = _check_cloud(points_xyz, colors_rgb, str(path))
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    header = ["ply", "format binary_little_endian 1.0", "comment written by covis",
              f"element vertex {pts.shape[0]}",
              "property float x", "property float y", "property float z"]
    if rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    rec = np.empty(pts.shape[0], dtype=fields)
    for i, name in enumerate("xyz"):
        rec[name] = pts[:, i]
    if rgb is not None:
        for i, name in enumerate(("red", "green", "blue")):
            rec[name] = rgb[:, i]
    write_atomic(path, ("\n".join(header) + "\n").encode("ascii") + rec.tobytes())


@dataclass
class _PlyElement:
    name: str
    count: int
    props: list[tuple[str, str]]      # (name, numpy type) of scalar properties
    has_list: bool = False


def _split_header(data: bytes, end_token: bytes, source: str, what: str) -> tuple[list[str], int]:
    """Header lines (decoded) and the byte offset where the body starts."""
    pos = 0
    lines: list[str] = []
    while True:
        nl = data.find(b"\n", pos)
        if nl < 0:
            raise InputError(f"{what} header is not terminated", source=source, field="header")
        raw = data[pos:nl]
        pos = nl + 1
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise InputError(f"{what} header contains non-ASCII bytes", source=source,
                             field="header") from None
        lines.append(line)
        if end_token and line.startswith(end_token.decode()):
            return lines, pos
        if not end_token and line.split()[:1] == ["DATA"]:
            return lines, pos


def _parse_ply_header(lines: list[str], source: str) -> tuple[str, list[_PlyElement]]:
    if not lines or lines[0] != "ply":
        raise InputError("not a PLY file (missing 'ply' magic)", source=source, field="magic")
    fmt = ""
    elements: list[_PlyElement] = []
    for line in lines[1:-1]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) != 3 or tok[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise InputError(f"unsupported format line {line!r}", source=source, field="format")
            fmt = tok[1]
        elif tok[0] == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise InputError(f"bad element line {line!r}", source=source, field="element")
            elements.append(_PlyElement(tok[1], int(tok[2]), []))
        elif tok[0] == "property":
            if not elements:
                raise InputError("property before any element", source=source, field="property")
            if len(tok) >= 2 and tok[1] == "list":
                elements[-1].has_list = True
                continue
            if len(tok) != 3 or tok[1] not in _PLY_TYPES:
                raise InputError(f"bad property line {line!r}", source=source, field="property")
            elements[-1].props.append((tok[2], _PLY_TYPES[tok[1]]))
        else:
            raise InputError(f"unknown header line {line!r}", source=source, field="header")
    if not fmt:
        raise InputError("missing format line", source=source, field="format")
    return fmt, elements


def _colors_from(fields: dict[str, np.ndarray]) -> np.ndarray | None:
    if not all(k in fields for k in ("red", "green", "blue")):
        return None
    rgb = np.column_stack([fields[k] for k in ("red", "green", "blue")])
    if rgb.dtype.kind == "f":
        rgb = np.round(rgb * 255.0) if np.nanmax(rgb, initial=0.0) <= 1.0 else rgb
    return np.asarray(np.clip(rgb, 0, 255), dtype=np.uint8)


def _read_bytes(path: Path | str) -> tuple[bytes, str]:
    """The file's bytes and its name (for the messages); ``InputError`` if unreadable."""
    source = str(path)
    try:
        return Path(path).read_bytes(), source
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror}", source=source) from None


def read_ply(path: Path | str) -> PointCloudData:
    """Read the ``vertex`` element of a PLY file (ascii or binary, either endianness)."""
    data, source = _read_bytes(path)
    lines, body = _split_header(data, b"end_header", source, "PLY")
    fmt, elements = _parse_ply_header(lines, source)
    names = [e.name for e in elements]
    if "vertex" not in names:
        raise InputError("no 'vertex' element", source=source, field="element vertex")
    vi = names.index("vertex")
    vertex = elements[vi]
    pnames = [p[0] for p in vertex.props]
    for axis in "xyz":
        if axis not in pnames:
            raise InputError(f"vertex has no property {axis!r}", source=source, field=axis)
    if vertex.has_list or any(e.has_list for e in elements[:vi]):
        raise InputError("list properties before/in the vertex element are not supported",
                         source=source, field="property list")
    if fmt == "ascii":
        fields = _read_ply_ascii(data[body:], elements, vi, source)
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        skip = sum(e.count * np.dtype([(n, order + t) for n, t in e.props]).itemsize
                   for e in elements[:vi])
        dt = np.dtype([(n, order + t) for n, t in vertex.props])
        start = body + skip
        if len(data) - start < vertex.count * dt.itemsize:
            raise InputError(f"truncated: {vertex.count} vertices declared, data too short",
                             source=source, field="element vertex")
        rec = np.frombuffer(data, dtype=dt, count=vertex.count, offset=start)
        fields = {n: rec[n] for n in pnames}
    pts = np.column_stack([fields[a].astype(np.float64) for a in "xyz"]).reshape(-1, 3)
    return PointCloudData(points_xyz=pts, colors_rgb=_colors_from(fields))


def _read_ply_ascii(body: bytes, elements: list[_PlyElement], vi: int, source: str
                    ) -> dict[str, np.ndarray]:
    rows = body.decode("ascii", errors="replace").splitlines()
    first = sum(e.count for e in elements[:vi])
    vertex = elements[vi]
    chunk = rows[first : first + vertex.count]
    if len(chunk) < vertex.count:
        raise InputError(f"truncated: {vertex.count} vertices declared, {len(chunk)} found",
                         source=source, field="element vertex")
    n_props = len(vertex.props)
    try:
        table = np.array([r.split()[:n_props] for r in chunk], dtype=np.float64)
    except ValueError:
        raise InputError("non-numeric or missing vertex values", source=source,
                         field="element vertex") from None
    table = table.reshape(vertex.count, n_props)
    return {name: table[:, i].astype(t) for i, (name, t) in enumerate(vertex.props)}


# ----------------------------------------------------------------------------- PCD

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _pack_rgb(rgb: np.ndarray) -> np.ndarray:
    c = rgb.astype(np.uint32)
    return (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]


def write_pcd(path: Path | str, points_xyz: np.ndarray, colors_rgb: np.ndarray | None = None
              ) -> None:
    """Write a ``DATA binary`` PCD v0.7: ``x y z`` float32 [+ ``rgb`` packed, type F]."""
    path = Path(path)
    pts, rgb = _check_cloud(points_xyz, colors_rgb, str(path))
    n = pts.shape[0]
    names = ["x", "y", "z"] + (["rgb"] if rgb is not None else [])
    header = [
        "# .PCD v0.7 - Point Cloud Data file format (written by covis)",
        "VERSION 0.7",
        "FIELDS " + " ".join(names),
        "SIZE " + " ".join("4" for _ in names),
        "TYPE " + " ".join("F" for _ in names),
        "COUNT " + " ".join("1" for _ in names),
        f"WIDTH {n}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", "DATA binary",
    ]
    rec = np.empty(n, dtype=[(k, "<f4") for k in names])
    for i, name in enumerate("xyz"):
        rec[name] = pts[:, i]
    if rgb is not None:
        rec["rgb"] = _pack_rgb(rgb).view("<f4")
    write_atomic(path, ("\n".join(header) + "\n").encode("ascii") + rec.tobytes())


def _pcd_int(value: str, source: str, key: str) -> int:
    if not value.isdigit():
        raise InputError(f"expected a non-negative integer, got {value!r}", source=source,
                         field=key)
    return int(value)


def read_pcd(path: Path | str) -> PointCloudData:
    """Read a PCD file (``DATA ascii``, ``binary`` or PCL's LZF ``binary_compressed``)."""
    data, source = _read_bytes(path)
    lines, body = _split_header(data, b"", source, "PCD")
    header: dict[str, list[str]] = {}
    for line in lines:
        tok = line.split()
        if tok and not tok[0].startswith("#"):
            header[tok[0].upper()] = tok[1:]
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA"):
        if key not in header or not header[key]:
            raise InputError("missing header entry", source=source, field=key)
    names = header["FIELDS"]
    sizes = [_pcd_int(s, source, "SIZE") for s in header["SIZE"]]
    types = [t.upper() for t in header["TYPE"]]
    counts = [_pcd_int(c, source, "COUNT") for c in header.get("COUNT", ["1"] * len(names))]
    for key, vals in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(vals) != len(names):
            raise InputError(f"{len(vals)} entries for {len(names)} fields", source=source,
                             field=key)
    dtypes: list[tuple[str, str, tuple[int, ...]]] = []
    for name, t, s, c in zip(names, types, sizes, counts, strict=True):
        if (t, s) not in _PCD_TYPES:
            raise InputError(f"unsupported TYPE {t} SIZE {s} for field {name!r}", source=source,
                             field="TYPE")
        dtypes.append((name, "<" + _PCD_TYPES[(t, s)], (c,) if c != 1 else ()))
    for axis in "xyz":
        if axis not in names:
            raise InputError(f"no field {axis!r}", source=source, field="FIELDS")
    n = _pcd_int(header["WIDTH"][0], source, "WIDTH") * _pcd_int(header["HEIGHT"][0], source,
                                                                  "HEIGHT")
    if "POINTS" in header and _pcd_int(header["POINTS"][0], source, "POINTS") != n:
        raise InputError(f"POINTS differs from WIDTH*HEIGHT={n}", source=source, field="POINTS")
    mode = header["DATA"][0].lower()
    if mode == "binary":
        dt = np.dtype(dtypes)
        if len(data) - body < n * dt.itemsize:
            raise InputError(f"truncated: {n} points declared, data too short", source=source,
                             field="DATA")
        rec = np.frombuffer(data, dtype=dt, count=n, offset=body)
        cols = {name: rec[name] for name in names}
    elif mode == "ascii":
        cols = _read_pcd_ascii(data[body:], dtypes, n, source)
    elif mode == "binary_compressed":
        cols = _read_pcd_compressed(data, body, dtypes, n, source)
    else:
        raise InputError(f"unsupported DATA mode {mode!r}", source=source, field="DATA")
    pts = np.column_stack([np.asarray(cols[a], dtype=np.float64).reshape(n) for a in "xyz"])
    colors = None
    for key in ("rgb", "rgba"):
        if key in cols and np.asarray(cols[key]).dtype.itemsize == 4:
            packed = np.ascontiguousarray(cols[key]).reshape(n).view("<u4")
            colors = np.column_stack(((packed >> 16) & 255, (packed >> 8) & 255, packed & 255)
                                     ).astype(np.uint8)
            break
    return PointCloudData(points_xyz=pts.reshape(-1, 3), colors_rgb=colors)


def lzf_decompress(blob: bytes, size: int) -> bytes:
    """Decompress an LZF stream (liblzf format, as used by PCL) to exactly ``size`` bytes.

    Control byte ``c < 32``: copy the next ``c + 1`` literal bytes. Otherwise a back
    reference: length ``(c >> 5) + 2`` (``7`` means: add the next byte), offset
    ``((c & 31) << 8) + next byte + 1`` back from the end of the output.
    """
    out = bytearray(size)
    i = o = 0
    n = len(blob)
    while i < n:
        c = blob[i]
        i += 1
        if c < 32:
            length = c + 1
            if i + length > n or o + length > size:
                raise ValueError("literal run past the end")
            out[o : o + length] = blob[i : i + length]
            i += length
            o += length
            continue
        length = c >> 5
        if length == 7:
            if i >= n:
                raise ValueError("truncated length byte")
            length += blob[i]
            i += 1
        if i >= n:
            raise ValueError("truncated offset byte")
        ref = o - ((c & 31) << 8) - blob[i] - 1
        i += 1
        length += 2
        if ref < 0 or o + length > size:
            raise ValueError("back reference outside the output")
        for k in range(length):          # may overlap itself: copy byte by byte
            out[o + k] = out[ref + k]
        o += length
    if o != size:
        raise ValueError(f"decompressed {o} bytes, header says {size}")
    return bytes(out)


def _read_pcd_compressed(data: bytes, body: int, dtypes: list[tuple[str, str, tuple[int, ...]]],
                         n: int, source: str) -> dict[str, np.ndarray]:
    """PCL ``binary_compressed``: sizes (2 x uint32) then LZF of the field-major arrays."""
    if len(data) - body < 8:
        raise InputError("truncated: missing compressed sizes", source=source, field="DATA")
    csize, usize = (int(v) for v in np.frombuffer(data, "<u4", count=2, offset=body))
    dt = np.dtype(dtypes)
    if usize != n * dt.itemsize:
        raise InputError(f"uncompressed size {usize} != {n} points x {dt.itemsize} bytes",
                         source=source, field="DATA")
    blob = data[body + 8 : body + 8 + csize]
    if len(blob) < csize:
        raise InputError("truncated compressed data", source=source, field="DATA")
    try:
        raw = lzf_decompress(blob, usize)
    except ValueError as exc:
        raise InputError(f"corrupt LZF data: {exc}", source=source, field="DATA") from None
    cols: dict[str, np.ndarray] = {}
    offset = 0
    for name, t, shape in dtypes:        # field-major: all values of a field together
        count = n * (int(np.prod(shape)) if shape else 1)
        cols[name] = np.frombuffer(raw, dtype=t, count=count, offset=offset)
        offset += count * np.dtype(t).itemsize
    return cols


def _read_pcd_ascii(body: bytes, dtypes: list[tuple[str, str, tuple[int, ...]]], n: int,
                    source: str) -> dict[str, np.ndarray]:
    rows = [r.split() for r in body.decode("ascii", errors="replace").splitlines() if r.strip()]
    width = sum(int(np.prod(shape)) if shape else 1 for _, _, shape in dtypes)
    if len(rows) < n or any(len(r) < width for r in rows[:n]):
        raise InputError(f"truncated or short rows: {n} points of {width} values declared",
                         source=source, field="DATA")
    cols: dict[str, np.ndarray] = {}
    col = 0
    for name, t, shape in dtypes:
        c = int(np.prod(shape)) if shape else 1
        text = [r[col : col + c] for r in rows[:n]]
        col += c
        try:
            if t[1] == "f":
                cols[name] = np.array(text, dtype=np.float64).astype(t)
            else:
                cols[name] = np.array(text, dtype=np.int64).astype(t)
        except ValueError:
            raise InputError(f"non-numeric value in field {name!r}", source=source,
                             field=name) from None
    return cols
