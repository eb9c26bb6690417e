"""Localization RMSE of moving robots with the rigidity-aware ranging schedule, against
round-robin and random pairs at the same air-time budget, as a figure over the budget.

Protocol. N = 20 robots in a 40 m square (the side is the radio range, 40 m), each moving
at 1 m/s with a heading random walk (0.3 rad/sqrt(s)), reflected at the walls; 10 Hz
localization cycles for 12 s; seeds 0 and 1. One UWB channel (``covis.sim.uwb.UwbModel``
with ``exchange_air_time_s = 1 ms``: 100 exchanges per cycle, requests beyond collide;
sigma 0.1 m, 5 % packet loss, the default outliers, no obstacles). Budgets 370, 500, 700
and 1000 ranges/s (37 = 2N - 3 up to 100 pairs per cycle).

Every scheme starts from the same estimate (one ranging of all pairs at t = 0, MDS, then
the warm solver) and feeds the same estimator each cycle: the latest range of every pair
from the last second, its sigma inflated by its age (``sqrt(0.1^2 + (1.5 m/s * age)^2)``:
the robots may have moved), solved by ``covis.localization.realization.realize`` warm
from the previous estimate. Only the estimate is used to plan: candidate pairs are those
whose estimated distance is below 0.95 x the radio range; the schedule is planned once a
second (``plan_schedule``, warm from the previous second's when the candidate list is
unchanged, sigma 0.1 m); round-robin ranges every candidate in turn, a pointer carried
across cycles; random draws the cycle's pairs uniformly (seeded). The truth only scores:
per cycle, the RMS over robots of the error after the best rigid alignment (rotation,
translation, reflection allowed), from t = 2 s on. Reported per budget and scheme: the
RMS of that over cycles and seeds, the 90th percentile, and the ratio schedule / round
robin. Figure: ``out/bench/schedule_sim.png``.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks._common import OUT_DIR, BenchResult
from covis.graph.schedule import plan_schedule
from covis.io.atomic import write_atomic
from covis.localization.realization import cold_start, realize
from covis.sim.uwb import UwbModel
from covis.sim.world import World

N_ROBOTS = 20
SIDE_M = 40.0
SPEED_M_S = 1.0
TURN_RAD_SQRT_S = 0.3
RATE_HZ = 10.0
DURATION_S = 12.0
WARMUP_S = 2.0
BUDGETS = (370.0, 500.0, 700.0, 1000.0)
SEEDS = (0, 1)
SCHEMES = ("schedule", "round_robin", "random")
SIGMA_M = 0.1
AGE_SPEED_M_S = 1.5
WINDOW_S = 1.0
CANDIDATE_FRACTION = 0.95


def _move(p: np.ndarray, heading: np.ndarray, rng: np.random.Generator,
          dt: float, speed_m_s: float = SPEED_M_S) -> tuple[np.ndarray, np.ndarray]:
    heading = heading + rng.normal(0.0, TURN_RAD_SQRT_S * np.sqrt(dt), heading.shape)
    q = p + speed_m_s * dt * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    for axis in range(2):  # reflect at the walls
        low, high = q[:, axis] < 0.0, q[:, axis] > SIDE_M
        q[low, axis] = -q[low, axis]
        q[high, axis] = 2.0 * SIDE_M - q[high, axis]
        flip = low | high
        if axis == 0:
            heading[flip] = np.pi - heading[flip]
        else:
            heading[flip] = -heading[flip]
    return q, heading


def _aligned_rmse(est: np.ndarray, truth: np.ndarray) -> float:
    a, b = est - est.mean(axis=0), truth - truth.mean(axis=0)
    u, _, vt = np.linalg.svd(a.T @ b)
    r = u @ vt  # orthogonal Procrustes (reflection allowed)
    return float(np.sqrt(np.mean(np.sum((a @ r - b) ** 2, axis=1))))


def _candidates(est: np.ndarray, max_range_m: float) -> np.ndarray:
    iu = np.triu_indices(len(est), 1)
    d = np.linalg.norm(est[iu[0]] - est[iu[1]], axis=1)
    keep = d < CANDIDATE_FRACTION * max_range_m
    return np.stack([iu[0][keep], iu[1][keep]], axis=1).astype(np.int64)


@dataclass
class MovingTeam:
    """The robots' start (uniform in the square, random headings), their channel and the
    generators of motion and radio, seeded as every scheme of one seed shares them."""

    rng_motion: np.random.Generator
    rng_uwb: np.random.Generator
    uwb: UwbModel
    world: World
    ids: list[str]
    truth: np.ndarray
    heading: np.ndarray


def moving_team(seed: int, n_robots: int = N_ROBOTS, sigma_m: float = SIGMA_M,
                rate_hz: float = RATE_HZ) -> MovingTeam:
    rng_motion = np.random.default_rng(seed)
    return MovingTeam(
        rng_motion=rng_motion, rng_uwb=np.random.default_rng(1000 + seed),
        uwb=UwbModel(sigma_m=sigma_m, rate_hz=rate_hz, exchange_air_time_s=1e-3),
        world=World(boxes=()), ids=[f"r{i}" for i in range(n_robots)],
        truth=rng_motion.uniform(0.0, SIDE_M, (n_robots, 2)),
        heading=rng_motion.uniform(-np.pi, np.pi, n_robots))


class PairPicker:
    """The pairs a scheme ranges in one cycle, chosen from the estimate only.

    ``schedule``: ``plan_schedule`` at the budget, planned at cycle indices that are
    multiples of the rate (once a second) or when there is no plan yet, warm from the
    previous plan when the candidate list is unchanged; ``round_robin``: the candidates in
    turn, a pointer carried across cycles; ``random``: uniformly drawn candidates
    (``rng``). ``budget / rate`` pairs per cycle.
    """

    def __init__(self, scheme: str, budget: float, rate_hz: float, sigma_m: float,
                 rng: np.random.Generator | None = None) -> None:
        self.scheme = scheme
        self.budget = budget
        self.rate_hz = rate_hz
        self.sigma_m = sigma_m
        self.rng = rng
        self.per_cycle = int(np.floor(budget / rate_hz + 1e-9))
        self.plan: Any = None
        self.plan_candidates: np.ndarray | None = None
        self.pointer = 0

    def pairs(self, index: int, est: np.ndarray, cand: np.ndarray) -> list[tuple[int, int]]:
        if self.scheme == "schedule":
            if self.plan is None or index % int(self.rate_hz) == 0:
                same = (self.plan_candidates is not None
                        and self.plan_candidates.shape == cand.shape
                        and bool(np.all(self.plan_candidates == cand)))
                self.plan = plan_schedule(est, cand, self.sigma_m, self.budget, self.rate_hz,
                                          previous=self.plan if same else None)
                self.plan_candidates = cand
            assert self.plan_candidates is not None
            chosen = self.plan_candidates
            ks = self.plan.cycles[index % len(self.plan.cycles)]
        elif self.scheme == "round_robin":
            chosen = cand
            ks = [(self.pointer + j) % len(cand) for j in range(self.per_cycle)]
            self.pointer = (self.pointer + self.per_cycle) % len(cand)
        else:
            assert self.rng is not None
            chosen = cand
            ks = self.rng.choice(len(cand), size=min(self.per_cycle, len(cand)),
                                 replace=False).tolist()
        return [(int(chosen[k, 0]), int(chosen[k, 1])) for k in ks]


class _Ranges:
    """Latest range per pair with its time (the estimator's one-second window)."""

    def __init__(self) -> None:
        self.latest: dict[tuple[int, int], tuple[float, float]] = {}

    def add(self, a: int, b: int, range_m: float, t_s: float) -> None:
        self.latest[(min(a, b), max(a, b))] = (range_m, t_s)

    def window(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        items = [(k, v) for k, v in self.latest.items() if t_s - v[1] <= WINDOW_S + 1e-9]
        edges = np.array([k for k, _ in items], dtype=np.int64).reshape(-1, 2)
        ranges = np.array([v[0] for _, v in items])
        age = np.array([t_s - v[1] for _, v in items])
        sigma = np.sqrt(SIGMA_M**2 + (AGE_SPEED_M_S * age) ** 2)
        return edges, ranges, sigma


def _run(scheme: str, budget: float, seed: int) -> list[float]:
    team = moving_team(seed)
    ids, truth, heading = team.ids, team.truth, team.heading
    picker = PairPicker(scheme, budget, RATE_HZ, SIGMA_M, np.random.default_rng(2000 + seed))
    dt = 1.0 / RATE_HZ

    def measure(pairs: list[tuple[int, int]], t_s: float, store: _Ranges) -> None:
        xyz = {ids[i]: np.array([truth[i, 0], truth[i, 1], 1.0]) for i in range(N_ROBOTS)}
        got = team.uwb.simulate(team.world, xyz, team.rng_uwb,
                                [(ids[a], ids[b]) for a, b in pairs])
        for (a, b), z, ok in zip(pairs, got.measured_m, got.received, strict=True):
            if ok:
                store.add(a, b, float(z), t_s)

    # bootstrap (every scheme alike): all pairs once, MDS + warm solve
    store = _Ranges()
    all_pairs = [(int(a), int(b)) for a, b in zip(*np.triu_indices(N_ROBOTS, 1), strict=True)]
    for start in range(0, len(all_pairs), 100):
        measure(all_pairs[start:start + 100], 0.0, store)
    e0, r0, s0 = store.window(0.0)
    est = realize(N_ROBOTS, e0, r0, s0, 0, 1, init_xy=cold_start(N_ROBOTS, e0, r0)).positions_xy

    errors: list[float] = []
    n_cycles = round(DURATION_S * RATE_HZ)
    for c in range(1, n_cycles + 1):
        t = c * dt
        truth, heading = _move(truth, heading, team.rng_motion, dt)
        pairs = picker.pairs(c - 1, est, _candidates(est, team.uwb.max_range_m))
        measure(pairs, t, store)
        edges, ranges, sigma = store.window(t)
        est = realize(N_ROBOTS, edges, ranges, sigma, 0, 1, init_xy=est).positions_xy
        if t >= WARMUP_S - 1e-9:
            errors.append(_aligned_rmse(est, truth))
    return errors


def _figure(rows: list[dict[str, Any]]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for scheme, style in zip(SCHEMES, ("o-", "s--", "^:"), strict=True):
        sel = [r for r in rows if r["scheme"] == scheme]
        ax.plot([r["budget_ranges_per_s"] for r in sel], [r["rmse_m"] for r in sel], style,
                label=scheme.replace("_", "-"))
    ax.set_xlabel("air-time budget (ranges / s, one channel, 10 Hz cycles)")
    ax.set_ylabel("localization RMSE after alignment (m)")
    ax.set_title(f"{N_ROBOTS} moving robots, {SPEED_M_S:g} m/s, {SIDE_M:g} m square")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return buf.getvalue()


def run() -> BenchResult:
    load0 = os.getloadavg()[0]
    rows: list[dict[str, Any]] = []
    for budget in BUDGETS:
        for scheme in SCHEMES:
            errs = np.concatenate([_run(scheme, budget, seed) for seed in SEEDS])
            rows.append({"budget_ranges_per_s": budget, "per_cycle": int(budget / RATE_HZ),
                         "scheme": scheme, "rmse_m": float(np.sqrt(np.mean(errs**2))),
                         "p90_m": float(np.percentile(errs, 90)),
                         "median_m": float(np.median(errs)), "cycles": int(errs.size)})
    by = {(r["budget_ranges_per_s"], r["scheme"]): r for r in rows}
    for r in rows:
        rr = by[(r["budget_ranges_per_s"], "round_robin")]["rmse_m"]
        r["vs_round_robin"] = r["rmse_m"] / rr
    path = OUT_DIR / "schedule_sim.png"
    write_atomic(path, _figure(rows))
    summary = {
        "schedule_vs_round_robin": {f"{b:g}/s": by[(b, "schedule")]["vs_round_robin"]
                                    for b in BUDGETS},
        "schedule_vs_random": {f"{b:g}/s": by[(b, "schedule")]["rmse_m"]
                               / by[(b, "random")]["rmse_m"] for b in BUDGETS},
        "figure": str(path),
        "load_average_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }
    return BenchResult(
        name="schedule_sim",
        columns=["budget_ranges_per_s", "per_cycle", "scheme", "rmse_m", "median_m", "p90_m",
                 "vs_round_robin", "cycles"],
        rows=rows,
        summary=summary,
        protocol=__doc__ or "",
    )
