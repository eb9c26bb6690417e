"""What a recording of a lock-stepped team (``covis team up --record``) holds, per epoch.

Read back from the MCAP alone (``covis.io.bag``): the team's phase and health of every
epoch (``/team/health``), the estimated poses (``/tf``), the MAV plans (``/{mav}/plan``)
and, for evaluation only, the simulator's true poses (``/sim/truth/{id}``; the team never
reads them).  Epochs are keyed by their stamp (simulation time, ns): under lock-step
every message of epoch ``k`` is stamped ``t_k``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TeamRecording", "read_team_recording"]


@dataclass(frozen=True, eq=False)
class TeamRecording:
    """One recorded run, by epoch stamp (ns)."""

    phases: dict[int, str]
    """epoch -> the team's phase (the active team node's first health record of it)"""
    team_health: dict[int, dict[str, str]]
    """epoch -> the ``covis/team`` key/values of that health record"""
    est_xyz: dict[str, dict[int, np.ndarray]]
    """robot -> epoch -> estimated position (common frame, from ``/tf``)"""
    est_wxyz: dict[str, dict[int, np.ndarray]]
    true_xyz: dict[str, dict[int, np.ndarray]]
    """robot -> epoch -> true base / body position (``/sim/truth``, evaluation only)"""
    true_yaw_rad: dict[str, dict[int, float]]
    plans: dict[str, np.ndarray] = field(default_factory=dict)
    """MAV -> (T, 4) [t_s, x, y, z] of its last plan (common frame)"""

    @property
    def epochs_ns(self) -> list[int]:
        return sorted(self.phases)

    def phase_starts_s(self) -> dict[str, float]:
        """Simulation time each phase was first reported."""
        out: dict[str, float] = {}
        for t in self.epochs_ns:
            out.setdefault(self.phases[t], round(t * 1e-9, 3))
        return out

    def series(self, values: dict[str, dict[int, np.ndarray]], robot: str,
               epochs_ns: list[int] | np.ndarray) -> np.ndarray:
        """(len(epochs), 3) of one robot at the given epochs (NaN where none)."""
        got = values.get(robot, {})
        return np.array([got.get(int(t), np.full(3, np.nan)) for t in epochs_ns]).reshape(-1, 3)


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def read_team_recording(path: Path, mavs: list[str]) -> TeamRecording:
    """Read a ``team up --record`` MCAP (header log times) into per-epoch tables."""
    from covis.io.bag import iter_messages
    from covis.rotations import wxyz_to_yaw

    phases: dict[int, str] = {}
    health: dict[int, dict[str, str]] = {}
    est: dict[str, dict[int, np.ndarray]] = {}
    est_q: dict[str, dict[int, np.ndarray]] = {}
    truth: dict[str, dict[int, np.ndarray]] = {}
    truth_yaw: dict[str, dict[int, float]] = {}
    plans: dict[str, np.ndarray] = {}
    for m in iter_messages(path):
        msg: Any = m.msg
        if msg is None:
            continue
        if m.topic == "/team/health":
            team = next((s for s in msg.status if s.name == "covis/team"), None)
            if team is not None:
                t = _ns(msg.header.stamp)
                if t not in phases:
                    kv = {x.key: x.value for x in team.values}
                    phases[t] = kv.get("phase", "")
                    health[t] = kv
        elif m.topic == "/tf":
            for tf in msg.transforms:
                rid = tf.child_frame_id.removesuffix("/base_link")
                p, q = tf.transform.translation, tf.transform.rotation
                t = _ns(tf.header.stamp)
                est.setdefault(rid, {})[t] = np.array([p.x, p.y, p.z])
                est_q.setdefault(rid, {})[t] = np.array([q.w, q.x, q.y, q.z])
        elif m.topic.startswith("/sim/truth/"):
            rid = m.topic.removeprefix("/sim/truth/")
            p, q = msg.pose.position, msg.pose.orientation
            t = _ns(msg.header.stamp)
            truth.setdefault(rid, {})[t] = np.array([p.x, p.y, p.z])
            truth_yaw.setdefault(rid, {})[t] = float(wxyz_to_yaw(np.array([q.w, q.x, q.y, q.z])))
        elif m.topic.endswith("/plan") and m.topic.strip("/").split("/")[0] in mavs:
            rows = [(_ns(ps.header.stamp) * 1e-9, ps.pose.position.x, ps.pose.position.y,
                     ps.pose.position.z) for ps in msg.poses]
            plans[m.topic.strip("/").split("/")[0]] = np.array(rows).reshape(-1, 4)
    return TeamRecording(phases=phases, team_health=health, est_xyz=est, est_wxyz=est_q,
                         true_xyz=truth, true_yaw_rad=truth_yaw, plans=plans)
