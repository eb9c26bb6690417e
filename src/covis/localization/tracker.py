"""Range tracker: an extended Kalman filter over asynchronous UWB ranges of moving robots.

The algorithm, one step per call (:meth:`RangeTracker.add_ranges`, :meth:`estimate`):

1. **Collect, then place.**  Ranges are collected until every node can be placed
   (:mod:`covis.localization.tracker_init`: multilateration against the anchors, or MDS +
   Huber least squares on the pair medians when there are fewer than three anchors).
2. **Predict** every node to the newest range stamp of a short slice (``slice_s``):
   a parked node is a slow random walk, a driving node has constant velocity with a white
   acceleration (``accel_sigma_m_per_s2_sqrt_hz``); the mode switches per node (below).
   Anchors are states too (their survey is a prior of ``position_sigma_m``), so a survey
   error is absorbed and reported, not forced on the tags.
3. **Each range at its own stamp.**  A range stamped ``t_k`` in a slice ending at ``t``
   is predicted from the antenna positions at ``t_k`` (p + v (t_k - t), exact under the
   motion model), so no range is binned to an epoch.  With a known heading the antenna is
   at p + R(yaw) l and the state is the body origin.
4. **Gate, then weigh.**  Innovations beyond ``gate_sigma`` are gated (counted; positive
   ones as NLOS), those beyond ``huber_sigma`` are down-weighted (Huber); a node whose
   ranges are all gated ``reacquire_after`` times in a row is re-acquired (its position
   covariance inflated) so a wrong lock cannot last.
5. **Update** the state with the accepted ranges of the slice jointly; the range bias
   (antenna delay: one common offset, or one per node) is a state, calibrated from the
   ranges being processed.  In teams of more than ``local_update_above_nodes`` nodes the
   update is local: a chunk of ranges (grouped along the range graph) moves only the
   states it touches, a Schmidt-Kalman update whose cross-covariances with all other
   states stay exact, so a chunk costs O(n l m) instead of O(n^2 m).
6. **Switch motion mode** per node from a velocity fitted to its own recent ranges (the
   others held at their estimates; a constant per-pair offset of a parked node does not
   look like a velocity): a parked node starts moving when v = 0 fails a chi-square(2)
   test over ``start_window_s`` and |v| > 2 ``stop_speed_m_s``, or when its gated fraction
   over ``motion_window_s`` exceeds ``move_fraction`` (velocity covariance opened); a
   driving node parks when two tests agree over the last ``stop_after_s``: its estimate
   moved less than ``stop_speed_m_s * stop_after_s`` + 3 sigma (capped at twice the range
   sigma), and the fitted velocity is below ``stop_speed_m_s`` + 2 sigma_v (sigma_v at
   most 2 ``stop_speed_m_s``).
7. **Report health** (:mod:`covis.localization.tracker_health`): LOCALIZED only when the
   window's graph (anchor pairs joined) is globally rigid and every node's innovations
   pass the median-NIS chi-square test (limit scaled by ``nis_factor``) and every range
   offset state stays within its prior (an offset absorbs the innovations it causes, so
   the NIS test cannot see a runaway offset) and no node's position is fixed by the
   offsets' prior rather than by the ranges (``offset_trade_factor``); otherwise
   WAIT_CONNECTED, WAIT_RIGID, AMBIGUOUS (with the nodes that can flip, or those an
   offset can trade against) or INCONSISTENT (with the nodes that fail, and
   ``offsets_off_prior``).

The range noise sigma is re-estimated from the innovations (median of nu^2 minus the
predicted part, which is robust to a few NLOS ranges), floored at ``range_sigma_min_m``.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from operator import attrgetter
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy import linalg, sparse

from covis.errors import LocalizationError
from covis.graph import is_connected
from covis.localization.tracker_health import (
    WindowGraphCache,
    median_nis_limits,
    offset_trade_ratio,
    planar_gauge_basis,
)
from covis.localization.tracker_init import initial_positions

__all__ = [
    "RangeSample",
    "RangeTracker",
    "TrackerConfig",
    "TrackerEstimate",
    "TrackerNode",
    "TrackerState",
    "track",
]

NS = 1_000_000_000

log = logging.getLogger(__name__)

#: most ranges in one joint update (larger slices are updated in chunks: the
#: triangular solve costs m^2 n per chunk)
UPDATE_CHUNK = 200

#: most ranges in one local (Schmidt) update: smaller chunks touch fewer states
LOCAL_CHUNK = 128

#: local updates: runs of touched states closer than this many states are merged (the
#: states between are updated too, exactly: fewer, larger BLAS products)
RUN_GAP = 4

#: the arrays of state indices (re-mapped when a local update re-lays the state out)
STATE_INDEX_ATTRS = ("pos_idx", "vel_idx", "bias_idx")

#: the prediction updates the columns of the driving nodes' states in place while their
#: number times this is below the state dimension (else through one transpose copy)
COLUMN_OP_FACTOR = 4

#: period of the parked nodes' velocity tests (s)
VELOCITY_CHECK_S = 0.2
START_CHI2 = 13.8    # chi-square(2) at 1e-3: the parked hypothesis (v = 0) rejected

#: period of the re-ordering of the nodes along the range graph (local updates, s)
ORDER_PERIOD_S = 5.0


def _chi2_2d(v: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """v^T cov^-1 v per row of (n, 2) vectors and (n, 2, 2) covariances."""
    a, b, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    det = np.maximum(a * d - b * b, 1e-300)
    return np.asarray((d * v[:, 0] ** 2 - 2.0 * b * v[:, 0] * v[:, 1] + a * v[:, 1] ** 2) / det)


def _group_medians(groups: Sequence[Sequence[float]]) -> np.ndarray:
    """The median of each (non-empty) group, as :func:`numpy.median` (one sort for all)."""
    cnt = np.fromiter(map(len, groups), np.int64, len(groups))
    vals = np.fromiter(itertools.chain.from_iterable(groups), float, int(cnt.sum()))
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    vals = vals[np.lexsort((vals, np.repeat(np.arange(len(groups)), cnt)))]
    return np.asarray(0.5 * (vals[start + (cnt - 1) // 2] + vals[start + cnt // 2]))


class TrackerState(StrEnum):
    WAIT_CONNECTED = "WAIT_CONNECTED"
    WAIT_RIGID = "WAIT_RIGID"
    AMBIGUOUS = "AMBIGUOUS"
    INCONSISTENT = "INCONSISTENT"
    LOCALIZED = "LOCALIZED"


class TrackerConfig(BaseModel):
    """Tuning of the range tracker (one config serves parked and driving robots)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    range_sigma_m: float = Field(default=0.10, gt=0, description="initial range noise")
    range_sigma_min_m: float = Field(default=0.03, gt=0, description="floor of the adapted sigma")
    adapt_sigma: bool = True
    motion: Literal["adaptive", "moving", "static"] = "adaptive"
    accel_sigma_m_per_s2_sqrt_hz: float = Field(default=0.5, gt=0)
    static_sigma_m_per_sqrt_s: float = Field(default=0.002, ge=0)
    move_fraction: float = Field(default=0.3, gt=0, le=1)
    motion_window_s: float = Field(default=0.5, gt=0, description=(
        "window of the gated-fraction test (parked -> driving)"))
    start_window_s: float = Field(default=1.0, gt=0, description=(
        "window of the velocity fit that wakes a parked node (parked -> driving when "
        "v = 0 fails its chi-square(2) test at 1e-3 and |v| > 2 stop_speed_m_s)"))
    stop_speed_m_s: float = Field(default=0.04, ge=0)
    stop_after_s: float = Field(default=1.5, gt=0, description=(
        "window of the two parking tests (and the shortest drive; at most window_s of "
        "ranges are kept): the estimate moved less than stop_speed_m_s * stop_after_s + "
        "3 sigma, and the fitted |v| < stop_speed_m_s + 2 sigma_v (sigma_v <= 2 "
        "stop_speed_m_s)"))
    bias: Literal["common", "per_node", "per_pair", "none"] = "common"
    bias_prior_m: float = 0.0
    bias_prior_sigma_m: float = Field(default=0.5, gt=0)
    bias_walk_m_per_sqrt_s: float = Field(default=0.0005, ge=0)
    pair_error_sigma_m: float = Field(default=0.0, ge=0, description=(
        "sigma of the per-pair range error (0: none): the part of a pair's range error "
        "that is not white (antenna pattern, multipath of the pair's geometry); its "
        "ranges within one correlation window count as one (inflated variance)"))
    pair_error_length_m: float = Field(default=1.0, gt=0, description=(
        "correlation length of the per-pair error over the summed path of its two nodes"))
    pair_error_tau_s: float = Field(default=10.0, gt=0, description=(
        "longest correlation window (parked pairs)"))
    gate_sigma: float = Field(default=4.0, gt=0)
    huber_sigma: float = Field(default=2.0, gt=0)
    reacquire_after: int = Field(default=12, ge=1)
    init_s: float = Field(default=1.0, ge=0, description="ranges collected before placing")
    slice_s: float = Field(default=0.05, gt=0)
    window_s: float = Field(default=2.0, gt=0, description="health window")
    chi2_alpha: float = Field(default=1e-3, gt=0, lt=1)
    nis_factor: float = Field(default=4.0, ge=1, description=(
        "a node is inconsistent when its median NIS exceeds this many times the chi-square "
        "limit: real ranges carry per-pair offsets of about the noise sigma, so a node "
        "must be off by about twice the team's typical residual to fail"))
    offset_trade_factor: float = Field(default=5.0, gt=1, description=(
        "with range-offset states, a node whose single-epoch position sigma with the "
        "offsets free (inside their prior) exceeds this many times the sigma with the "
        "offsets known is fixed by the offset prior, not by the ranges: AMBIGUOUS "
        "(tracker_health.offset_trade_ratio; the factor of the 5x-CRLB rule)"))
    init_position_sigma_m: float = Field(default=0.3, gt=0)
    local_update_above_nodes: int = Field(default=64, ge=2, description=(
        "with more nodes than this, each chunk of ranges updates only the states its "
        "ranges touch (a Schmidt-Kalman update: the cross-covariances with every other "
        "state stay exact, the other states are left as they are): O(n l m) per chunk "
        "of m ranges touching l states instead of O(n^2 m); ranges are grouped by a "
        "bandwidth-reducing order of the range graph so a chunk touches few nodes"))


