"""UWB modules over a serial port: protocol parsers, the reopening link, the driver loop."""

from __future__ import annotations

from covis.drivers.uwb.driver import (
    RangeSample,
    RangeSink,
    UwbDiagnostics,
    UwbDriver,
    UwbSessionConfig,
    range_topic,
)
from covis.drivers.uwb.link import LinkGap, ReopeningSerial
from covis.drivers.uwb.protocols import PROTOCOLS, RangeReading, UwbFrame

__all__ = [
    "PROTOCOLS",
    "LinkGap",
    "RangeReading",
    "RangeSample",
    "RangeSink",
    "ReopeningSerial",
    "UwbDiagnostics",
    "UwbDriver",
    "UwbFrame",
    "UwbSessionConfig",
    "range_topic",
]
