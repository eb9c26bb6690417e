"""covis.runs: the end-to-end runs behind the commands (source -> mission -> evaluation -> files).

``run_demo`` simulates a team, runs the mission on it, scores it against the simulator's
truth (``covis.evaluation``) and writes the report (``covis.report``); ``run_localize``
replays a recording through the localizer, scores it against the recording's truth and
writes ``metrics.json``; ``covis.runs.team_report.replay_team_recording`` rebuilds the
demo's run from a ``covis team up --record`` recording (imported on use: it needs the
``dds`` extra).  The pipeline packages never import from here.
"""

from covis.runs.demo import QUICK_DRIVER, DemoOutcome, check_out_dir, parse_seed, run_demo
from covis.runs.localize import ReplaySummary, run_localize

__all__ = ["QUICK_DRIVER", "DemoOutcome", "ReplaySummary", "check_out_dir", "parse_seed",
           "run_demo", "run_localize"]
