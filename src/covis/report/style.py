"""Shared look of the report figures: robot colours, legends outside the data, PNG size.

- ``robot_color(k)``: 12 distinct colours (tab10, then navy and magenta), so a team of up
  to 12 MAVs gets one colour each; further robots reuse them.
- ``BLIND_SPOT_COLOR``, ``MAPPED_OBSTACLE_COLOR``: scene features, apart from every robot colour;
  ``NEIGHBOURHOOD_STYLE`` (black dashed outline) for neighbourhoods in every figure, and
  ``UGV_COLOR`` / ``FOV_WEDGE_COLOR`` for the UGVs of the planning figures.
- ``legend_outside(ax)``: the legend to the right of the axes, never over the data.
- ``png_bytes(fig)``: the figure as PNG at a resolution that makes it at least
  :data:`MIN_WIDTH_PX` wide.
"""

from __future__ import annotations

import io
import math
from typing import Any

__all__ = ["BLIND_SPOT_COLOR", "FOV_WEDGE_COLOR", "MAPPED_OBSTACLE_COLOR", "MIN_WIDTH_PX",
           "NEIGHBOURHOOD_STYLE", "ROBOT_COLORS", "UGV_COLOR", "legend_outside", "png_bytes",
           "pyplot", "robot_color"]

MIN_WIDTH_PX = 1000

ROBOT_COLORS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
    "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#000080", "#ff00ff",
)

# Scene features: kept apart from every robot colour (a test checks the distance).
BLIND_SPOT_COLOR = "#ffd700"        # gold
MAPPED_OBSTACLE_COLOR = "#000000"   # black, hatched (true boxes: black outline only)
# Neighbourhoods: black dashed outlines in every figure; UGVs in the planning figures:
# black squares with a grey FoV wedge (no robot colour is reused for them).
NEIGHBOURHOOD_STYLE: dict[str, Any] = {"fill": False, "color": "k", "ls": "--", "lw": 1.2}
UGV_COLOR = "#000000"
FOV_WEDGE_COLOR = "0.55"


def robot_color(k: int) -> str:
    return ROBOT_COLORS[k % len(ROBOT_COLORS)]


def pyplot() -> Any:
    """matplotlib.pyplot with the Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def legend_outside(ax: Any, **kw: Any) -> Any:
    """The axes' legend placed to the right of the axes (outside the data)."""
    if not ax.get_legend_handles_labels()[0]:
        return None
    opts = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0,
            "fontsize": 8, "frameon": False}
    opts.update(kw)
    return ax.legend(**opts)


def png_bytes(fig: Any, *, min_width_px: int = MIN_WIDTH_PX) -> bytes:
    """The figure as PNG (tight bounding box), at least ``min_width_px`` wide."""
    plt = pyplot()
    dpi = 100
    for _ in range(4):   # text extents do not scale exactly with the dpi: measure at it
        fig.set_dpi(dpi)
        fig.canvas.draw()
        bbox = fig.get_tightbbox(fig.canvas.get_renderer())
        width_px = (max(float(bbox.width), 1e-3) + 0.2) * dpi   # the tight box plus padding
        if width_px >= min_width_px + 2:
            break
        dpi = math.ceil(dpi * (min_width_px + 2) / width_px) + 1
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)
    return buf.getvalue()