@dataclass(frozen=True)
class TrackerNode:
    """One UWB node: an anchor when ``position_xyz`` is set (its survey, sigma per axis)."""

    name: str
    position_xyz: tuple[float, float, float] | None = None
    position_sigma_m: float = 0.05
    height_m: float = 0.0
    antenna_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def is_anchor(self) -> bool:
        return self.position_xyz is not None


@dataclass(frozen=True)
class RangeSample:
    """One two-way range between nodes ``a`` and ``b`` at its own stamp (integer ns)."""

    t_ns: int
    a: str
    b: str
    range_m: float


@dataclass(frozen=True)
class TrackerEstimate:
    """The tracker's output at one epoch: positions with 1-sigma, state and why."""

    t_ns: int
    state: TrackerState
    positions_xy: dict[str, np.ndarray]
    sigma_xy_m: dict[str, np.ndarray]
    frame: dict[str, Literal["antenna", "body"]]
    moving: dict[str, bool]
    ambiguous_nodes: tuple[str, ...] = ()
    inconsistent_nodes: tuple[str, ...] = ()
    range_bias_m: dict[str, float] = field(default_factory=dict)
    range_sigma_m: float = math.nan
    anchor_residual_sigma: dict[str, float] = field(default_factory=dict)
    nlos_rejected: int = 0
    short_rejected: int = 0
    reacquired: int = 0
    window_pairs: int = 0
    offsets_off_prior: tuple[str, ...] = ()
    offset_traded_nodes: tuple[str, ...] = ()


@dataclass
class _RangeLog:
    """Innovations of the recent ranges (for mode switching and the health test)."""

    t_ns: list[np.ndarray] = field(default_factory=list)
    ia: list[np.ndarray] = field(default_factory=list)
    ib: list[np.ndarray] = field(default_factory=list)
    nis: list[np.ndarray] = field(default_factory=list)
    gated: list[np.ndarray] = field(default_factory=list)
    z: list[np.ndarray] = field(default_factory=list)
    # the concatenated columns of the chunks held (None: changed since)
    _cat: list[np.ndarray] | None = None

    def append(self, t: np.ndarray, ia: np.ndarray, ib: np.ndarray, nis: np.ndarray,
               gated: np.ndarray, z: np.ndarray) -> None:
        for name, v in (("t_ns", t), ("ia", ia), ("ib", ib), ("nis", nis), ("gated", gated),
                        ("z", z)):
            getattr(self, name).append(v)
        self._cat = None

    def since(self, t0_ns: int) -> tuple[np.ndarray, ...]:
        """Concatenated (t, ia, ib, nis, gated, z) from ``t0_ns`` on (older chunks
        dropped); the concatenation is kept until the chunks change."""
        while self.t_ns and self.t_ns[0][-1] < t0_ns:
            for name in ("t_ns", "ia", "ib", "nis", "gated", "z"):
                getattr(self, name).pop(0)
            self._cat = None
        if not self.t_ns:
            z = np.zeros(0)
            return z.astype(np.int64), z.astype(np.int64), z.astype(np.int64), z, z > 0, z
        if self._cat is None:
            self._cat = [np.concatenate(getattr(self, k))
                         for k in ("t_ns", "ia", "ib", "nis", "gated", "z")]
        cols = self._cat
        keep = cols[0] >= t0_ns
        return tuple(c[keep] for c in cols)


class _IndexOrMinus1(dict[str, int]):
    """Node name -> index, -1 for an unknown name (a lookup without a Python call)."""

    def __missing__(self, key: str) -> int:
        return -1


