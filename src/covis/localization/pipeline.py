"""Algorithm 1 as a streaming state machine: one epoch in, one result out.

WAIT_CONNECTED -> WAIT_RIGID -> LOCALIZED -> ORIENTED -> TRACKING, and DEGRADED whenever
rigidity is lost after localization (the last estimate is held, the rigidity eigenvalue
keeps being reported, the previous state comes back when the graph is rigid again).

Robots are identified by their UWB node id: ``ugvs`` and ``mavs`` are subsets of
``nodes``; the other nodes are static (no VIO, fixed antenna height).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np

from covis.errors import LocalizationError
from covis.graph import (
    algebraic_connectivity,
    crlb_anchor_free,
    generically_rigid,
    is_connected,
    is_infinitesimally_rigid,
    rigidity_eigenvalue,
)
from covis.localization.altitude import (
    AltitudeEstimate,
    AltitudeSource,
    fuse_altitude,
    uwb_height_m,
)
from covis.localization.bias import RangeBiases
from covis.localization.config import LocalizerConfig
from covis.localization.orientation import search_orientation
from covis.localization.projection import project_ranges
from covis.localization.realization import realize, realize_scipy
from covis.localization.smoothing import EdgeEstimate, RangeSmoother, RejectReason, validate_range
from covis.localization.types import (
    HealthRecord,
    LidarScan,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerState,
    Pose,
    VioSample,
)
from covis.rotations import quat_mul_wxyz, wxyz_to_yaw, yaw_to_wxyz

__all__ = ["CollaborativeLocalizer"]

log = logging.getLogger(__name__)

_S = LocalizerState


class CollaborativeLocalizer:
    """Collaborative UWB + VIO + altitude + lidar localizer (Algorithm 1)."""

    def __init__(
        self, nodes: Sequence[str], origin: str, axis: str, *, ugvs: Sequence[str] = (),
        mavs: Sequence[str] = (), config: LocalizerConfig | None = None,
        vio_yaw_offsets_rad: Mapping[str, float] | None = None,
    ) -> None:
        self.nodes = tuple(str(n) for n in nodes)
        if len(set(self.nodes)) != len(self.nodes):
            raise LocalizationError("duplicate node ids")
        for name, v in (("origin", origin), ("axis", axis)):
            if v not in self.nodes:
                raise LocalizationError(f"{name} node {v!r} is not among the nodes")
        if origin == axis:
            raise LocalizationError("origin and axis must be different nodes")
        for v in (*ugvs, *mavs):
            if v not in self.nodes:
                raise LocalizationError(f"robot {v!r} is not among the nodes")
        self.origin, self.axis = origin, axis
        self.ugvs, self.mavs = tuple(ugvs), tuple(mavs)
        self.config = config or LocalizerConfig()
        self._idx = {n: k for k, n in enumerate(self.nodes)}
        self._smoother = RangeSmoother(self.config.smoothing)
        self._rejected: Counter[str] = Counter()
        self._sigma_xy: dict[tuple[int, int], float] = {}
        self._seen: set[int] = set()
        # estimate
        self._positions: dict[int, np.ndarray] = {}   # gauge frame
        self._localized = False
        self._oriented = False
        self._theta: float | None = None
        self._mirrored: bool | None = None
        self._rot = np.eye(2)          # common = _rot @ gauge + _shift once ORIENTED
        self._shift = np.zeros(2)
        self._prev_common: dict[int, np.ndarray] = {}
        self._state = _S.WAIT_CONNECTED
        self._sigma_meas: float | None = None
        self._crlb_nodes: dict[str, float] = {}
        self._last_t: float | None = None
        # VIO / altitude
        self._vio_prev: dict[str, VioSample] = {}
        self._yaw_off: dict[str, float] = dict(vio_yaw_offsets_rad or {})
        if origin in self.ugvs:
            self._yaw_off.setdefault(origin, 0.0)   # its odometry frame IS the common frame
        self._alt_offset: dict[str, float] = {}
        self._heights: dict[str, float] = {}
        self._altitude: dict[str, AltitudeEstimate] = {}
        self._motion: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._motion_ref: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        # biases
        self._bias = RangeBiases(self.config.bias, self.nodes)

    # ----------------------------------------------------------------- public API
    @property
    def state(self) -> LocalizerState:
        return self._state

    def step(self, epoch: LocalizationEpoch) -> LocalizationResult:
        """Ingest one epoch of messages and return the estimate and health record."""
        t = float(epoch.t_s)
        if self._last_t is not None and t < self._last_t:
            t = self._last_t  # an epoch from the past: process at the latest time
        deltas = self._ingest_vio(epoch.vio)              # VIO displacements (common frame)
        self._fuse_altitudes(epoch)                       # 1. altitude fusion
        self._predict_edges(t, deltas)                    # 3a. VIO-predicted range change
        self._ingest_ranges(t, epoch.ranges)              # 2 + 3b. project, gate, correct
        edges_est = self._smoother.estimates(t)
        active = sorted(self._seen)
        state, health = self._update_estimate(t, active, edges_est)  # 4 + 6
        if state in (_S.LOCALIZED, _S.TRACKING) and not self._oriented and epoch.lidar:
            if self._orient(epoch.lidar):                 # 5. orientation from the lidar
                state = _S.ORIENTED
        elif self._oriented and state is _S.TRACKING:
            self._track_frame(deltas)                     # keep the gauge -> common map
        if self._oriented:
            self._prev_common = {k: self._common(p) for k, p in self._positions.items()}
        self._update_yaw_offsets()
        self._maybe_calibrate(t)
        self._state = state
        self._last_t = t
        health = HealthRecord(**{**health.__dict__, "state": state})
        return self._result(t, state, health)

    # ----------------------------------------------------------------- VIO, altitude
    def _ingest_vio(self, vio: Mapping[str, VioSample]) -> dict[str, tuple[np.ndarray, bool]]:
        """Per robot, the planar VIO displacement since the last epoch; True if it is in
        the common frame (yaw offset of its odometry frame known and realization oriented)."""
        out: dict[str, tuple[np.ndarray, bool]] = {}
        for robot, s in vio.items():
            prev = self._vio_prev.get(robot)
            self._vio_prev[robot] = s
            if prev is None:
                continue
            d = np.asarray(s.position_xyz, dtype=float)[:2] - np.asarray(prev.position_xyz)[:2]
            off = self._yaw_off.get(robot)
            if off is not None and self._oriented:
                c, sn = math.cos(off), math.sin(off)
                out[robot] = (np.array([c * d[0] - sn * d[1], sn * d[0] + c * d[1]]), True)
            else:
                out[robot] = (d, False)
        return out

    def _fuse_altitudes(self, epoch: LocalizationEpoch) -> None:
        cfg = self.config
        for node in self.nodes:
            if node not in self.mavs:
                self._heights[node] = cfg.static_heights_m.get(node, 0.0)
                self._altitude[node] = AltitudeEstimate(self._heights[node], AltitudeSource.STATIC,
                                                        None)
        for mav in self.mavs:
            rf = epoch.rangefinder_m.get(mav)
            vio = epoch.vio.get(mav) or self._vio_prev.get(mav)
            uv: float | None = None
            if vio is not None:
                z = float(np.asarray(vio.position_xyz)[2])
                if mav not in self._alt_offset and rf is not None and math.isfinite(rf):
                    self._alt_offset[mav] = rf - z       # VIO height referenced to the ground
                uv = z + self._alt_offset.get(mav, 0.0)
                h_uwb = self._uwb_height(mav, epoch)
                if h_uwb is not None:
                    uv = (1 - cfg.altitude.uwb_weight) * uv + cfg.altitude.uwb_weight * h_uwb
            est = fuse_altitude(rf, uv, threshold_m=cfg.altitude.threshold_m)
            if est.source is AltitudeSource.RANGEFINDER and vio is not None and uv is not None:
                # keep the VIO height referenced to the agreeing range finder (bounded drift)
                self._alt_offset[mav] = self._alt_offset.get(mav, 0.0) + 0.1 * (rf - uv)  # type: ignore[operator]
            if est.source is AltitudeSource.NONE and mav in self._heights:
                est = AltitudeEstimate(self._heights[mav], AltitudeSource.NONE, None)
            self._heights[mav] = est.height_m
            self._altitude[mav] = est

    def _uwb_height(self, mav: str, epoch: LocalizationEpoch) -> float | None:
        k = self._idx[mav]
        if k not in self._positions:
            return None
        r, dxy, hs = [], [], []
        for m in epoch.ranges:
            other = m.b if m.a == mav else m.a if m.b == mav else None
            if other is None or other not in self._idx or other in self.mavs:
                continue
            j = self._idx[other]
            if j not in self._positions or not math.isfinite(m.range_m):
                continue
            r.append(self._correct(m.range_m, k, j))
            dxy.append(float(np.linalg.norm(self._positions[k] - self._positions[j])))
            hs.append(self._heights.get(other, 0.0))
        if not r:
            return None
        return uwb_height_m(np.array(r), np.array(dxy), np.array(hs))

    # ----------------------------------------------------------------- ranges
    def _correct(self, range_m: float, i: int, j: int) -> float:
        return self._bias.correct(
            (range_m - self.config.range_offset_m) / self.config.range_scale, i, j)

    def _predict_edges(self, t: float, deltas: Mapping[str, tuple[np.ndarray, bool]]) -> None:
        vs = self.config.smoothing.vio_sigma_m
        for i, j in self._smoother.keys():
            ni, nj = self.nodes[i], self.nodes[j]
            di, dj = deltas.get(ni), deltas.get(nj)
            if di is None and dj is None:
                self._smoother.predict((i, j), t)
                continue
            zero = (np.zeros(2), True)
            di, dj = di or zero, dj or zero
            var = vs**2 * ((ni in deltas) + (nj in deltas))
            if di[1] and dj[1] and i in self._positions and j in self._positions:
                u = self._common(self._positions[i]) - self._common(self._positions[j])
                u /= max(float(np.linalg.norm(u)), 1e-9)
                self._smoother.predict((i, j), t, float(u @ (di[0] - dj[0])), var)
            else:  # direction unknown: only the magnitude bounds the change
                mag = float(np.linalg.norm(di[0]) + np.linalg.norm(dj[0]))
                self._smoother.predict((i, j), t, 0.0, var + mag**2 / 3.0)

    def _ingest_ranges(self, t: float, ranges: Sequence[object]) -> None:
        cfg = self.config
        for m in ranges:
            a, b = str(getattr(m, "a", "")), str(getattr(m, "b", ""))
            if a not in self._idx or b not in self._idx:
                self._rejected[RejectReason.UNKNOWN_NODE.value] += 1
                continue
            if a == b:
                self._rejected[RejectReason.SELF_LOOP.value] += 1
                continue
            z = float(getattr(m, "range_m", math.nan))
            bad = validate_range(z, cfg.smoothing.max_range_m)
            if bad is not None:
                self._rejected[bad.value] += 1
                continue
            i, j = sorted((self._idx[a], self._idx[b]))
            zc = self._correct(z, i, j)
            if zc <= 0:
                self._rejected[RejectReason.NON_POSITIVE.value] += 1
                continue
            dh = self._heights.get(self.nodes[i], 0.0) - self._heights.get(self.nodes[j], 0.0)
            sig = getattr(m, "sigma_m", None) or cfg.smoothing.range_sigma_m
            pr = project_ranges(np.array([zc]), np.array([dh]), sig,
                                ill_conditioned_ratio=cfg.projection.ill_conditioned_ratio)
            if pr.ill_conditioned[0] and cfg.projection.drop_ill_conditioned:
                self._rejected[RejectReason.ILL_CONDITIONED.value] += 1
                continue
            t_m = float(getattr(m, "t_s", 0.0)) or t
            reason = self._smoother.update((i, j), t_m, float(pr.d_xy_m[0]),
                                           float(min(pr.sigma_xy_m[0], 10 * sig)))
            if reason is not None:
                self._rejected[reason.value] += 1
                continue
            self._sigma_xy[(i, j)] = float(min(pr.sigma_xy_m[0], 10 * sig))
            self._seen.update((i, j))

    # ----------------------------------------------------------------- realization
    def _update_estimate(self, t: float, active: list[int],
                         est: Mapping[tuple[int, int], EdgeEstimate]
                         ) -> tuple[LocalizerState, HealthRecord]:
        sub = {n: k for k, n in enumerate(active)}
        keys = [e for e in est if e[0] in sub and e[1] in sub]
        edges = np.array([[sub[i], sub[j]] for i, j in keys], dtype=np.int64).reshape(-1, 2)
        ranges = np.array([est[e].range_m for e in keys], dtype=float)
        sigmas = np.array([self._sigma_xy.get(e, self.config.smoothing.range_sigma_m)
                           for e in keys])
        n = len(active)
        o, a = self._idx[self.origin], self._idx[self.axis]
        connected = n >= 2 and is_connected(n, edges)
        lam2 = algebraic_connectivity(n, edges) if n >= 2 else 0.0
        gauge_ok = o in sub and a in sub
        generic = connected and gauge_ok and n >= 3 and generically_rigid(n, edges)
        pos: np.ndarray | None = None
        if generic:
            pos = self._realize(active, sub, edges, ranges, sigmas)
        held = pos is None
        if held and self._positions and all(k in self._positions for k in active):
            pos = np.stack([self._positions[k] for k in active])
        lam4, inf_rigid = 0.0, False
        if pos is not None and len(edges) and n >= 3:
            lam4 = rigidity_eigenvalue(pos, edges)
            inf_rigid = is_infinitesimally_rigid(pos, edges)
        rigid = generic and inf_rigid and lam4 > self.config.realization.rigidity_threshold
        crlb: float | None = None
        if rigid and pos is not None:
            s = self._crlb_sigmas(sigmas)
            per = crlb_anchor_free(pos, edges, s)
            if np.all(np.isfinite(per)):
                crlb = float(np.sqrt(np.mean(per**2)))
                self._crlb_nodes = {self.nodes[k]: float(v) for k, v in zip(active, per,
                                                                            strict=True)}
        if rigid and pos is not None and not held:
            self._positions = {k: pos[r] for r, k in enumerate(active)}
            self._localized = True
            self._bias.localized(t, keys, ranges, self._positions)
            state = _S.TRACKING if self._oriented else _S.LOCALIZED
        elif self._localized:
            state = _S.DEGRADED
        else:
            state = _S.WAIT_CONNECTED if not (connected and gauge_ok) else _S.WAIT_RIGID
        if not rigid:
            self._crlb_nodes = {}
        health = HealthRecord(t, n, len(edges), bool(connected), float(lam2), float(lam4),
                              bool(inf_rigid), state, crlb)
        return state, health

    def _crlb_sigmas(self, sigmas: np.ndarray) -> np.ndarray:
        """Relative weights of the edges, scaled to the sigma measured from the residuals."""
        if self._sigma_meas is None:
            return sigmas
        return sigmas * (self._sigma_meas / float(np.median(sigmas)))

    def _realize(self, active: list[int], sub: dict[int, int], edges: np.ndarray,
                 ranges: np.ndarray, sigmas: np.ndarray) -> np.ndarray | None:
        cfg = self.config.realization
        n = len(active)
        o, a = sub[self._idx[self.origin]], sub[self._idx[self.axis]]
        warm = bool(self._positions) and all(k in self._positions for k in active)
        try:
            if warm:
                init = np.stack([self._positions[k] for k in active])
                res = realize(n, edges, ranges, sigmas, o, a, init_xy=init, huber_m=cfg.huber_m,
                              max_iterations=cfg.max_iterations, tolerance_m=cfg.tolerance_m)
            elif cfg.cold_solver == "scipy":
                res = realize_scipy(n, edges, ranges, sigmas, o, a, huber_m=cfg.huber_m,
                                    max_nfev=cfg.cold_max_nfev)
            else:
                res = realize(n, edges, ranges, sigmas, o, a, huber_m=cfg.huber_m,
                              max_iterations=cfg.cold_max_nfev, tolerance_m=cfg.tolerance_m)
        except LocalizationError:
            return None
        p = res.positions_xy
        if not warm and self._positions:
            p = self._keep_mirror(active, p)
        if res.sigma_hat_m is not None and math.isfinite(res.sigma_hat_m):
            e = cfg.sigma_ema
            self._sigma_meas = (res.sigma_hat_m if self._sigma_meas is None
                                else (1 - e) * self._sigma_meas + e * res.sigma_hat_m)
        return np.asarray(p)

    def _keep_mirror(self, active: list[int], p: np.ndarray) -> np.ndarray:
        """A cold solve may come out mirrored: keep the mirror of the previous estimate."""
        common = [r for r, k in enumerate(active) if k in self._positions]
        if len(common) < 3:
            return p
        prev = np.stack([self._positions[active[r]] for r in common])
        flip = np.asarray(p * np.array([1.0, -1.0]))
        if np.sum((flip[common] - prev) ** 2) < np.sum((p[common] - prev) ** 2):
            return flip
        return p

    # ----------------------------------------------------------------- biases
    def _maybe_calibrate(self, t: float) -> None:
        """Once the snapshots are in: solve the biases, move the range filters and the
        estimate onto them (the mirror of the current estimate kept)."""
        if not self._bias.ready():
            return
        try:
            up = self._bias.calibrate(
                lambda e: self._sigma_xy.get(e, self.config.smoothing.range_sigma_m),
                self._idx[self.origin], self._idx[self.axis],
                huber_m=self.config.realization.huber_m)
        except (LocalizationError, ValueError) as exc:
            log.warning("range bias calibration failed: %s", exc)
            return
        for e in self._smoother.keys():   # move the filters onto the new bias
            self._smoother.shift(e, -up.shift_m(e))
        last = up.positions_xy
        if self._mirror_of(last, up.nodes):
            last = last * np.array([1.0, -1.0])
        self._positions = {k: last[r] for r, k in enumerate(up.nodes)}
        self._sigma_meas = None  # re-measure on the calibrated ranges
        log.info("range biases calibrated: common %.3f m, per node %s", up.common_m,
                 np.round(up.per_node_m, 3).tolist())

    def _mirror_of(self, p: np.ndarray, nodes: list[int]) -> bool:
        prev = np.stack([self._positions[k] for k in nodes])
        return bool(np.sum((p * [1, -1] - prev) ** 2) < np.sum((p - prev) ** 2))

    # ----------------------------------------------------------------- orientation
    def _common(self, p_gauge: np.ndarray) -> np.ndarray:
        if not self._oriented:
            return p_gauge
        return np.asarray(self._rot @ p_gauge + self._shift)

    def _track_frame(self, deltas: Mapping[str, tuple[np.ndarray, bool]]) -> None:
        """The gauge frame follows the origin and axis nodes as they move; the common frame
        does not.  Re-fit common = Rot(phi) M gauge + t each epoch on the nodes whose motion
        in the common frame is known: static nodes (zero) and robots whose VIO displacement
        is in the common frame (weighted 2D Kabsch, mirror M kept)."""
        m = np.diag([1.0, -1.0 if self._mirrored else 1.0])
        h, c = [], []
        for k, p in self._positions.items():
            prev = self._prev_common.get(k)
            if prev is None:
                continue
            name = self.nodes[k]
            if name not in self.ugvs and name not in self.mavs:
                d = np.zeros(2)
            elif name in deltas and deltas[name][1]:
                d = deltas[name][0]
            else:
                continue
            h.append(m @ p)
            c.append(prev + d)
        if not h:
            return
        ha, ca = np.array(h), np.array(c)
        rot = self._rot @ m          # current Rot(phi)
        if len(ha) >= 2 and float(np.ptp(ha, axis=0).max()) > 1e-6:
            mh, mc = ha.mean(axis=0), ca.mean(axis=0)
            cov = (ha - mh).T @ (ca - mc)
            phi = math.atan2(cov[0, 1] - cov[1, 0], cov[0, 0] + cov[1, 1])
            rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        self._rot = rot @ m
        self._shift = np.asarray(np.mean(ca - ha @ rot.T, axis=0))
        self._theta = math.atan2(rot[1, 0], rot[0, 0])

    def _orient(self, scans: Sequence[LidarScan]) -> bool:
        cfg = self.config.orientation
        for scan in scans:
            u = self._idx.get(scan.ugv)
            yaw_off = self._yaw_off.get(scan.ugv)
            vio = self._vio_prev.get(scan.ugv)
            if u is None or u not in self._positions or yaw_off is None:
                continue
            yaw = yaw_off + (wxyz_to_yaw(np.asarray(vio.orientation_wxyz)) if vio else 0.0)
            mavs = [m for m in scan.visible_mavs if m in self._idx
                    and self._idx[m] in self._positions]
            if len(mavs) < max(cfg.min_visible, 1) or len(scan.points_xyz) == 0:
                continue
            rel = np.stack([self._positions[self._idx[m]] - self._positions[u] for m in mavs])
            z = np.array([self._heights.get(m, 0.0) - cfg.ugv_body_height_m for m in mavs])
            res = search_orientation(scan.points_xyz, rel, z, ugv_yaw_rad=yaw, r_mav_m=cfg.r_mav_m,
                                     coarse_steps=cfg.coarse_steps,
                                     tolerance_rad=cfg.tolerance_rad,
                                     refine_candidates=cfg.refine_candidates)
            if res.score >= cfg.min_score * len(mavs):
                self._theta, self._mirrored, self._oriented = res.theta_rad, res.mirrored, True
                c, sn = math.cos(res.theta_rad), math.sin(res.theta_rad)
                self._rot = np.array([[c, -sn], [sn, c]]) @ np.diag(
                    [1.0, -1.0 if res.mirrored else 1.0])
                # the origin UGV's odometry frame is the common frame: its VIO position
                # places the gauge origin (it may have moved since the start)
                ov = self._vio_prev.get(self.origin)
                self._shift = (np.asarray(ov.position_xyz, dtype=float)[:2]
                               if ov is not None and self.origin in self.ugvs else np.zeros(2))
                log.info("oriented: theta %.4f rad, mirrored %s, score %.3f (other %.3f)",
                         res.theta_rad, res.mirrored, res.score, res.other_mirror_score)
                return True
        return False

    def _update_yaw_offsets(self) -> None:
        """Yaw of each robot's odometry frame in the common frame, from its VIO displacement
        against its UWB displacement (after orientation, once it has moved enough)."""
        if not self._oriented:
            return
        for robot, s in self._vio_prev.items():
            k = self._idx.get(robot)
            if k is None or k not in self._positions or robot in self._yaw_off:
                continue
            v = np.asarray(s.position_xyz, dtype=float)[:2]
            g = self._common(self._positions[k])
            ref = self._motion_ref.setdefault(robot, (v, g))
            dv, dg = v - ref[0], g - ref[1]
            if np.linalg.norm(dv) < 1.0 or np.linalg.norm(dg) < 1.0:
                continue
            pairs = self._motion.setdefault(robot, [])
            pairs.append((dv, dg))
            self._motion_ref[robot] = (v, g)
            if len(pairs) >= 3:
                cross = sum(p[0][0] * p[1][1] - p[0][1] * p[1][0] for p in pairs)
                dot = sum(float(p[0] @ p[1]) for p in pairs)
                self._yaw_off[robot] = math.atan2(cross, dot)

    # ----------------------------------------------------------------- output
    def _result(self, t: float, state: LocalizerState, health: HealthRecord
                ) -> LocalizationResult:
        positions: dict[str, np.ndarray] = {}
        poses: dict[str, Pose] = {}
        if self._localized:
            for k, p in self._positions.items():
                positions[self.nodes[k]] = self._common(p).copy()
        if self._oriented:
            for name, p in positions.items():
                vio = self._vio_prev.get(name)
                if vio is None:
                    continue
                q = np.asarray(vio.orientation_wxyz, dtype=float)
                q = quat_mul_wxyz(yaw_to_wxyz(self._yaw_off.get(name, 0.0)), q)
                poses[name] = Pose(np.array([p[0], p[1], self._heights.get(name, 0.0)]), q)
        rejected = Counter(self._rejected)
        return LocalizationResult(
            t_s=t, state=state, health=health, positions_xy=positions, poses=poses,
            orientation_rad=self._theta if self._oriented else None,
            mirrored=self._mirrored if self._oriented else None,
            altitude=dict(self._altitude), rejected_ranges=dict(rejected),
            sigma_measured_m=self._sigma_meas,
            crlb_m=dict(self._crlb_nodes),
            range_bias_common_m=self._bias.common_m + self.config.range_offset_m,
            range_bias_per_node_m={n: float(b) for n, b in zip(self.nodes, self._bias.node_m,
                                                               strict=True)},
            bias_calibrated=self._bias.calibrated and self.config.bias.mode != "none",
        )
