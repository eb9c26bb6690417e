"""Where a MAV's setpoints come from: a scripted CSV today, the team's bus when it is up.

CSV (team ENU frame): header ``t_s,x_m,y_m,z_m,yaw_rad``, one row per waypoint; ``t_s`` is
seconds after offboard is engaged, increasing.  The setpoint at time t is the last row with
``t_s <= t`` (held after the last row); before the first row the vehicle holds where it was.
"""

from __future__ import annotations

import csv
import math
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from covis.drivers.px4.frames import TeamSetpoint
from covis.errors import InputError

__all__ = ["CsvSetpoints", "SetpointSource", "load_setpoints_csv"]

_HEADER = ("t_s", "x_m", "y_m", "z_m", "yaw_rad")


class SetpointSource(Protocol):
    """Gives the setpoint for ``t_s`` seconds after engagement (None: keep the current)."""

    def setpoint_at(self, t_s: float) -> TeamSetpoint | None: ...


@dataclass(frozen=True)
class CsvSetpoints:
    times_s: tuple[float, ...]
    setpoints: tuple[TeamSetpoint, ...]

    def setpoint_at(self, t_s: float) -> TeamSetpoint | None:
        k = bisect_right(self.times_s, t_s)
        return None if k == 0 else self.setpoints[k - 1]

    @property
    def duration_s(self) -> float:
        return self.times_s[-1] if self.times_s else 0.0


def load_setpoints_csv(path: Path) -> CsvSetpoints:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError("setpoint file not found", source=str(path)) from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or tuple(c.strip() for c in rows[0]) != _HEADER:
        raise InputError(f"first line must be the header {','.join(_HEADER)}", source=str(path))
    times: list[float] = []
    sps: list[TeamSetpoint] = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or not "".join(row).strip():
            continue
        try:
            t, x, y, z, yaw = (float(c) for c in row)
        except ValueError:
            raise InputError(f"line {line_no}: expected five numbers", source=str(path)) from None
        if not all(math.isfinite(v) for v in (t, x, y, z, yaw)):
            raise InputError(f"line {line_no}: values must be finite", source=str(path))
        if times and t <= times[-1]:
            raise InputError(f"line {line_no}: t_s must increase", source=str(path))
        times.append(t)
        sps.append(TeamSetpoint(position_m=(x, y, z), yaw_rad=yaw))
    if not times:
        raise InputError("no setpoint rows", source=str(path))
    return CsvSetpoints(times_s=tuple(times), setpoints=tuple(sps))