class RangeTracker:
    """EKF over asynchronous ranges; see the module docstring for the steps."""

    def __init__(self, nodes: Sequence[TrackerNode], config: TrackerConfig | None = None
                 ) -> None:
        if len(nodes) < 2:
            raise LocalizationError("the tracker needs at least two nodes")
        names = [n.name for n in nodes]
        if len(set(names)) != len(names):
            raise LocalizationError("tracker node names must be unique")
        self.cfg = config or TrackerConfig()
        self.nodes = list(nodes)
        self.index = {n: k for k, n in enumerate(names)}
        self._index_or_minus1 = _IndexOrMinus1(self.index)
        self.anchor = np.array([n.is_anchor for n in nodes])
        self.z_m = np.array([n.position_xyz[2] if n.position_xyz is not None else n.height_m
                             for n in nodes])
        self.lever_xy = np.array([n.antenna_m[:2] for n in nodes], dtype=float)
        self.lever_z = np.array([n.antenna_m[2] for n in nodes], dtype=float)
        # state layout: node blocks (x, y[, vx, vy]), then the bias states
        self.pos_idx = np.zeros((len(nodes), 2), dtype=np.int64)
        self.vel_idx = np.full((len(nodes), 2), -1, dtype=np.int64)
        k = 0
        for i, n in enumerate(nodes):
            self.pos_idx[i] = (k, k + 1)
            k += 2
            if not n.is_anchor:
                self.vel_idx[i] = (k, k + 1)
                k += 2
        nn = len(nodes)
        n_bias = {"common": 1, "per_node": nn, "per_pair": nn * (nn - 1) // 2,
                  "none": 0}[self.cfg.bias]
        self.bias_idx = np.arange(k, k + n_bias)
        self.dim = k + n_bias
        self.x = np.zeros(self.dim)
        self.P = np.eye(self.dim) * 1e-6
        self.t_ns: int | None = None
        self.placed = np.zeros(len(nodes), dtype=bool)
        # a node is driving until it is seen parked (a parked node in the driving model is
        # only noisier; a driving node in the parked model can lock onto a wrong place)
        self.moving = ~self.anchor & (self.cfg.motion != "static")
        self.yaw_rad = np.full(len(nodes), np.nan)
        self._lever_w = np.zeros((len(nodes), 2))   # R(yaw) l per node (0 without heading)
        self._lever_var = np.zeros(len(nodes))       # |l|^2 sigma_yaw^2 per node (m^2)
        self.sigma_m = self.cfg.range_sigma_m
        self._sigma_nu2: deque[np.ndarray] = deque(maxlen=40)
        self._sigma_hph: deque[np.ndarray] = deque(maxlen=40)
        self._since_sigma = 0
        self._log = _RangeLog()
        self._gated_run = np.zeros(len(nodes), dtype=np.int64)
        self._history: list[deque[tuple[int, np.ndarray]]] = [deque() for _ in nodes]
        # (stamp, every node's antenna position estimate (n, 2)) at each mode switch
        self._track_log: deque[tuple[int, np.ndarray]] = deque()
        self._graph_cache = WindowGraphCache(len(nodes), [i for i, n in enumerate(nodes)
                                                          if n.is_anchor])
        self._nis_limit_memo: dict[int, float] = {}
        self._offset_limit: float | None = None
        # (stamp, range sigma, nodes) of the last offset-trade check
        self._trade_memo: tuple[int, float, list[int]] | None = None
        self._warned: set[int] = set()
        self._last_check_ns = -(2**62)
        # (stamps, pair codes i n + j) of each add_ranges call, pruned at the health horizon
        self._pair_log: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._pair_log_appends = 0
        # ((horizon, appends), (codes, counts)) of the last _window_pairs
        self._upper_memo: np.ndarray | None = None
        self._window_memo: tuple[tuple[int, int], tuple[np.ndarray, np.ndarray]] | None = None
        self._pair_horizon_ns = -(2**62)
        self._pairs_ever: set[int] = set()
        self._collected: dict[tuple[int, int], list[float]] = {}
        self._collected_counts: dict[tuple[int, int], list[float]] = {}
        self._t_first: int | None = None
        self.local_update = len(nodes) > self.cfg.local_update_above_nodes
        self._rank = np.arange(len(nodes))
        self._rank_t_ns = -(2**62)
        self._layout_key: bytes | None = None
        self._n_layout_active = self.dim
        self.nlos_rejected = 0
        self.short_rejected = 0
        self.reacquired = 0
        for i, n in enumerate(nodes):
            if n.position_xyz is not None:
                p = self.pos_idx[i]
                self.x[p] = n.position_xyz[:2]
                self.P[p, p] = n.position_sigma_m**2
                self.placed[i] = True
        b0 = self.cfg.bias_prior_m / (2.0 if self.cfg.bias == "per_node" else 1.0)
        self.x[self.bias_idx] = b0
        self.P[self.bias_idx, self.bias_idx] = self.cfg.bias_prior_sigma_m**2
        # per pair (i, j): the variance a declared offset survey leaves (None: no survey)
        self._survey_var: np.ndarray | None = None

    # ---- inputs -------------------------------------------------------------------
    def set_pair_offset_variance(self, var: Mapping[tuple[str, str], float]) -> None:
        """The variance a declared offset survey (:mod:`covis.localization.range_survey`)
        leaves on each pair's offset: an error every range of the pair shares for the whole
        recording, weighted like the per-pair error (:meth:`_pair_error_var`) over
        ``pair_error_tau_s`` windows whatever the nodes do.  Pairs not named: 0."""
        n = len(self.nodes)
        m = np.zeros((n, n))
        for (a, b), v in var.items():
            i, j = self.index[a], self.index[b]
            m[i, j] = m[j, i] = float(v)
        self._survey_var = m if np.any(m > 0) else None

    def set_heading(self, node: str, yaw_rad: float, sigma_rad: float = 0.0) -> None:
        """The node's heading (from its odometry/VIO/IMU) with its 1-sigma; the state
        becomes its body origin.  The heading's uncertainty moves the antenna by about
        ``|l| sigma_rad``, added to the variance of the node's ranges."""
        i = self.index[node]
        self.yaw_rad[i] = yaw_rad
        self._lever_w[i] = self._lever_world(i)
        self._lever_var[i] = float(np.sum(self.lever_xy[i] ** 2)) * sigma_rad**2

    def frame_of(self, i: int) -> Literal["antenna", "body"]:
        return "body" if math.isfinite(self.yaw_rad[i]) else "antenna"

    def add_ranges(self, ranges: Sequence[RangeSample]) -> None:
        """Process ranges (in stamp order) in slices of ``slice_s``."""
        if not ranges:
            return
        m = len(ranges)
        idx = self._index_or_minus1.__getitem__
        t = np.fromiter(map(attrgetter("t_ns"), ranges), np.int64, m)
        ia = np.fromiter(map(idx, map(attrgetter("a"), ranges)), np.int64, m)
        ib = np.fromiter(map(idx, map(attrgetter("b"), ranges)), np.int64, m)
        z = np.fromiter(map(attrgetter("range_m"), ranges), float, m)
        self.add_range_arrays(t, ia, ib, z)

    def add_range_arrays(self, t: np.ndarray, ia: np.ndarray, ib: np.ndarray, z: np.ndarray
                         ) -> None:
        """:meth:`add_ranges` of ranges given as arrays: stamps (integer ns, in order),
        the two node indices (-1: unknown, ignored) and the ranges (m)."""
        if len(t) == 0:
            return
        with np.errstate(invalid="ignore"):
            ok = (ia >= 0) & (ib >= 0) & (ia != ib) & (z > 0.0) & np.isfinite(z)
        t, z = t[ok], z[ok]
        lo, hi = np.minimum(ia[ok], ib[ok]), np.maximum(ia[ok], ib[ok])
        if len(t) == 0:
            return
        if self._t_first is None:
            self._t_first = int(t[0])
        codes = lo * len(self.nodes) + hi
        self._pair_log.append((t, codes))
        self._pair_log_appends += 1
        self._pairs_ever.update(np.unique(codes).tolist())
        # a slice holds the ranges within slice_s of its first one
        slice_ns = int(self.cfg.slice_s * NS)
        in_order = bool(np.all(t[1:] >= t[:-1]))
        tl = t.tolist()
        start = 0
        while start < len(tl):
            t0 = tl[start]
            if in_order:
                end = int(np.searchsorted(t, t0 + slice_ns, side="right"))
            else:
                end = start + 1
                while end < len(tl) and tl[end] - t0 <= slice_ns:
                    end += 1
            self._process(t[start:end], lo[start:end], hi[start:end], z[start:end])
            start = end

    def _window_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Codes (i n + j, sorted) of the pairs ranged since the last health horizon, and
        their counts (kept until the horizon moves or ranges are added; read-only)."""
        h = self._pair_horizon_ns
        key = (h, self._pair_log_appends)
        if self._window_memo is not None and self._window_memo[0] == key:
            return self._window_memo[1]
        while self._pair_log and self._pair_log[0][0][-1] < h:
            self._pair_log.popleft()
        if not self._pair_log:
            u = cnt = np.zeros(0, dtype=np.int64)
        else:
            t = np.concatenate([c[0] for c in self._pair_log])
            codes = np.concatenate([c[1] for c in self._pair_log])
            u, cnt = np.unique(codes[t >= h], return_counts=True)
        self._window_memo = (key, (u, cnt))
        return u, cnt

    def _window_pair_array(self) -> np.ndarray:
        n = len(self.nodes)
        u, _ = self._window_pairs()
        return np.stack([u // n, u % n], axis=1).astype(np.int64).reshape(-1, 2)

    # ---- steps --------------------------------------------------------------------
    def _process(self, t: np.ndarray, ia: np.ndarray, ib: np.ndarray, z: np.ndarray) -> None:
        if not self.placed.all():
            for i, j, r in zip(ia.tolist(), ib.tolist(), z.tolist(), strict=True):
                self._collected.setdefault((i, j), []).append(r)
            self._try_place(int(t[-1]))
        t_ref = int(t.max())
        if self.t_ns is None:
            return
        self._predict(max(t_ref, self.t_ns))
        use = self.placed[ia] & self.placed[ib]
        if use.any():
            self._update(t[use], ia[use], ib[use], z[use])

    def _try_place(self, t_ns: int) -> None:
        """Step 1: place the nodes once enough ranges are collected."""
        assert self._t_first is not None
        if (t_ns - self._t_first) < self.cfg.init_s * NS and self.t_ns is None:
            return
        n = len(self.nodes)
        pairs = np.array(sorted(self._collected), dtype=np.int64).reshape(-1, 2)
        if len(pairs) == 0:
            return
        bias = self._bias_of(pairs[:, 0], pairs[:, 1])
        med = _group_medians([self._collected[(int(i), int(j))] for i, j in pairs]) - bias
        dz = self._antenna_z(pairs[:, 0]) - self._antenna_z(pairs[:, 1])
        horiz = np.sqrt(np.maximum(med**2 - dz**2, 1e-6))
        anchors = {i: self.x[self.pos_idx[i]] for i in range(n) if self.placed[i]}
        if self.t_ns is None:
            n_anchor = int(self.anchor.sum())
            if n_anchor < 3:
                aug = pairs
                if not is_connected(n, aug):
                    return
                state, _ = self._graph_cache.state(aug, True, list_flips=False)
                if state not in ("UNIQUE", "UNIQUE_RELATIVE"):
                    return
            try:
                pos = initial_positions(n, pairs, horiz, anchors)
            except LocalizationError:
                return
        else:
            keep = self.placed[pairs[:, 0]] | self.placed[pairs[:, 1]]
            pos = initial_positions(n, pairs[keep], horiz[keep],
                                    {i: self.x[self.pos_idx[i]] for i in range(n)
                                     if self.placed[i]}) if len(anchors) >= 3 else {}
        new = [i for i in pos if not self.placed[i]]
        if not new and self.t_ns is not None:
            return
        self._collected_counts = {k: list(v) for k, v in self._collected.items()}
        s0 = self.cfg.init_position_sigma_m
        for i in new:
            p, v = self.pos_idx[i], self.vel_idx[i]
            self.x[p] = pos[i] - self._lever_world(i)
            self.P[p, :] = 0.0
            self.P[:, p] = 0.0
            self.P[p, p] = s0**2
            if v[0] >= 0:
                self.P[v, :] = 0.0
                self.P[:, v] = 0.0
                self.P[v, v] = 0.3**2 if self.moving[i] else 1e-6
            self.placed[i] = True
            for key in list(self._collected):
                if i in key and self.placed[key[0]] and self.placed[key[1]]:
                    del self._collected[key]
        if self.t_ns is None:
            self._initial_covariance(pairs, np.array([len(self._collected_counts[(int(i), int(j))])
                                                      for i, j in pairs]))
            self.t_ns = t_ns

    def _initial_covariance(self, pairs: np.ndarray, counts: np.ndarray) -> None:
        """Covariance of the first placement: the information of the pair medians.

        Each pair median carries ``count / (1.57 sigma^2)`` (the median's efficiency), the
        bias its prior, the anchors their surveys; a weak isotropic prior of
        ``init_position_sigma_m`` bounds the gauge directions.  Inflated x4 (linearization
        at a median fit).
        """
        n = len(self.nodes)
        ok = self.placed[pairs[:, 0]] & self.placed[pairs[:, 1]]
        pairs, counts = pairs[ok], counts[ok]
        ia, ib = pairs[:, 0], pairs[:, 1]
        pa, pb = self.x[self.pos_idx[ia]], self.x[self.pos_idx[ib]]
        dxy = pa - pb
        dz = self._antenna_z(ia) - self._antenna_z(ib)
        d = np.maximum(np.sqrt(np.sum(dxy**2, axis=1) + dz**2), 1e-6)
        u = dxy / d[:, None]
        cols = np.concatenate([self.pos_idx.ravel(), self.bias_idx])
        where = {int(c): k for k, c in enumerate(cols)}
        J = np.zeros((len(pairs), len(cols)))
        rows = np.arange(len(pairs))
        for idx, sgn in ((ia, 1.0), (ib, -1.0)):
            for c in range(2):
                J[rows, [where[int(v)] for v in self.pos_idx[idx, c]]] += sgn * u[:, c]
        if self.cfg.bias == "common":
            J[:, -1] = 1.0
        elif self.cfg.bias == "per_node":
            J[rows, [where[int(v)] for v in self.bias_idx[ia]]] += 1.0
            J[rows, [where[int(v)] for v in self.bias_idx[ib]]] += 1.0
        elif self.cfg.bias == "per_pair":
            J[rows, [where[int(v)] for v in self._pair_bias_idx(ia, ib)]] = 1.0
        # a pair median is worth at most one window of the per-pair error
        w = counts / (1.57 * self.sigma_m**2 + counts * self.cfg.pair_error_sigma_m**2)
        info = (J * w[:, None]).T @ J
        prior = np.full(len(cols), 1.0 / self.cfg.init_position_sigma_m**2)
        prior[2 * n:] = 1.0 / self.cfg.bias_prior_sigma_m**2
        for i in np.flatnonzero(self.anchor):
            prior[[where[int(v)] for v in self.pos_idx[i]]] = 1.0 / self.nodes[i].position_sigma_m**2
        cov = 4.0 * np.linalg.inv(info + np.diag(prior))
        self.P[np.ix_(cols, cols)] = cov

    def _predict(self, t_ns: int) -> None:
        """Step 2: motion models up to ``t_ns`` (parked: random walk; driving: CV)."""
        assert self.t_ns is not None
        dt = (t_ns - self.t_ns) / NS
        if dt <= 0.0:
            return
        mov = np.flatnonzero(self.moving & ~self.anchor & self.placed)
        if len(mov):
            pi, vi = self.pos_idx[mov].ravel(), self.vel_idx[mov].ravel()
            self.x[pi] += dt * self.x[vi]
            # F P F^T: a row operation, then the same on the columns, either as a column
            # gather and scatter (a few driving nodes in a large state) or as a row
            # operation around one transpose copy (a column gather and scatter of a
            # C-ordered matrix costs several times a row operation; the copy, the whole
            # matrix)
            self.P[pi, :] += dt * self.P[vi, :]
            if len(pi) * COLUMN_OP_FACTOR < self.dim:
                self.P[:, pi] += dt * self.P[:, vi]
            else:
                self.P = np.ascontiguousarray(self.P.T)
                self.P[pi, :] += dt * self.P[vi, :]
            q = self.cfg.accel_sigma_m_per_s2_sqrt_hz**2
            self.P[pi, pi] += q * dt**3 / 3.0
            self.P[pi, vi] += q * dt**2 / 2.0
            self.P[vi, pi] += q * dt**2 / 2.0
            self.P[vi, vi] += q * dt
        sta = np.flatnonzero(~self.moving & ~self.anchor & self.placed)
        if len(sta):
            pi = self.pos_idx[sta].ravel()
            self.P[pi, pi] += self.cfg.static_sigma_m_per_sqrt_s**2 * dt
        if len(self.bias_idx):
            self.P[self.bias_idx, self.bias_idx] += self.cfg.bias_walk_m_per_sqrt_s**2 * dt
        self.t_ns = t_ns

    def _pair_error_var(self, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
        """Extra variance of each range for the per-pair error it shares with the other
        ranges of its pair within one correlation window (decimation by inflation).

        The window is W = min(pair_error_tau_s, pair_error_length_m / (|v_a| + |v_b|))
        (speeds from the state; parked nodes 0), holding n = max(1, rate W) ranges of the
        pair (its rate over the health window).  n ranges sharing an error of variance
        sp^2 carry n / (sw^2 + n sp^2) of information: each is weighted as one range of
        variance sw^2 + n sp^2, so a window carries at most 1 / sp^2.  A declared survey's
        variance (:meth:`set_pair_offset_variance`) adds in the same way with W =
        ``pair_error_tau_s`` (a survey error does not decorrelate as the nodes drive)."""
        n = len(self.nodes)
        u, cnt = self._window_pairs()
        code = np.minimum(ia, ib) * n + np.maximum(ia, ib)
        k = np.minimum(np.searchsorted(u, code), max(len(u) - 1, 0))
        found = (u[k] == code) if len(u) else np.zeros(len(code), dtype=bool)
        rate = np.where(found, cnt[k] if len(u) else 0, 0) / self.cfg.window_s
        out = np.zeros(len(ia))
        if self.cfg.pair_error_sigma_m > 0:
            speed = np.zeros(n)
            mov = self.moving & ~self.anchor & self.placed
            speed[mov] = np.linalg.norm(self.x[self.vel_idx[mov]], axis=1)
            v = np.maximum(speed[ia] + speed[ib], 1e-9)
            window_s = np.minimum(self.cfg.pair_error_tau_s, self.cfg.pair_error_length_m / v)
            out += self.cfg.pair_error_sigma_m**2 * np.maximum(1.0, rate * window_s)
        if self._survey_var is not None:
            out += self._survey_var[ia, ib] * np.maximum(1.0, rate * self.cfg.pair_error_tau_s)
        return out

    def _lever_world(self, i: int) -> np.ndarray:
        yaw = self.yaw_rad[i]
        if not math.isfinite(yaw):
            return np.zeros(2)
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly = self.lever_xy[i]
        return np.array([c * lx - s * ly, s * lx + c * ly])

    def _antenna_z(self, idx: np.ndarray) -> np.ndarray:
        return np.asarray(self.z_m[idx] + self.lever_z[idx])

    def _pair_bias_idx(self, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
        """State index of each pair's bias (i < j, row-major upper triangle)."""
        n = len(self.nodes)
        i, j = np.minimum(ia, ib), np.maximum(ia, ib)
        return np.asarray(self.bias_idx[0] + i * n - i * (i + 1) // 2 + (j - i - 1))

    def _bias_of(self, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
        if self.cfg.bias == "none":
            return np.full(len(ia), self.cfg.bias_prior_m)
        if self.cfg.bias == "common":
            return np.full(len(ia), self.x[self.bias_idx[0]])
        if self.cfg.bias == "per_pair":
            return np.asarray(self.x[self._pair_bias_idx(ia, ib)])
        return np.asarray(self.x[self.bias_idx[ia]] + self.x[self.bias_idx[ib]])

    def _antenna_xy(self, i: np.ndarray, tau_s: np.ndarray) -> np.ndarray:
        p = self.x[self.pos_idx[i]]
        vel = np.where((self.vel_idx[i] >= 0)[:, :1], 1.0, 0.0)
        v = self.x[np.maximum(self.vel_idx[i], 0)] * vel
        return np.asarray(p + v * tau_s[:, None] + self._lever_w[i])

    def _active_idx(self) -> np.ndarray:
        """State indices an update can move: positions, driving nodes' velocities, biases.

        A parked node's velocity is held at zero (variance 1e-6, no cross terms) and left
        out, which for a parked team halves the dimension of every update."""
        vel = self.vel_idx[self.moving & (self.vel_idx[:, 0] >= 0)].ravel()
        return np.sort(np.concatenate([self.pos_idx.ravel(), vel, self.bias_idx]))

    def _update(self, t: np.ndarray, ia: np.ndarray, ib: np.ndarray, z: np.ndarray) -> None:
        """Steps 3-5 over the slice, in chunks of at most ``UPDATE_CHUNK`` ranges (each
        chunk linearized at the state left by the previous one), on the active states.

        A local update first lays the state out along the graph order (:meth:`_lay_out`),
        so the active states are the leading block of ``P`` (a view, updated in place)."""
        chunk = UPDATE_CHUNK
        if self.local_update:
            order = self._graph_order(ia, ib)
            t, ia, ib, z = t[order], ia[order], ib[order], z[order]
            chunk = LOCAL_CHUNK
            self._lay_out()
            act = np.arange(self._n_layout_active)
        else:
            act = self._active_idx()
        full = len(act) == self.dim
        in_place = full or self.local_update
        local = np.full(self.dim, -1, dtype=np.int64)
        local[act] = np.arange(len(act))
        na = len(act)
        Pa = (self.P if full else self.P[:na, :na] if self.local_update
              else self.P[np.ix_(act, act)])
        changed = False
        for k in range(0, len(t), chunk):
            sl = slice(k, k + chunk)
            dx = self._update_chunk(t[sl], ia[sl], ib[sl], z[sl], local, Pa)
            if dx is not None:
                changed = True
                if in_place:
                    self.x[:na] += dx
                else:
                    self.x[act] += dx
        if changed and not in_place:
            self.P[np.ix_(act, act)] = Pa
        self._reacquire()

    def _lay_out(self) -> None:
        """Local updates: order the states along the graph order of :meth:`_graph_order`.

        The active states (:meth:`_active_idx`) come first, those of each node together
        (position, velocity when driving, per-node bias) in the nodes' rank order, then the
        states of no node (common or per-pair biases); the parked velocities last.  A chunk
        of ranges sorted along that order touches a few contiguous runs of states, which
        BLAS reads and updates in place (no row gathers or scatters of ``P``).  Re-done
        (one permutation of ``x`` and ``P``) only when the order or the set of driving
        nodes changes; the index arrays of :data:`STATE_INDEX_ATTRS` follow the states."""
        key = self._rank.tobytes() + self.moving.tobytes()
        if key == self._layout_key:
            return
        unmapped = {k for k, v in vars(self).items() if k.endswith("_idx")
                    and isinstance(v, np.ndarray)} - set(STATE_INDEX_ATTRS)
        if unmapped:    # a state index array the re-layout would leave pointing elsewhere
            raise LocalizationError(f"state index arrays {sorted(unmapped)} missing from "
                                    "STATE_INDEX_ATTRS")
        n = len(self.nodes)
        owner = np.full(self.dim, n, dtype=np.int64)
        owner[self.pos_idx] = np.arange(n)[:, None]
        has_v = self.vel_idx[:, 0] >= 0
        owner[self.vel_idx[has_v]] = np.flatnonzero(has_v)[:, None]
        if self.cfg.bias == "per_node":
            owner[self.bias_idx] = np.arange(n)
        active = np.zeros(self.dim, dtype=bool)
        active[self._active_idx()] = True
        # ties keep the current order (a node's states, the per-pair biases' layout)
        perm = np.lexsort((np.arange(self.dim), np.append(self._rank, n)[owner], ~active))
        new_index = np.empty(self.dim, dtype=np.int64)
        new_index[perm] = np.arange(self.dim)
        self.x = self.x[perm]
        self.P = self.P[np.ix_(perm, perm)]
        for name in STATE_INDEX_ATTRS:
            idx = getattr(self, name)
            setattr(self, name, np.where(idx >= 0, new_index[np.maximum(idx, 0)], idx))
        self._n_layout_active = int(active.sum())
        self._layout_key = key

    def _graph_order(self, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
        """Order of the slice's ranges along a reverse Cuthill-McKee order of the window's
        range graph (re-computed every ``ORDER_PERIOD_S``), so that consecutive ranges,
        and so one chunk, share nodes."""
        assert self.t_ns is not None
        n = len(self.nodes)
        if self.t_ns - self._rank_t_ns >= ORDER_PERIOD_S * NS:
            from scipy.sparse.csgraph import reverse_cuthill_mckee

            e = self._window_pair_array()
            adj = sparse.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]],
                                                            np.r_[e[:, 1], e[:, 0]])),
                                    shape=(n, n))
            order = reverse_cuthill_mckee(adj, symmetric_mode=True)
            self._rank = np.empty(n, dtype=np.int64)
            self._rank[order] = np.arange(n)
            self._rank_t_ns = self.t_ns
        ra, rb = self._rank[ia], self._rank[ib]
        return np.lexsort((np.maximum(ra, rb), np.minimum(ra, rb)))

    def _reacquire(self) -> None:
        """Re-acquire nodes whose ranges were all gated ``reacquire_after`` times in a row
        (after the slice's update: it changes the active states)."""
        for i in np.flatnonzero(self._gated_run >= self.cfg.reacquire_after):
            if self.anchor[i]:
                continue
            p = self.pos_idx[i]
            self.P[p, p] += 1.0
            if self.vel_idx[i, 0] >= 0 and self.cfg.motion != "static":
                self.moving[i] = True
                self._history[i].clear()
                v = self.vel_idx[i]
                self.P[v, v] += 0.3**2
            self._gated_run[i] = 0
            self.reacquired += 1

    def _update_chunk(self, t: np.ndarray, ia: np.ndarray, ib: np.ndarray, z: np.ndarray,
                      local: np.ndarray, Pa: np.ndarray) -> np.ndarray | None:
        """Steps 3-5: predicted ranges at their own stamps, gating, Huber, joint update.

        ``Pa`` is the covariance of the active states (``local`` maps a state index to
        its row), downdated in place; the state step is returned.  Each range touches at
        most nine states (two nodes' positions and velocities, a bias), so H is sparse:
        H P costs O(n m) and the covariance downdate P - (H P)^T S^-1 (H P) is one
        O(n^2 m) BLAS product."""
        assert self.t_ns is not None
        tau = (t - self.t_ns) / NS
        pa, pb = self._antenna_xy(ia, tau), self._antenna_xy(ib, tau)
        dxy = pa - pb
        dz = self._antenna_z(ia) - self._antenna_z(ib)
        d = np.sqrt(np.sum(dxy**2, axis=1) + dz**2)
        d = np.maximum(d, 1e-6)
        u = dxy / d[:, None]
        m = len(t)
        # H as m rows of K entries (positions, velocities, bias; absent velocities point
        # at the node's own x column with a zero)
        cols_l: list[np.ndarray] = []
        vals_l: list[np.ndarray] = []
        for idx, sgn in ((ia, 1.0), (ib, -1.0)):
            for c in range(2):
                pc = local[self.pos_idx[idx, c]]
                cols_l.append(pc)
                vals_l.append(sgn * u[:, c])
                vc = self.vel_idx[idx, c]
                has_v = (vc >= 0) & self.moving[idx]
                cols_l.append(np.where(has_v, local[np.maximum(vc, 0)], pc))
                vals_l.append(np.where(has_v, sgn * u[:, c] * tau, 0.0))
        if self.cfg.bias == "common":
            cols_l.append(np.full(m, local[self.bias_idx[0]]))
            vals_l.append(np.ones(m))
        elif self.cfg.bias == "per_node":
            for idx in (ia, ib):
                cols_l.append(local[self.bias_idx[idx]])
                vals_l.append(np.ones(m))
        elif self.cfg.bias == "per_pair":
            cols_l.append(local[self._pair_bias_idx(ia, ib)])
            vals_l.append(np.ones(m))
        hc, hv = np.stack(cols_l, axis=1), np.stack(vals_l, axis=1)     # (m, K)

        nu = z - (d + self._bias_of(ia, ib))
        runs: list[tuple[int, int]] = []
        from covis.localization._schmidt_jit import sparse_gram, sparse_rows_product

        # H P (m, n_active) and H P H^T row by row, K multiply-adds per entry (the same
        # sums in the same order as K fancy row gathers of P)
        HP = sparse_rows_product(hc, hv, Pa)
        if self.local_update:
            # the runs of contiguous states the chunk touches (state order of _lay_out;
            # gaps up to RUN_GAP merged), U their states; H P and H P H^T sparse (K m n)
            touched = np.unique(hc)
            cut = np.flatnonzero(np.diff(touched) > RUN_GAP + 1)
            starts = touched[np.r_[0, cut + 1]].tolist()
            stops = (touched[np.r_[cut, len(touched) - 1]] + 1).tolist()
            runs = list(zip(starts, stops, strict=True))
            U = np.concatenate([np.arange(a, b) for a, b in runs])
            HPH = sparse_gram(HP, hc, hv)
            hph = np.diag(HPH).copy()
        else:
            hph = np.sum(hv * HP[np.arange(m)[:, None], hc], axis=1)
        R = self.sigma_m**2 + self._lever_var[ia] + self._lever_var[ib]
        # the gate also allows the pair error (its share not yet in the state)
        s_diag = hph + R + self.cfg.pair_error_sigma_m**2
        if self._survey_var is not None:
            s_diag = s_diag + self._survey_var[ia, ib]
        e = nu / np.sqrt(s_diag)
        gated = np.abs(e) > self.cfg.gate_sigma
        self._bookkeep(t, ia, ib, e, gated, nu, hph, z)
        ok = ~gated
        if not np.any(ok):
            return None
        big = ok & (np.abs(e) > self.cfg.huber_sigma)
        R[big] *= np.abs(e[big]) / self.cfg.huber_sigma
        if self.cfg.pair_error_sigma_m > 0 or self._survey_var is not None:
            R[ok] += self._pair_error_var(ia[ok], ib[ok])
        HPk, nuk = HP[ok], nu[ok]
        hck, hvk = hc[ok], hv[ok]
        # S = H P H^T (symmetrized by the kernel) + R
        S = (HPH[np.ix_(ok, ok)] if self.local_update else sparse_gram(HPk, hck, hvk)
             ) + np.diag(R[ok])
        try:
            L = linalg.cholesky(S, lower=True)
        except linalg.LinAlgError:
            return None
        if not self.local_update:
            # P -= W^T W with W = L^-1 H P (m^2 n), a symmetric rank-m downdate (n^2 m / 2:
            # half the general product's work) of one triangle, then mirrored
            W = linalg.solve_triangular(L, HPk, lower=True, check_finite=False)
            # (Pa C-ordered: its transpose is the Fortran matrix BLAS updates in place; its
            # upper triangle is Pa's lower one)
            out = linalg.blas.dsyrk(-1.0, W.T, beta=1.0, c=Pa.T, trans=0, lower=0,
                                    overwrite_c=1)
            if not np.shares_memory(out, Pa):
                Pa[...] = out.T
            upper = self._upper_mask(Pa.shape[0])
            np.copyto(Pa, Pa.T, where=upper)
            return np.asarray(W.T @ linalg.solve_triangular(L, nuk, lower=True,
                                                            check_finite=False))
        # S^-1 explicitly (m^3, m < n), then general products (faster in BLAS than the
        # triangular solves of L^-1 H P)
        Sinv, info = linalg.lapack.dpotri(L, lower=1)   # S^-1 from its Cholesky factor
        if info != 0:
            return None
        Sinv = np.tril(Sinv) + np.tril(Sinv, -1).T
        # Schmidt update: only the states U of the runs move, with their rows K_U =
        # (H P_.U)^T S^-1 of the gain; rows (and by symmetry columns) U of P get the
        # exact downdate P_U. -= K_U H P, P_oo is kept
        from covis.localization._schmidt_jit import rows_to_columns

        K = HPk[:, U].T @ Sinv
        dx = np.zeros(Pa.shape[0])
        off = 0
        for a, b in runs:
            Pa[a:b] -= K[off:off + b - a] @ HPk
            dx[a:b] = K[off:off + b - a] @ nuk
            off += b - a
        for a, b in runs:
            rows_to_columns(Pa, a, b)
        return dx

    def _upper_mask(self, n: int) -> np.ndarray:
        """The strict upper triangle of an n x n matrix (kept for the last n)."""
        mask = self._upper_memo
        if mask is None or mask.shape[0] != n:
            mask = self._upper_memo = np.triu(np.ones((n, n), dtype=bool), 1)
        return mask

    def _bookkeep(self, t: np.ndarray, ia: np.ndarray, ib: np.ndarray, e: np.ndarray,
                  gated: np.ndarray, nu: np.ndarray, hph: np.ndarray, z: np.ndarray) -> None:
        """Counters, innovation log, noise re-estimation, gated runs."""
        self.nlos_rejected += int(np.sum(gated & (e > 0)))
        self.short_rejected += int(np.sum(gated & (e < 0)))
        self._log.append(t, ia, ib, e**2, gated, z)
        n = len(self.nodes)
        n_ok = np.bincount(ia[~gated], minlength=n) + np.bincount(ib[~gated], minlength=n)
        n_bad = np.bincount(ia[gated], minlength=n) + np.bincount(ib[gated], minlength=n)
        self._gated_run = np.where(n_ok > 0, 0, self._gated_run + n_bad)
        self._sigma_nu2.append(nu**2)
        self._sigma_hph.append(hph)
        self._since_sigma += len(t)
        # (every 50 ranges; every 500 in a large team, whose chunks are larger)
        if self.cfg.adapt_sigma and self._since_sigma >= (500 if self.local_update else 50):
            self._since_sigma = 0
            # median(nu^2) of a Gaussian is 0.455 var; remove the state's share
            var = (float(np.median(np.concatenate(self._sigma_nu2))) / 0.4549
                   - float(np.median(np.concatenate(self._sigma_hph))))
            self.sigma_m = max(math.sqrt(max(var, 0.0)), self.cfg.range_sigma_min_m)

    def _switch_modes(self) -> None:
        """Step 6: parked <-> driving per node (only with ``motion: adaptive``).

        Both directions test a velocity fitted to the node's own recent ranges (the others
        held at their estimates): a per-pair range offset that is constant while parked
        cannot look like a velocity, so the test can be tight without parking a slow
        drive or waking a parked node with biased pairs.  Parking also needs the
        displacement test of the node's estimate (below)."""
        if self.cfg.motion != "adaptive" or self.t_ns is None:
            return
        now = self.t_ns
        n = len(self.nodes)
        self._track_log.append((now, self._antenna_xy(np.arange(n), np.zeros(n))))
        while self._track_log and self._track_log[0][0] < now - int(self.cfg.window_s * NS):
            self._track_log.popleft()
        t_all, ia, ib, _, gated, z = self._log.since(now - int(self.cfg.window_s * NS))
        recent = t_all >= now - int(self.cfg.motion_window_s * NS)
        cnt = np.bincount(ia[recent], minlength=n) + np.bincount(ib[recent], minlength=n)
        bad_r = recent & gated
        bad = np.bincount(ia[bad_r], minlength=n) + np.bincount(ib[bad_r], minlength=n)
        free = ~self.anchor & self.placed
        start = free & ~self.moving & (cnt >= 5) & (bad > self.cfg.move_fraction * cnt)
        stop = np.zeros(n, dtype=bool)
        # the velocity fits run every VELOCITY_CHECK_S (a small fit per node)
        if now - self._last_check_ns >= VELOCITY_CHECK_S * NS:
            self._last_check_ns = now
            v_floor = self.cfg.stop_speed_m_s
            parked = free & ~self.moving & ~start
            if parked.any():
                # (gated ranges left out: a parked node's NLOS ranges would lever the
                # fit; a node whose ranges are mostly gated starts by the test above)
                w = (t_all >= now - int(self.cfg.start_window_s * NS)) & ~gated
                v, cov, ok = self._velocity_fit(parked, t_all[w], ia[w], ib[w], z[w])
                chi2 = _chi2_2d(v, cov)
                start |= ok & (chi2 > START_CHI2) & (np.hypot(v[:, 0], v[:, 1]) > 2.0 * v_floor)
        # parking needs two tests to agree: the node's estimate moved less than
        # stop_speed * T + 3 sigma over the last T = stop_after_s (capped at twice the
        # range sigma), and the velocity fitted to its ranges over T is below stop_speed +
        # 2 sigma_v (sigma_v <= 2 stop_speed): either alone parks slow drives (the first
        # at 0.2 m/s on a single tag, the second on teams driving circles without anchors)
        disp = np.zeros(n, dtype=bool)
        sig: list[np.ndarray] | None = None
        horizon_park = now - int(self.cfg.stop_after_s * NS)
        for i in np.flatnonzero(free & self.moving):
            hist = self._history[i]
            hist.append((now, self.x[self.pos_idx[i]].copy()))
            while len(hist) > 1 and hist[1][0] <= horizon_park:
                hist.popleft()
            if hist[0][0] > horizon_park:
                continue
            if sig is None:
                sig = self._sigmas()
            jitter = min(3.0 * math.sqrt(2.0) * float(np.max(sig[i])), 2.0 * self.sigma_m)
            moved = float(np.linalg.norm(hist[-1][1] - hist[0][1]))
            disp[i] = moved < self.cfg.stop_speed_m_s * self.cfg.stop_after_s + jitter
        if disp.any():
            v_floor = self.cfg.stop_speed_m_s
            w = (t_all >= horizon_park) & ~gated
            v, cov, ok = self._velocity_fit(disp, t_all[w], ia[w], ib[w], z[w])
            sig_v = np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[:, 1], 0.0))
            # a fit too uncertain to tell (sigma_v > 2 stop_speed: a node at the edge of
            # a small team, all its neighbours to one side) does not veto the parking:
            # such a node stayed in the driving model for good
            informative = ok & (sig_v <= 2.0 * v_floor)
            stop = disp & (~informative | (np.hypot(v[:, 0], v[:, 1]) < v_floor + 2.0 * sig_v))
        for i in np.flatnonzero(start):
            self.moving[i] = True
            self._history[i].clear()
            vi = self.vel_idx[i]
            self.P[vi, vi] += 0.3**2
        for i in np.flatnonzero(stop):
            vi = self.vel_idx[i]
            self.moving[i] = False
            self.x[vi] = 0.0
            self.P[vi, :] = 0.0
            self.P[:, vi] = 0.0
            self.P[vi, vi] = 1e-6
            self._history[i].clear()

    def _other_ends(self, other: np.ndarray, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Antenna positions (x, y) of nodes ``other`` at stamps ``t_ns`` (<= now) for the
        velocity fits: a parked node or an anchor at its estimate; a driving node at its
        estimates along its recent track (linear between the estimates recorded at each
        mode switch, the last one now), its straight extrapolation back from now only
        before that track starts.  A turning neighbour's extrapolated past errs by
        a tau^2 / 2 (5 cm after 1 s on a 1.3 m circle at 0.35 m/s), which the fit read as
        a velocity of the tested node: parked nodes of a driving team woke and drivers
        parked mid-drive."""
        assert self.t_ns is not None
        n = len(self.nodes)
        tau = (t_ns - self.t_ns) / NS
        ant = self._antenna_xy(np.arange(n), np.zeros(n))
        has_v = (self.vel_idx[:, 0] >= 0)[:, None]
        vel = np.where(has_v, self.x[np.maximum(self.vel_idx, 0)], 0.0)
        qx = ant[other, 0] + vel[other, 0] * tau
        qy = ant[other, 1] + vel[other, 1] * tau
        drv = np.flatnonzero((self.moving & (self.vel_idx[:, 0] >= 0))[other])
        if len(drv) and len(self._track_log) >= 2:
            tl = np.array([e[0] for e in self._track_log], dtype=np.int64)
            xl = np.stack([e[1] for e in self._track_log])           # (L, n, 2)
            ts, od = t_ns[drv], other[drv]
            on = (ts >= tl[0]) & (ts <= tl[-1])
            drv, ts, od = drv[on], ts[on], od[on]
            j = np.clip(np.searchsorted(tl, ts, side="right"), 1, len(tl) - 1)
            frac = np.clip((ts - tl[j - 1]) / np.maximum(tl[j] - tl[j - 1], 1), 0.0, 1.0)
            pos = xl[j - 1, od] + frac[:, None] * (xl[j, od] - xl[j - 1, od])
            qx[drv] = pos[:, 0]
            qy[drv] = pos[:, 1]
        return qx, qy

    def _velocity_fit(self, cand: np.ndarray, t: np.ndarray, ia: np.ndarray, ib: np.ndarray,
                      z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each candidate node's (``cand``, a mask) position and velocity re-solved from
        the given ranges alone (all nodes at once): the others held at their estimates at
        each range's stamp (:meth:`_other_ends`), node i at p + v tau; three Huber
        Gauss-Newton steps from its estimate with the configured (not the adapted) range
        sigma (the compiled kernel :func:`covis.localization._velocity_jit.velocity_fit`).

        Returns the velocities (n, 2), their covariances (n, 2, 2) and which fits are
        valid (at least 6 ranges, a regular normal matrix)."""
        from covis.localization._velocity_jit import velocity_fit

        n = len(self.nodes)
        assert self.t_ns is not None
        v_out = np.zeros((n, 2))
        cov_out = np.zeros((n, 2, 2))
        cov_out[:, 0, 0] = cov_out[:, 1, 1] = 1e6
        ok = np.zeros(n, dtype=bool)
        both = np.concatenate([ia, ib])
        cnt = np.bincount(both[cand[both]], minlength=n)
        fit = cand & (cnt >= 6)
        if not fit.any():
            return v_out, cov_out, ok
        keep = fit[both]
        node = both[keep]
        other = np.concatenate([ib, ia])[keep]
        tau = (np.concatenate([t, t])[keep] - self.t_ns) / NS
        r = np.concatenate([z, z])[keep] - self._bias_of(node, other)
        ant = self._antenna_xy(np.arange(n), np.zeros(n))
        has_v = (self.vel_idx[:, 0] >= 0)[:, None]
        vel = np.where(has_v, self.x[np.maximum(self.vel_idx, 0)], 0.0)
        qx, qy = self._other_ends(other, np.concatenate([t, t])[keep])
        dz = self._antenna_z(node) - self._antenna_z(other)
        ids = np.flatnonzero(fit)             # the fitted nodes
        local = np.zeros(n, dtype=np.int64)
        local[ids] = np.arange(len(ids))
        # unknowns per node: p (antenna at now) and v (0 while parked)
        theta = np.zeros((len(ids), 4))
        theta[:, :2] = ant[ids]
        vel_ok = self.moving[ids]
        theta[vel_ok, 2:] = vel[ids[vel_ok]]
        cov, live = velocity_fit(local[node], tau, qx, qy, dz * dz, r, theta,
                                 float(self.cfg.range_sigma_m), 3)
        ids = ids[live]
        ok[ids] = True
        v_out[ids] = theta[live, 2:]
        cov_out[ids] = cov[live]
        return v_out, cov_out, ok

    # ---- output -------------------------------------------------------------------
    def estimate(self, t_ns: int) -> TrackerEstimate:
        """Positions at ``t_ns`` (predicted), their 1-sigma, and the health state."""
        if self.t_ns is not None:
            self._predict(t_ns)
            self._switch_modes()
            self._warn_lever_without_heading()
        names = [n.name for n in self.nodes]
        horizon = t_ns - int(self.cfg.window_s * NS)
        self._pair_horizon_ns = horizon
        pairs = self._window_pair_array()
        n = len(names)
        common = dict(frame={names[i]: self.frame_of(i) for i in range(n)},
                      moving={names[i]: bool(self.moving[i]) for i in range(n)},
                      range_bias_m=self._bias_report(), range_sigma_m=self.sigma_m,
                      nlos_rejected=self.nlos_rejected, short_rejected=self.short_rejected,
                      reacquired=self.reacquired, window_pairs=len(pairs))
        if self.t_ns is None or not self.placed.all():
            state = (TrackerState.WAIT_RIGID if len(pairs) and is_connected(n, pairs)
                     else TrackerState.WAIT_CONNECTED)
            return TrackerEstimate(t_ns, state, {}, {}, **common)  # type: ignore[arg-type]
        pos = {names[i]: self.x[self.pos_idx[i]].copy() for i in range(n)}
        sig = self._sigmas()
        sigma = {names[i]: sig[i] for i in range(n)}
        anchors = [int(i) for i in np.flatnonzero(self.anchor)]
        a_xy = np.array([self.nodes[i].position_xyz[:2] for i in anchors  # type: ignore[index]
                         ]).reshape(-1, 2)
        collinear = len(anchors) < 3 or bool(
            np.linalg.svd(a_xy - a_xy.mean(axis=0), compute_uv=False)[1] < 0.05)
        graph_state, flip = self._graph_cache.state(pairs, collinear)
        off_prior = self._offsets_off_prior(t_ns)
        bad = sorted(set(self._inconsistent(horizon)).union(
            *(self._offset_nodes(k) for k in off_prior)))
        residual = {names[i]: float(np.linalg.norm(
            (self.x[self.pos_idx[i]] - np.asarray(self.nodes[i].position_xyz[:2]))  # type: ignore[index]
            / self.nodes[i].position_sigma_m) / math.sqrt(2.0)) for i in anchors}
        traded: list[int] = []
        if graph_state == "NOT_RIGID":
            state = TrackerState.WAIT_RIGID
        elif graph_state == "AMBIGUOUS":
            state = TrackerState.AMBIGUOUS
        elif bad:
            state = TrackerState.INCONSISTENT
        elif traded := self._offset_traded(pairs, t_ns):
            state = TrackerState.AMBIGUOUS
            flip = traded
        else:
            state = TrackerState.LOCALIZED
        return TrackerEstimate(t_ns, state, pos, sigma,
                               ambiguous_nodes=tuple(names[i] for i in flip),
                               inconsistent_nodes=tuple(names[i] for i in bad),
                               offset_traded_nodes=tuple(names[i] for i in traded),
                               offsets_off_prior=tuple(self._offset_name(k)
                                                       for k in off_prior),
                               anchor_residual_sigma=residual,
                               **common)  # type: ignore[arg-type]

    def window_pairs(self) -> list[tuple[int, int]]:
        """Node-index pairs ranged within the health window of the last :meth:`estimate`."""
        return [(i, j) for i, j in self._window_pair_array().tolist()]

    def window_pair_array(self) -> np.ndarray:
        """:meth:`window_pairs` as an (m, 2) array of node indices (i < j, sorted)."""
        return self._window_pair_array()

    def _warn_lever_without_heading(self) -> None:
        """Once per node: an antenna lever arm without a heading source is not applied."""
        for i, n in enumerate(self.nodes):
            if (i not in self._warned and any(v != 0.0 for v in n.antenna_m[:2])
                    and not math.isfinite(self.yaw_rad[i])):
                log.warning("node %s has antenna_m but no heading: its output is the antenna "
                            "position (frame 'antenna')", n.name)
                self._warned.add(i)

    def _bias_report(self) -> dict[str, float]:
        if self.cfg.bias == "common":
            return {"common": float(self.x[self.bias_idx[0]])}
        if self.cfg.bias == "per_node":
            return {n.name: float(self.x[k]) for n, k in zip(self.nodes, self.bias_idx,
                                                              strict=True)}
        if self.cfg.bias == "per_pair":
            n = len(self.nodes)
            seen = [(c // n, c % n) for c in self._pairs_ever]
            return {f"{self.nodes[i].name}-{self.nodes[j].name}":
                    float(self.x[self._pair_bias_idx(np.array([i]), np.array([j]))[0]])
                    for i, j in sorted(seen)}
        return {}

    def _sigmas(self) -> list[np.ndarray]:
        """Per-node (sigma_x, sigma_y); without anchors the gauge (rigid motion) is removed."""
        n = len(self.nodes)
        pi = self.pos_idx.ravel()
        Pp = self.P[np.ix_(pi, pi)]
        if not self.anchor.any():
            Q = planar_gauge_basis(self.x[self.pos_idx])
            # diag((I - QQ^T) P (I - QQ^T)) = diag(P) - 2 diag(Q Q^T P) + diag(Q (Q^T P Q) Q^T)
            QtP = Q.T @ Pp
            var = (np.diag(Pp) - 2.0 * np.einsum("ij,ji->i", Q, QtP)
                   + np.einsum("ij,jk,ik->i", Q, QtP @ Q, Q))
        else:
            var = np.diag(Pp)
        d = np.sqrt(np.maximum(var, 0.0)).reshape(n, 2)
        return [d[i].copy() for i in range(n)]

    def _inconsistent(self, horizon_ns: int) -> list[int]:
        """Step 7's chi-square test: nodes whose median window NIS is too large."""
        _, ia, ib, nis, _, _ = self._log.since(horizon_ns)
        n = len(self.nodes)
        node = np.concatenate([ia, ib])
        # one sort of node * C + NIS (NIS clipped below C: the median of a node only
        # compares with limits far below it) groups the values by node, sorted
        c = 1e6
        key = np.sort(node * (2.0 * c) + np.minimum(np.concatenate([nis, nis]), c))
        cnt = np.bincount(node, minlength=n)
        bounds = np.concatenate([[0], np.cumsum(cnt)])
        sel = np.flatnonzero(cnt >= 5)
        med = 0.5 * (key[bounds[sel] + (cnt[sel] - 1) // 2] + key[bounds[sel] + cnt[sel] // 2])
        limit = self.cfg.nis_factor * self._nis_limits(cnt[sel])
        return [int(i) for i in sel[med - sel * 2.0 * c > limit]]

    def _offset_nodes(self, k: int) -> list[int]:
        """The nodes whose ranges the k-th offset state enters."""
        n = len(self.nodes)
        if self.cfg.bias == "common":
            return list(range(n))
        if self.cfg.bias == "per_node":
            return [k]
        i, j = np.triu_indices(n, 1)
        return [int(i[k]), int(j[k])]

    def _offset_name(self, k: int) -> str:
        if self.cfg.bias == "common":
            return "common"
        nodes = self._offset_nodes(k)
        return "-".join(self.nodes[i].name for i in nodes)

    def _offsets_off_prior(self, t_ns: int) -> list[int]:
        """Step 7's offset test: offset states that left their prior.

        The innovations alone cannot see a wrong offset: an offset state absorbs the
        residuals of its ranges (per-node offsets of a parked team trade against radial
        shifts of the node), so the NIS test passes while the node is far off.  The prior
        is a statement about the hardware (``bias_prior_m`` +- ``bias_prior_sigma_m``,
        widened by the random walk since the start): an estimate of offset k beyond the
        chi-square(1) quantile at ``chi2_alpha / n_offsets`` (Bonferroni over the offset
        states) of that prior contradicts it, and the nodes of that offset fail.  States
        never touched by a range stay at their prior and pass.
        """
        nb = len(self.bias_idx)
        if nb == 0:
            return []
        from scipy.stats import chi2

        limit = self._offset_limit
        if limit is None:
            limit = self._offset_limit = float(chi2.ppf(1.0 - self.cfg.chi2_alpha / nb, 1))
        b0 = self.cfg.bias_prior_m / (2.0 if self.cfg.bias == "per_node" else 1.0)
        elapsed = 0.0 if self._t_first is None else max(t_ns - self._t_first, 0) / NS
        var = self.cfg.bias_prior_sigma_m**2 + self.cfg.bias_walk_m_per_sqrt_s**2 * elapsed
        r2 = (self.x[self.bias_idx] - b0) ** 2 / var
        return [int(k) for k in np.flatnonzero(r2 > limit)]

    def _offset_traded(self, pairs: np.ndarray, t_ns: int) -> list[int]:
        """Step 7's offset-trade test: nodes whose position the offset prior fixes.

        :func:`~covis.localization.tracker_health.offset_trade_ratio` on the window's pairs
        at the current estimate and range sigma, the offsets' prior widened by the random
        walk as in :meth:`_offsets_off_prior`; re-run every ``window_s``, or when the
        range sigma moved by more than 10 %.  Teams of more than
        ``local_update_above_nodes`` skip it (its cost is O(n^3)).  A single-epoch figure:
        a team that drives can determine offsets over time that one epoch does not, which
        this test does not credit (it errs towards AMBIGUOUS)."""
        nb = len(self.bias_idx)
        if nb == 0 or not len(pairs) or self.local_update:
            return []
        memo = self._trade_memo
        if (memo is not None and t_ns - memo[0] < self.cfg.window_s * NS
                and abs(self.sigma_m - memo[1]) <= 0.1 * memo[1]):
            return memo[2]
        used = np.unique(pairs)
        sub = np.full(len(self.nodes), -1, dtype=np.int64)
        sub[used] = np.arange(len(used))
        edges = sub[pairs]
        if self.cfg.bias == "common":
            cols = [np.zeros(1, dtype=np.int64)] * len(pairs)
        elif self.cfg.bias == "per_node":
            cols = list(pairs)
        else:
            k = self._pair_bias_idx(pairs[:, 0], pairs[:, 1]) - int(self.bias_idx[0])
            cols = [np.array([v]) for v in k]
        elapsed = 0.0 if self._t_first is None else max(t_ns - self._t_first, 0) / NS
        prior = math.sqrt(self.cfg.bias_prior_sigma_m**2
                          + self.cfg.bias_walk_m_per_sqrt_s**2 * elapsed)
        xy = self._antenna_xy(used, np.zeros(len(used)))
        anchors = [self.nodes[i].position_sigma_m if self.anchor[i] else None for i in used]
        try:
            ratio = offset_trade_ratio(xy, edges, float(self.sigma_m), cols, nb, prior,
                                       anchors)
        except np.linalg.LinAlgError:
            ratio = np.zeros(len(used))
        out = [int(v) for v in used[ratio > self.cfg.offset_trade_factor**2]]
        self._trade_memo = (t_ns, float(self.sigma_m), out)
        return out

    def _nis_limits(self, counts: np.ndarray) -> np.ndarray:
        """:func:`median_nis_limit` of each count (the new ones in one vectorized call)."""
        memo = self._nis_limit_memo
        new = [k for k in np.unique(counts).tolist() if k not in memo]
        if new:
            memo.update(zip(new, median_nis_limits(new, self.cfg.chi2_alpha).tolist(),
                            strict=True))
        return np.array([memo[k] for k in counts.tolist()])

def track(nodes: Sequence[TrackerNode], ranges: Iterable[RangeSample], epoch_ns: int, *,
          config: TrackerConfig | None = None,
          headings: Mapping[str, Sequence[tuple[int, float]]] | None = None,
          t_start_ns: int | None = None) -> list[TrackerEstimate]:
    """Run the tracker over time-ordered ranges; one estimate every ``epoch_ns``.

    ``headings``: node -> [(t_ns, yaw_rad)] in time order (the latest one not after a
    range is used).  Epochs start at ``t_start_ns`` (default: the first range) + epoch.
    """
    if epoch_ns <= 0:
        raise LocalizationError("epoch_ns must be positive")
    tr = RangeTracker(nodes, config)
    out: list[TrackerEstimate] = []
    hd = {k: list(v) for k, v in (headings or {}).items()}
    hpos = dict.fromkeys(hd, 0)
    pending: list[RangeSample] = []
    next_epoch: int | None = None if t_start_ns is None else t_start_ns + epoch_ns

    def flush(until_ns: int) -> None:
        for name, seq in hd.items():
            k = hpos[name]
            while k < len(seq) and seq[k][0] <= until_ns:
                tr.set_heading(name, seq[k][1])
                k += 1
            hpos[name] = k
        tr.add_ranges(pending)
        pending.clear()

    for r in ranges:
        if next_epoch is None:
            next_epoch = r.t_ns + epoch_ns
        while r.t_ns >= next_epoch:
            flush(next_epoch)
            out.append(tr.estimate(next_epoch))
            next_epoch += epoch_ns
        pending.append(r)
    if pending and next_epoch is not None:
        flush(next_epoch)
        out.append(tr.estimate(next_epoch))
    return out
