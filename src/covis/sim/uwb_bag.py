"""Synthetic UWB teams with known truth: static seeded layouts and a driving case-4 team.

Two generators, both returning the truth and the measurements separately (the truth is
for evaluation only):

- :func:`static_layout`: N nodes uniform in a square, every pair ranged at ``rate_hz``
  with its own random phase (staggered), Gaussian noise, optional NLOS ranges
  (+U(nlos_min_m, nlos_max_m) with probability ``nlos_rate``).
- :func:`driving_team`: the TIERS case-4 layout (seven TurtleBots, their parked poses
  from the first mocap poses of ``tiers-uwb-case4-test1``, rounded; node 8 0.3 m from
  node 5), five robots driving circles at 0.30-0.40 m/s after ``park_s`` seconds, an
  antenna 14 cm behind the body origin, and the noise measured on that recording
  (docs/tiers-uwb-case2.md, "Synthetic driving team"): common offset 0.27 m, per-pair
  offsets N(0, 0.086 m), white sigma 0.03 m, NLOS rate 1 % (+0.5-2 m; none was seen on
  the 21 pairs of the recording, 1 % is a stress margin), 7 Hz per pair.

:func:`write_tiers_bag` writes either as a ROS 2 bag (sqlite3) with the TIERS topic
names: ``/uwb/tof/n_a/n_b/distance`` (sensor_msgs/msg/Range) and
``/vrpn_client_node/turtlebotK/pose`` (geometry_msgs/msg/PoseStamped, 30 Hz), node ids
1-8, so ``configs/tiers-uwb-case4.yaml`` runs on it unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covis.errors import SimulationError

__all__ = ["CASE4_PARKED_XY_YAW", "SyntheticTeam", "driving_team", "path_gauss_markov",
           "static_layout", "write_tiers_bag"]

NS = 1_000_000_000

#: parked TurtleBot poses (x, y, yaw) of the case-4 recording, rounded (layout only)
CASE4_PARKED_XY_YAW: dict[str, tuple[float, float, float]] = {
    "1": (0.42, -0.36, 1.45), "2": (3.36, -0.39, 1.61), "3": (0.62, 2.20, 1.04),
    "4": (3.81, 3.44, -1.75), "5": (0.62, 4.95, 0.79), "6": (6.02, 5.66, -2.48),
    "7": (5.18, 0.53, 1.35),
}


@dataclass(frozen=True)
class SyntheticTeam:
    """Ranges (measurements) and truth of one synthetic run.

    ``ranges``: rows (t_ns, a, b, range_m) in time order.  ``truth_t_ns`` (T,) with
    ``truth_xy_yaw[node]`` (T, 3) body poses; ``antenna_m`` the body-frame lever arm;
    ``nlos``: per range, whether an NLOS error was added (evaluation only).
    """

    ranges: list[tuple[int, str, str, float]]
    nlos: np.ndarray
    truth_t_ns: np.ndarray
    truth_xy_yaw: dict[str, np.ndarray]
    antenna_m: tuple[float, float, float]
    sigma_m: float

    def antenna_xy(self, node: str) -> np.ndarray:
        """(T, 2) antenna positions p + R(yaw) l of ``node``."""
        p = self.truth_xy_yaw[node]
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        lx, ly = self.antenna_m[:2]
        return np.stack([p[:, 0] + c * lx - s * ly, p[:, 1] + s * lx + c * ly], axis=1)


def path_gauss_markov(rng: np.random.Generator, ds_m: np.ndarray, sigma_m: float,
                      length_m: float) -> np.ndarray:
    """A stationary Gauss-Markov error over a path: e_0 ~ N(0, sigma^2), then
    e_k = phi_k e_(k-1) + sqrt(1 - phi_k^2) sigma w_k with phi_k = exp(-ds_k / length).

    ``ds_m[k]`` is the path driven between samples k-1 and k (``ds_m[0]`` unused): with
    no motion the error stays constant, over a long drive it decorrelates."""
    n = len(ds_m)
    out = np.zeros(n)
    if n == 0 or sigma_m == 0.0:
        return out
    w = rng.normal(0.0, sigma_m, n)
    phi = np.exp(-np.asarray(ds_m, dtype=float) / length_m)
    out[0] = w[0]
    for k in range(1, n):
        out[k] = phi[k] * out[k - 1] + math.sqrt(max(1.0 - phi[k] ** 2, 0.0)) * w[k]
    return out


def _pair_ranges(rng: np.random.Generator, t_s: np.ndarray, xy: dict[str, np.ndarray],
                 rate_hz: float, sigma_m: float, offsets: dict[tuple[str, str], float],
                 nlos_rate: float, nlos_min_m: float, nlos_max_m: float,
                 heights_m: dict[str, float] | None = None, *,
                 pair_error_sigma_m: float = 0.0, pair_error_length_m: float = 1.0
                 ) -> tuple[list[tuple[int, str, str, float]], np.ndarray]:
    """Every pair at ``rate_hz`` with a random phase; truth interpolated at each stamp.

    With ``pair_error_sigma_m`` > 0 each pair's range also carries a
    :func:`path_gauss_markov` error over the summed path of its two nodes."""
    names = list(xy)
    rows: list[tuple[int, str, str, float, bool]] = []
    dur = float(t_s[-1])
    for ka in range(len(names)):
        for kb in range(ka + 1, len(names)):
            a, b = names[ka], names[kb]
            phase = rng.uniform(0.0, 1.0 / rate_hz)
            ts = np.arange(phase, dur, 1.0 / rate_hz)
            pa = np.stack([np.interp(ts, t_s, xy[a][:, k]) for k in range(2)], axis=1)
            pb = np.stack([np.interp(ts, t_s, xy[b][:, k]) for k in range(2)], axis=1)
            dz = 0.0 if heights_m is None else heights_m[a] - heights_m[b]
            d = np.sqrt(np.sum((pa - pb) ** 2, axis=1) + dz**2)
            noise = rng.normal(0.0, sigma_m, len(ts))
            if pair_error_sigma_m > 0.0:
                ds = np.zeros(len(ts))
                ds[1:] = (np.linalg.norm(np.diff(pa, axis=0), axis=1)
                          + np.linalg.norm(np.diff(pb, axis=0), axis=1))
                noise = noise + path_gauss_markov(rng, ds, pair_error_sigma_m,
                                                  pair_error_length_m)
            bad = rng.random(len(ts)) < nlos_rate
            extra = rng.uniform(nlos_min_m, nlos_max_m, len(ts))
            z = np.maximum(d + offsets.get((a, b), 0.0) + noise + np.where(bad, extra, 0.0),
                           0.0)
            rows += [(round(t * NS), a, b, float(v), bool(f))
                     for t, v, f in zip(ts, z, bad, strict=True)]
    rows.sort(key=lambda r: r[0])
    return [r[:4] for r in rows], np.array([r[4] for r in rows], dtype=bool)


def static_layout(rng: np.random.Generator, n_nodes: int, *, duration_s: float = 20.0,
                  rate_hz: float = 7.0, sigma_m: float = 0.1, nlos_rate: float = 0.0,
                  nlos_min_m: float = 0.75, nlos_max_m: float = 2.25, side_m: float = 10.0
                  ) -> SyntheticTeam:
    """Parked nodes "0".."N-1" uniform in a ``side_m`` square, all pairs ranged."""
    if n_nodes < 3:
        raise SimulationError(f"a static layout needs at least 3 nodes, got {n_nodes}")
    xy0 = rng.uniform(0.0, side_m, (n_nodes, 2))
    t_s = np.array([0.0, duration_s])
    xy = {str(i): np.repeat(xy0[i][None, :], 2, axis=0) for i in range(n_nodes)}
    ranges, nlos = _pair_ranges(rng, t_s, xy, rate_hz, sigma_m, {}, nlos_rate, nlos_min_m,
                                nlos_max_m)
    truth = {k: np.c_[v, np.zeros(2)] for k, v in xy.items()}
    return SyntheticTeam(ranges, nlos, (t_s * NS).astype(np.int64), truth, (0.0, 0.0, 0.0),
                         sigma_m)


def driving_team(rng: np.random.Generator, *, duration_s: float = 60.0, park_s: float = 5.0,
                 drivers: tuple[str, ...] = ("2", "3", "4", "6", "7"),
                 speed_range_m_s: tuple[float, float] = (0.30, 0.40),
                 antenna_m: tuple[float, float, float] = (-0.14, 0.0, 0.0),
                 sigma_m: float = 0.03, common_offset_m: float = 0.27,
                 pair_offset_sigma_m: float = 0.086, nlos_rate: float = 0.01,
                 rate_hz: float = 7.0, truth_rate_hz: float = 30.0,
                 pair_error_sigma_m: float = 0.0, pair_error_length_m: float = 1.0
                 ) -> SyntheticTeam:
    """The case-4 team with five robots driving circles (radius 1-1.6 m) after ``park_s``.

    ``pair_error_sigma_m`` > 0 adds the correlated mode: a per-pair error that varies
    over the path the pair's nodes drive (:func:`path_gauss_markov`, correlation length
    ``pair_error_length_m``), on top of the constant per-pair offsets."""
    t_s = np.arange(0.0, duration_s + 1e-9, 1.0 / truth_rate_hz)
    truth: dict[str, np.ndarray] = {}
    for k, (x0, y0, yaw0) in CASE4_PARKED_XY_YAW.items():
        pose = np.tile([x0, y0, yaw0], (len(t_s), 1)).astype(float)
        if k in drivers:
            v = rng.uniform(*speed_range_m_s)
            radius = rng.uniform(1.0, 1.6)
            turn = rng.choice([-1.0, 1.0])
            w = turn * v / radius
            tau = np.maximum(t_s - park_s, 0.0)
            yaw = yaw0 + w * tau
            # circle through the parked pose, tangent to the parked heading
            cx, cy = x0 - radius * turn * math.sin(yaw0), y0 + radius * turn * math.cos(yaw0)
            pose[:, 0] = cx + radius * turn * np.sin(yaw)
            pose[:, 1] = cy - radius * turn * np.cos(yaw)
            pose[:, 2] = yaw
        truth[k] = pose
    x5, y5, _ = CASE4_PARKED_XY_YAW["5"]
    truth["8"] = np.tile([x5 + 0.3, y5, 0.0], (len(t_s), 1))
    team = SyntheticTeam([], np.zeros(0, dtype=bool), (t_s * NS).astype(np.int64), truth,
                         antenna_m, sigma_m)
    ant = {k: (team.antenna_xy(k) if k != "8" else truth[k][:, :2]) for k in truth}
    names = sorted(ant)
    offsets = {(a, b): common_offset_m + float(rng.normal(0.0, pair_offset_sigma_m))
               for i, a in enumerate(names) for b in names[i + 1:]}
    ranges, nlos = _pair_ranges(rng, t_s, {k: ant[k] for k in names}, rate_hz, sigma_m,
                                offsets, nlos_rate, 0.5, 2.0,
                                pair_error_sigma_m=pair_error_sigma_m,
                                pair_error_length_m=pair_error_length_m)
    return SyntheticTeam(ranges, nlos, team.truth_t_ns, truth, antenna_m, sigma_m)


def write_tiers_bag(team: SyntheticTeam, path: Path, *, t0_ns: int = 1_700_000_000 * NS,
                    truth_nodes: tuple[str, ...] = ("1", "2", "3", "4", "5", "6", "7")) -> Path:
    """Write ``team`` as a ROS 2 sqlite3 bag with the TIERS case-4 topic names."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Range = ts.types["sensor_msgs/msg/Range"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    path = Path(path)
    if path.exists():
        raise SimulationError(f"{path}: already exists")
    msgs: list[tuple[int, str, str, object]] = []

    def header(t_ns: int) -> Any:
        return Header(stamp=Time(sec=t_ns // NS, nanosec=t_ns % NS), frame_id="")

    for t, a, b, r in team.ranges:
        tt = t0_ns + t
        msgs.append((tt, f"/uwb/tof/n_{a}/n_{b}/distance", "sensor_msgs/msg/Range",
                     Range(header=header(tt), radiation_type=2, field_of_view=0.0,
                           min_range=0.0, max_range=100.0, range=float(r))))
    for k in truth_nodes:
        pose = team.truth_xy_yaw[k]
        for t, (x, y, yaw) in zip(team.truth_t_ns, pose, strict=True):
            tt = t0_ns + int(t)
            q = Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
            msgs.append((tt, f"/vrpn_client_node/turtlebot{k}/pose",
                         "geometry_msgs/msg/PoseStamped",
                         PoseStamped(header=header(tt), pose=Pose(
                             position=Point(x=float(x), y=float(y), z=0.0), orientation=q))))
    msgs.sort(key=lambda m: m[0])
    with Writer(path, version=8) as writer:
        conns: dict[str, object] = {}
        for t, topic, typ, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
            writer.write(conns[topic], t, bytes(ts.serialize_cdr(msg, typ)))  # type: ignore[arg-type]
    return path
