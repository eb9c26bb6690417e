"""The files ``covis localize`` writes from the estimates (no truth in here).

``positions.csv`` and ``rigidity.csv`` are streamed and flushed epoch by epoch, so what
was written stays valid if a later message is bad; the TUM trajectories are written
atomically at the end.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from covis.io.atomic import write_atomic
from covis.io.tum import format_tum
from covis.localization import HealthRecord, LocalizationResult
from covis.stamps import stamp_text

__all__ = ["POSITIONS_HEADER", "RIGIDITY_HEADER", "EpochWriters", "clear_trajectories",
           "rigidity_eigenvalue_computed", "rigidity_eigenvalue_text", "write_trajectories"]

POSITIONS_HEADER = ["t", "node", "x", "y", "sigma_x_m", "sigma_y_m", "frame"]
RIGIDITY_HEADER = ["t", "n_nodes", "n_edges", "connected", "algebraic_connectivity",
                   "rigidity_eigenvalue", "infinitesimally_rigid", "state"]


def rigidity_eigenvalue_computed(health: HealthRecord, positions_xy: Mapping[str, object]
                                 ) -> bool:
    """Whether the epoch's ``rigidity_eigenvalue`` is a computed one.

    The eigenvalue needs a layout: the localizers report 0.0 when they have none yet (no
    realized positions, fewer than 3 nodes or no pair) and NaN never; a computed 0 is a
    flexible framework.  A positive value is always computed; a zero one only with a
    layout (positions) of 3 or more nodes and at least one pair.
    """
    lam = health.rigidity_eigenvalue
    if not math.isfinite(lam):
        return False
    return lam != 0.0 or (health.n_nodes >= 3 and health.n_edges > 0 and bool(positions_xy))


def rigidity_eigenvalue_text(health: HealthRecord, positions_xy: Mapping[str, object]) -> str:
    """The ``rigidity_eigenvalue`` field of rigidity.csv: empty when not computed
    (:func:`rigidity_eigenvalue_computed`), else the value (``%.6g``; 0 = flexible)."""
    if not rigidity_eigenvalue_computed(health, positions_xy):
        return ""
    return f"{health.rigidity_eigenvalue:.6g}"


class EpochWriters:
    """positions.csv and rigidity.csv, one row block per epoch.

    positions.csv: ``t,node,x,y,sigma_x_m,sigma_y_m,frame``; the sigmas are the
    localizer's per-node 1-sigma (empty where it gives none), ``frame`` is ``antenna``
    (the UWB antenna's position) or ``body`` (the body origin, lever arm applied).
    rigidity.csv: ``state`` is the localizer's (AMBIGUOUS: rigid but some nodes can flip);
    ``rigidity_eigenvalue`` is empty in epochs where the localizer computed none (no layout
    yet), 0 where it computed a flexible framework (:func:`rigidity_eigenvalue_text`).
    """

    def __init__(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.pos_f = (out / "positions.csv").open("w", newline="")
        self.rig_f = (out / "rigidity.csv").open("w", newline="")
        self.pos = csv.writer(self.pos_f)
        self.rig = csv.writer(self.rig_f)
        self.pos.writerow(POSITIONS_HEADER)
        self.rig.writerow(RIGIDITY_HEADER)
        self.pos_f.flush()
        self.rig_f.flush()

    def write(self, res: LocalizationResult) -> None:
        h = res.health
        t = f"{res.t_s:.6f}" if res.t_ns is None else stamp_text(res.t_ns)   # exact stamps
        self.rig.writerow([t, h.n_nodes, h.n_edges, int(h.connected),
                           f"{h.algebraic_connectivity:.6g}",
                           rigidity_eigenvalue_text(h, res.positions_xy),
                           int(h.infinitesimally_rigid), h.state.value])
        for node, p in res.positions_xy.items():
            sig = res.sigma_xy_m.get(node)
            s_xy = ["", ""] if sig is None else [f"{sig[0]:.6f}", f"{sig[1]:.6f}"]
            self.pos.writerow([t, node, f"{p[0]:.6f}", f"{p[1]:.6f}", *s_xy,
                               res.frame.get(node, "antenna")])
        self.pos_f.flush()
        self.rig_f.flush()

    def close(self) -> None:
        self.pos_f.close()
        self.rig_f.close()


def clear_trajectories(out_dir: Path) -> None:
    """Remove the TUM files of an earlier run in ``out_dir/trajectories`` (a run rewrites
    every output: a node it does not estimate must not keep another run's trajectory)."""
    for path in (Path(out_dir) / "trajectories").glob("*.tum"):
        path.unlink()


def write_trajectories(out_dir: Path, results: Sequence[LocalizationResult]) -> None:
    """``trajectories/<node>.tum``: x, y, fused height; identity orientation until poses exist."""
    traj: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = defaultdict(list)
    for res in results:
        for n, p in res.positions_xy.items():
            pose = res.poses.get(n)
            if pose is not None:
                traj[n].append((res.t_s, pose.position_xyz, pose.orientation_wxyz))
            else:
                h = res.altitude[n].height_m if n in res.altitude else 0.0
                traj[n].append((res.t_s, np.array([p[0], p[1], h]), np.array([1.0, 0, 0, 0])))
    for n, rows in traj.items():
        write_atomic(out_dir / "trajectories" / f"{n}.tum",
                     format_tum(np.array([r[0] for r in rows]), np.stack([r[1] for r in rows]),
                                np.stack([r[2] for r in rows])))
