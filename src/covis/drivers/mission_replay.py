"""A recording of the hardware team replayed through the whole mission
(``covis driver mission``).

The recording's topics come from the localize config ``covis driver topics`` wrote, the team
(mounts per robot) from the hardware config (:func:`covis.drivers.team.team_spec`), the
localizer as ``covis localize`` builds it.  A recording does not obey the mission's
commands: the replay drives the phases whose robots moved in the recording as the mission
expects, and stops at the recording's end (``MissionReplay.phase`` says where).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covis.drivers.config import HardwareConfig
from covis.drivers.team import team_spec
from covis.io.localize_config import LocalizeRunConfig
from covis.mission import MissionConfig, MissionOutput, MissionPhase, MissionResult
from covis.mission.planner import Planner
from covis.stamps import NS_PER_S

__all__ = ["MissionReplay", "replay_mission"]


@dataclass(frozen=True, eq=False)
class MissionReplay:
    """What the mission made of a recording (estimates only)."""

    phase: MissionPhase                  # the phase at the recording's end
    t0_ns: int                           # the recording's start (bag clock, integer ns)
    epochs: int
    result: MissionResult
    rejected: Mapping[str, int]          # messages dropped before the mission, by reason

    def summary(self) -> dict[str, object]:
        res, plan = self.result, self.result.plan
        return {
            "phase": self.phase.value,
            "epochs": self.epochs,
            "phase_starts_s": {k: round((v - self.t0_ns) / NS_PER_S, 6)
                               for k, v in res.phase_starts_ns.items()},
            "orientation_rad": res.orientation_rad,
            "mirrored": res.mirrored,
            "ugv_cloud_points": len(res.ugv_cloud_world),
            "neighborhoods": len(res.neighborhoods),
            "plan_makespan_s": None if plan is None else float(plan.ours.makespan_s),
            "depth_frames": len(res.frames),
            "merged_points": len(res.merged_cloud),
            "rejected": dict(self.rejected),
        }


def replay_mission(bag: Path, hw: HardwareConfig, cfg: LocalizeRunConfig, *, origin: str,
                   axis: str, start_in_view_of: Mapping[str, str] | None = None,
                   mission: MissionConfig | None = None, seed: int = 0,
                   max_duration_s: float | None = None, planner: Planner | None = None,
                   team: Mapping[str, Any] | None = None,
                   on_output: Callable[[MissionOutput], None] | None = None) -> MissionReplay:
    """Run the mission (``mission.mode`` full by default) over the recording at ``bag``.

    ``team``: further :class:`~covis.mission.TeamSpec` fields for :func:`team_spec`
    (``fov_h_rad``, ``launch_heading_prior_rad`` ...); ``planner``: the mission's planner
    (default :class:`~covis.mission.planner.DmtspnPlanner`); ``on_output`` sees every
    epoch's output.
    """
    from covis.io.bag import BagReader
    from covis.io.recording import RecordingSource
    from covis.io.uwb_replay import build_localizer
    from covis.mission import Mission, drive

    spec = team_spec(hw, origin=origin, axis=axis, start_in_view_of=start_in_view_of,
                     **dict(team or {}))
    with BagReader(Path(bag)) as reader:
        source = RecordingSource(reader, cfg, source=str(bag), max_duration_s=max_duration_s)
        m = Mission(spec, config=mission or MissionConfig(), rng=np.random.default_rng(seed),
                    planner=planner, localizer=build_localizer(cfg, source.nodes, spec))
        phase, n = MissionPhase.WAIT_CONNECTED, 0
        for out in drive(m, source, on_output):
            phase, n = out.phase, n + 1
        rejected = dict(source.rejected)
        t0_ns = source.start_ns
    return MissionReplay(phase=phase, t0_ns=t0_ns, epochs=n, result=m.result(), rejected=rejected)
