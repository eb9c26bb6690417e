"""Byte-stream parsers of the UWB module outputs the drivers read (pure, no I/O).

Three protocols, each a :class:`FrameParser` that is fed raw bytes as they arrive and returns
the complete frames found so far (a frame may be split over reads; garbage between frames is
skipped and counted):

``dwm1001-shell``
    The PANS shell (Qorvo/Decawave *DWM1001 Firmware API Guide*, section "Shell commands",
    command ``lec``: "show measurement and position in CSV format"). One line per location
    update::

        DIST,4,AN0,1151,5.00,8.00,2.25,6.44,AN1,0CA8,...,POS,2.55,2.01,1.71,98

    ``DIST,<n>``, then ``n`` groups ``AN<i>,<short address hex>,<x>,<y>,<z>,<distance m>``,
    then optionally ``POS,<x>,<y>,<z>,<quality>`` (the module's own estimate, only when the
    location engine produced one).  A line that does not parse completely is rejected whole
    (the guide's streams are known to interleave at high update rates).
``dwm1001-tlv``
    The generic (binary) API, ``dwm_loc_get`` (API guide section 5.3.10; the layout below is
    the one Decawave's host library ``dwm_api.c`` decodes): request ``0x0C 0x00``; response
    ``0x40 0x01 <err>``, and when ``err == 0`` ``0x41 0x0D <x y z int32 mm LE> <qf uint8>``
    followed by either ``0x49 <len> <cnt>`` + ``cnt`` x (``addr uint16``, ``distance uint32
    mm``, ``dq uint8``, ``x y z int32 mm``, ``qf uint8``) on a tag, or ``0x48 <len> <cnt>`` +
    ``cnt`` x (``addr uint64``, ``distance uint32 mm``, ``dq uint8``) on an anchor.  All
    little endian.  An anchor's 64-bit peer address is reported by its low 16 bits, the short
    address the shell prints.
``line``
    Peer-to-peer ToF firmwares print one line per pair in a format of their own: a regular
    expression with named groups ``peer`` and ``distance`` (optional ``node`` and
    ``quality``) reads them; ``distance_scale_to_m`` converts the printed unit.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass, field
from typing import Literal, Protocol

from covis.drivers.errors import UwbError

__all__ = [
    "DWM_LOC_GET_REQUEST",
    "PROTOCOLS",
    "FrameParser",
    "LinePatternParser",
    "ParserStats",
    "RangeReading",
    "ShellLecParser",
    "TlvLocParser",
    "UwbFrame",
    "normalize_address",
]

ProtocolName = Literal["dwm1001-shell", "dwm1001-tlv", "line"]
PROTOCOLS: tuple[ProtocolName, ...] = ("dwm1001-shell", "dwm1001-tlv", "line")

DWM_LOC_GET_REQUEST = bytes([0x0C, 0x00])
_TLV_RET = 0x40
_TLV_POS_XYZ = 0x41
_TLV_RNG_AN_DIST = 0x48       # anchor node: tag address (uint64), distance, quality
_TLV_RNG_AN_POS_DIST = 0x49   # tag node: anchor address (uint16), distance, quality, position
_MAX_LINE_BYTES = 1024
_HEX4 = re.compile(r"^[0-9A-Fa-f]{1,4}$")


def normalize_address(text: str) -> str:
    """A module address as printed, canonical: short hex upper-cased and zero-padded to 4
    digits (``5c19`` -> ``5C19``); anything else (a peer-to-peer firmware's own ids) as is."""
    s = text.strip()
    if _HEX4.match(s):
        return s.upper().zfill(4)
    return s


@dataclass(frozen=True)
class RangeReading:
    """One distance to one peer, as the module reported it (no mapping, no calibration)."""

    peer: str                    # peer address as printed (``5C19``) or the firmware's id
    distance_m: float
    quality: int | None = None   # module's distance quality (TLV ``dq``), when it has one
    node: str | None = None      # reporting module, when the frame names it (line protocol)


@dataclass(frozen=True)
class UwbFrame:
    """One complete, valid frame: zero or more readings (``DIST,0`` is a valid frame)."""

    readings: tuple[RangeReading, ...]
    position_m: tuple[float, float, float] | None = None  # module's own estimate, if given


@dataclass
class ParserStats:
    """What a parser has seen: valid frames, rejected lines/frames, skipped bytes."""

    frames: int = 0
    readings: int = 0
    rejected: int = 0          # lines or frames that looked like data but did not parse
    garbage_bytes: int = 0     # bytes skipped while resynchronising
    module_errors: int = 0     # TLV responses with a non-zero error code
    other_lines: int = 0       # text lines that are not data (prompt, banner, echo)


class FrameParser(Protocol):
    """Fed raw bytes, returns the complete frames they finish."""

    name: str
    stats: ParserStats

    def feed(self, data: bytes) -> list[UwbFrame]: ...

    def reset(self) -> None: ...


def _finite_nonneg(x: float) -> bool:
    return math.isfinite(x) and x >= 0.0


@dataclass
class _LineBuffer:
    """Splits a byte stream into text lines (CR/LF tolerant); over-long lines are dropped."""

    pending: bytearray = field(default_factory=bytearray)

    def push(self, data: bytes, stats: ParserStats) -> list[str]:
        self.pending.extend(data)
        lines: list[str] = []
        while True:
            idx = self.pending.find(b"\n")
            if idx < 0:
                break
            raw = bytes(self.pending[:idx])
            del self.pending[: idx + 1]
            lines.extend(self._decode(raw, stats))
        if len(self.pending) > _MAX_LINE_BYTES:
            stats.garbage_bytes += len(self.pending)
            self.pending.clear()
        return lines

    @staticmethod
    def _decode(raw: bytes, stats: ParserStats) -> list[str]:
        out = []
        for part in raw.split(b"\r"):
            if not part.strip():
                continue
            try:
                out.append(part.decode("ascii").strip())
            except UnicodeDecodeError:
                stats.garbage_bytes += len(part)
        return out


def _accept(stats: ParserStats, frame: UwbFrame) -> UwbFrame:
    """Count a valid frame and its readings; returns the frame."""
    stats.frames += 1
    stats.readings += len(frame.readings)
    return frame


class _TextLineParser:
    """A protocol of text lines: bytes -> lines (:class:`_LineBuffer`) -> ``parse_line``."""

    def __init__(self) -> None:
        self.stats = ParserStats()
        self._lines = _LineBuffer()

    def reset(self) -> None:
        self._lines = _LineBuffer()

    def feed(self, data: bytes) -> list[UwbFrame]:
        frames = []
        for line in self._lines.push(data, self.stats):
            frame = self.parse_line(line)
            if frame is not None:
                frames.append(frame)
        return frames

    def parse_line(self, line: str) -> UwbFrame | None:
        """One text line -> frame, or None (counted as rejected or as a non-data line)."""
        raise NotImplementedError


class ShellLecParser(_TextLineParser):
    """``dwm1001-shell``: the ``lec`` CSV stream (see module docstring)."""

    name = "dwm1001-shell"

    def parse_line(self, line: str) -> UwbFrame | None:
        """One text line -> frame, or None (counted as rejected or as a non-data line)."""
        start = line.find("DIST,")
        if start < 0:
            self.stats.other_lines += 1
            return None
        frame = self._parse_dist(line[start:].split(","))
        if frame is None:
            self.stats.rejected += 1
            return None
        return _accept(self.stats, frame)

    @staticmethod
    def _parse_dist(tok: list[str]) -> UwbFrame | None:
        try:
            n = int(tok[1])
        except (IndexError, ValueError):
            return None
        if n < 0 or len(tok) not in (2 + 6 * n, 2 + 6 * n + 5):
            return None
        readings = []
        for i in range(n):
            label, addr, *vals = tok[2 + 6 * i : 8 + 6 * i]
            if label != f"AN{i}" or not _HEX4.match(addr):
                return None
            try:
                _x, _y, _z, dist = (float(v) for v in vals)
            except ValueError:
                return None
            if not _finite_nonneg(dist):
                return None
            readings.append(RangeReading(peer=normalize_address(addr), distance_m=dist))
        position = None
        if len(tok) == 2 + 6 * n + 5:
            pos = tok[2 + 6 * n :]
            if pos[0] != "POS":
                return None
            try:
                px, py, pz = (float(v) for v in pos[1:4])
                int(pos[4])
            except ValueError:
                return None
            position = (px, py, pz)
        return UwbFrame(readings=tuple(readings), position_m=position)


class TlvLocParser:
    """``dwm1001-tlv``: responses to ``dwm_loc_get`` (see module docstring)."""

    name = "dwm1001-tlv"

    def __init__(self) -> None:
        self.stats = ParserStats()
        self._buf = bytearray()

    def reset(self) -> None:
        self._buf = bytearray()

    def _skip(self, n: int = 1) -> None:
        del self._buf[:n]
        self.stats.garbage_bytes += n

    def feed(self, data: bytes) -> list[UwbFrame]:
        self._buf.extend(data)
        frames: list[UwbFrame] = []
        while len(self._buf) >= 3:
            b = self._buf
            if b[0] != _TLV_RET or b[1] != 0x01:
                self._skip()
                continue
            if b[2] != 0:
                self.stats.module_errors += 1
                del self._buf[:3]
                continue
            if len(b) < 5:
                break
            if b[3] != _TLV_POS_XYZ or b[4] != 0x0D:
                self._skip()
                continue
            if len(b) < 20:
                break
            kind, length = b[18], b[19]
            if kind not in (_TLV_RNG_AN_DIST, _TLV_RNG_AN_POS_DIST) or length < 1:
                self._skip()
                continue
            if len(b) < 20 + length:
                break
            frame = self._decode(bytes(b[5:18]), kind, bytes(b[20 : 20 + length]))
            if frame is None:
                self.stats.rejected += 1
                self._skip()
                continue
            del self._buf[: 20 + length]
            frames.append(_accept(self.stats, frame))
        return frames

    @staticmethod
    def _decode(pos: bytes, kind: int, payload: bytes) -> UwbFrame | None:
        x_mm, y_mm, z_mm, _qf = struct.unpack("<iiiB", pos)
        cnt = payload[0]
        entry = 20 if kind == _TLV_RNG_AN_POS_DIST else 13
        if len(payload) != 1 + cnt * entry:
            return None
        readings = []
        for k in range(cnt):
            e = payload[1 + k * entry : 1 + (k + 1) * entry]
            if kind == _TLV_RNG_AN_POS_DIST:
                addr, dist_mm, dq = struct.unpack("<HIB", e[:7])
            else:
                addr64, dist_mm, dq = struct.unpack("<QIB", e)
                addr = addr64 & 0xFFFF
            readings.append(
                RangeReading(peer=f"{addr:04X}", distance_m=dist_mm / 1000.0, quality=int(dq))
            )
        return UwbFrame(
            readings=tuple(readings), position_m=(x_mm / 1000.0, y_mm / 1000.0, z_mm / 1000.0)
        )


class LinePatternParser(_TextLineParser):
    """``line``: one regex match per pair (``peer``, ``distance``; optional ``node``,
    ``quality``); every line with at least one match is one frame."""

    name = "line"

    def __init__(self, pattern: str, distance_scale_to_m: float = 1.0) -> None:
        try:
            self.regex = re.compile(pattern)
        except re.error as exc:
            raise UwbError(f"uwb.line_pattern: not a regular expression: {exc}") from None
        groups = set(self.regex.groupindex)
        missing = {"peer", "distance"} - groups
        if missing:
            raise UwbError(
                f"uwb.line_pattern: needs named groups (?P<peer>...) and (?P<distance>...); "
                f"missing {', '.join(sorted(missing))}"
            )
        if not (math.isfinite(distance_scale_to_m) and distance_scale_to_m > 0):
            raise UwbError("uwb.distance_scale_to_m: must be a positive number")
        self.scale = float(distance_scale_to_m)
        super().__init__()

    def parse_line(self, line: str) -> UwbFrame | None:
        readings = []
        matched = False
        for m in self.regex.finditer(line):
            matched = True
            g = m.groupdict()
            try:
                dist = float(g["distance"]) * self.scale
                quality = int(g["quality"]) if g.get("quality") is not None else None
            except ValueError:
                continue
            if not _finite_nonneg(dist) or not g["peer"]:
                continue
            node = normalize_address(g["node"]) if g.get("node") else None
            readings.append(
                RangeReading(
                    peer=normalize_address(g["peer"]), distance_m=dist, quality=quality, node=node
                )
            )
        if not readings:
            if matched:
                self.stats.rejected += 1
            else:
                self.stats.other_lines += 1
            return None
        return _accept(self.stats, UwbFrame(readings=tuple(readings)))
