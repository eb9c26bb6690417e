"""covis.report: figures and the self-contained HTML report (it draws; it runs nothing).

- ``render_report``: the HTML report of a demo run (figures inline, offline 3D view);
- ``write_planning_figures``: the ``covis plan`` figures (paths, speed and acceleration
  profiles, angular separation).

Names are imported lazily (matplotlib and plotly are only loaded when drawing).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from covis._lazy import lazy_exports

if TYPE_CHECKING:
    from covis.report.html import render_report
    from covis.report.planning_figures import write_planning_figures

_EXPORTS = {
    "render_report": "covis.report.html",
    "write_planning_figures": "covis.report.planning_figures",
}

__all__ = [
    "render_report",
    "write_planning_figures",
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
