"""A serial port that survives being unplugged: reopened by path with exponential backoff.

USB-serial modules (the DWM1001-DEV enumerates as ``/dev/ttyACM*``) vanish when unplugged
and come back, possibly under another name; a stable path (a udev ``/dev/serial/by-id/...``
symlink) makes the reopen find them.  Each outage is kept as a :class:`LinkGap` (when it was
lost, when it came back, how many attempts), so the driver's diagnostics report it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from covis.drivers.errors import DriverError, UwbError
from covis.stamps import NS_PER_S

__all__ = ["LinkGap", "ReopeningSerial", "SerialLike", "open_pyserial"]

log = logging.getLogger(__name__)


class SerialLike(Protocol):
    """The part of ``serial.Serial`` the drivers use."""

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def close(self) -> None: ...

    @property
    def in_waiting(self) -> int: ...


@dataclass(frozen=True)
class LinkGap:
    """One outage of the port: lost at ``lost_ns``, back at ``back_ns`` (wall clock, UNIX
    integer nanoseconds; the duration is their integer difference)."""

    lost_ns: int
    back_ns: int
    attempts: int
    reason: str

    @property
    def duration_s(self) -> float:
        return (self.back_ns - self.lost_ns) / NS_PER_S


def open_pyserial(path: str, baud: int, read_timeout_s: float) -> SerialLike:
    """``serial.Serial(path, baud, 8N1, no flow control)``; lazily imports pyserial."""
    try:
        import serial
    except ImportError:
        raise DriverError(
            "the UWB driver needs pyserial: pip install 'covis[hardware]'"
        ) from None
    port: Any = serial.Serial(
        path, baudrate=baud, bytesize=8, parity="N", stopbits=1, timeout=read_timeout_s,
        write_timeout=1.0, xonxoff=False, rtscts=False, dsrdtr=False, exclusive=True,
    )
    return port  # type: ignore[no-any-return]


def _serial_errors() -> tuple[type[BaseException], ...]:
    try:
        import serial
    except ImportError:  # pragma: no cover - open_pyserial already failed then
        return (OSError,)
    return (OSError, serial.SerialException)


class ReopeningSerial:
    """Reads and writes a serial port; on an I/O error closes it and reopens the same path.

    The first open must succeed (a wrong path is a user error); after that, outages are
    retried forever with delays ``backoff_initial_s * 2**k`` capped at ``backoff_max_s``.
    ``read`` never raises on an outage: it returns ``b""`` (after one reopen attempt), so the
    caller's loop keeps running and Ctrl-C stays responsive.
    """

    def __init__(
        self,
        path: str,
        baud: int,
        *,
        read_timeout_s: float = 0.05,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 2.0,
        opener: Callable[[str, int, float], SerialLike] = open_pyserial,
        wall_clock: Callable[[], int] = time.time_ns,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.path = path
        self.baud = baud
        self.read_timeout_s = read_timeout_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self._opener = opener
        self._wall = wall_clock
        self._sleep = sleep
        self._errors = _serial_errors()
        self._port: SerialLike | None = None
        self._lost_ns: int | None = None
        self._lost_reason = ""
        self._attempts = 0
        self._delay_s = backoff_initial_s
        self.gaps: list[LinkGap] = []
        self.opens = 0

    # -- state ---------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._port is not None

    @property
    def outage_since_ns(self) -> int | None:
        """Wall time (UNIX ns) the current outage began, or None while connected."""
        return self._lost_ns

    def open(self) -> None:
        """First open; a failure here is a :class:`UwbError` naming the port."""
        try:
            self._port = self._opener(self.path, self.baud, self.read_timeout_s)
        except self._errors as exc:
            raise UwbError(f"{self.path}: cannot open serial port: {_reason(exc)}") from None
        self.opens += 1

    def close(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except self._errors:
                pass
            self._port = None

    # -- I/O -----------------------------------------------------------------------------
    def read(self) -> tuple[bytes, bool]:
        """Bytes available now (waits up to the read timeout); second value True when the
        port was (re)opened by this call, so the caller re-initialises the module."""
        if self._port is None:
            return b"", self._try_reopen()
        try:
            waiting = self._port.in_waiting
            return self._port.read(max(1, waiting)), False
        except self._errors as exc:
            self._lose(exc)
            return b"", False

    def write(self, data: bytes) -> bool:
        """Write all of ``data``; False (and an outage begins) if the port is gone."""
        if self._port is None:
            return False
        try:
            self._port.write(data)
            return True
        except self._errors as exc:
            self._lose(exc)
            return False

    def _lose(self, exc: BaseException) -> None:
        self.close()
        self._lost_ns = self._wall()
        self._lost_reason = _reason(exc)
        self._attempts = 0
        self._delay_s = self.backoff_initial_s
        log.warning("%s: lost (%s); reopening with backoff", self.path, self._lost_reason)

    def _try_reopen(self) -> bool:
        self._sleep(self._delay_s)
        self._attempts += 1
        try:
            self._port = self._opener(self.path, self.baud, self.read_timeout_s)
        except self._errors:
            self._delay_s = min(self._delay_s * 2.0, self.backoff_max_s)
            return False
        self.opens += 1
        lost = self._lost_ns if self._lost_ns is not None else self._wall()
        gap = LinkGap(lost_ns=lost, back_ns=self._wall(), attempts=self._attempts,
                      reason=self._lost_reason)
        self.gaps.append(gap)
        self._lost_ns = None
        log.warning("%s: back after %.2f s (%d attempts)", self.path, gap.duration_s,
                    gap.attempts)
        return True


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
