"""Errors of the hardware drivers: each names the port / topic and what a user can do."""

from __future__ import annotations

from covis.errors import CovisError

__all__ = ["DriverError", "Px4Error", "UwbError", "UwbNoDataError"]


class DriverError(CovisError):
    """A hardware driver cannot run as asked (bad port, missing extra, bad config)."""


class UwbError(DriverError):
    """A UWB module cannot be read."""


class UwbNoDataError(UwbError):
    """The port is open but no valid frame arrived for ``timeout_s`` seconds."""

    def __init__(self, port: str, protocol: str, timeout_s: float, baud: int, bytes_seen: int):
        self.port = port
        self.protocol = protocol
        self.timeout_s = timeout_s
        self.baud = baud
        self.bytes_seen = bytes_seen
        seen = f"{bytes_seen} bytes seen, none valid" if bytes_seen else "no bytes at all"
        super().__init__(
            f"{port}: no valid {protocol} frame for {timeout_s:g} s ({seen}): check the baud "
            f"rate ({baud}) and the module's mode (shell vs TLV API, firmware) match --protocol"
        )


class Px4Error(DriverError):
    """PX4 offboard control cannot proceed (no DDS, rejected command, bad setpoint)."""
