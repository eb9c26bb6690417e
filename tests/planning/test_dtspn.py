"""DTSPN solver: valid tours on the shared benchmark, gap to the best known lengths, seeds."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from covis.errors import InputError, PlanningError
from covis.planning.dtspn import DtspnTour, parse_disk_instance, solve_dtspn, tour_legs
from covis.planning.dubins import dubins_lengths


def _instance(shared_data: Path, name: str) -> tuple[np.ndarray, np.ndarray, float]:
    path = shared_data / "dtspn-behdani" / "instances" / f"{name}.txt"
    centers, radii = parse_disk_instance(path.read_text(), source=str(path))
    rho = int(name.split("-")[3]) / 100.0
    return centers, radii, rho


def _best_known(shared_data: Path, name: str) -> float:
    _, n, number, delta, v = name.split("-")
    kind = "Uniform" if v == "1" else "Variable"
    with (shared_data / "dtspn-behdani" / "summary.csv").open() as fh:
        for row in csv.DictReader(fh):
            if (row["Type"] == kind and int(row["n"]) == int(n) and int(row["Number"]) == int(number)
                    and round(float(row["delta"]) * 100) == int(delta)):
                return float(row["UB"])
    raise AssertionError(f"{name} not in summary.csv")


def _assert_valid(tour: DtspnTour, centers: np.ndarray, radii: np.ndarray, rho: float) -> None:
    n = centers.shape[0]
    assert sorted(tour.order) == list(range(n)), "every region exactly once"
    q = tour.configs
    assert q.shape == (n, 3)
    dist = np.hypot(*(q[:, :2] - centers[tour.order]).T)
    assert np.all(dist <= radii[tour.order]), "every visit point inside its disk"
    # the length is the sum of the shortest Dubins paths, closing back to the first
    legs, _ = dubins_lengths(q, np.roll(q, -1, axis=0), rho)
    assert tour.length == pytest.approx(float(legs.sum()), rel=1e-12)
    assert tour.closed


def _centre_tsp_lower_bound(centers: np.ndarray) -> float:
    """Exact Euclidean TSP of the centres (Held-Karp) for n <= 11; beyond, the minimum
    spanning tree (a lower bound of every closed tour), computed independently."""
    d = np.hypot(*(centers[:, None, :] - centers[None, :, :]).transpose(2, 0, 1))
    n = centers.shape[0]
    if n > 11:
        from scipy.sparse.csgraph import minimum_spanning_tree

        return float(minimum_spanning_tree(d).sum())
    # Held-Karp: best[S][j] = shortest path from 0 through set S (bits over 1..n-1) ending at j
    full = 1 << (n - 1)
    best = np.full((full, n), np.inf)
    for j in range(1, n):
        best[1 << (j - 1), j] = d[0, j]
    for s in range(1, full):
        for j in range(1, n):
            if not s >> (j - 1) & 1 or not np.isfinite(best[s, j]):
                continue
            for k in range(1, n):
                if s >> (k - 1) & 1:
                    continue
                t = s | 1 << (k - 1)
                best[t, k] = min(best[t, k], best[s, j] + d[j, k])
    return float(min(best[full - 1, j] + d[j, 0] for j in range(1, n)))


def test_centre_tsp_lower_bound_matches_brute_force() -> None:
    import itertools

    rng = np.random.default_rng(5)
    pts = rng.uniform(0.0, 10.0, (7, 2))
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    brute = min(d[0, p[0]] + sum(d[a, b] for a, b in itertools.pairwise(p)) + d[p[-1], 0]
                for p in itertools.permutations(range(1, 7)))
    assert _centre_tsp_lower_bound(pts) == pytest.approx(brute, rel=1e-12)


@pytest.mark.parametrize("name", ["dtspn-06-01-025-0", "dtspn-10-01-050-1", "dtspn-20-01-100-0",
                                  "dtspn-30-02-025-1"])
def test_tour_is_valid_on_shared_instances(shared_data: Path, name: str) -> None:
    centers, radii, rho = _instance(shared_data, name)
    # a round budget, not a wall-clock limit: the result must not depend on machine load
    tour = solve_dtspn(centers, radii, rho, time_limit_s=60.0, max_rounds=1,
                       rng=np.random.default_rng(0))
    _assert_valid(tour, centers, radii, rho)
    # any closed curve touching every disk is at least the Euclidean TSP of its visit
    # points, which is at least the Euclidean TSP of the centres minus two radii per region
    assert tour.length >= _centre_tsp_lower_bound(centers) - 2.0 * float(radii.sum()) - 1e-9
    assert tour.length <= 1.1 * _best_known(shared_data, name) + 1e-9


@pytest.mark.parametrize("name", ["dtspn-06-03-025-1", "dtspn-06-02-100-0", "dtspn-08-02-050-0",
                                  "dtspn-08-09-100-1"])
def test_gap_to_best_known_on_small_instances(shared_data: Path, name: str) -> None:
    centers, radii, rho = _instance(shared_data, name)
    tour = solve_dtspn(centers, radii, rho, time_limit_s=60.0, max_rounds=1,
                       rng=np.random.default_rng(1))
    _assert_valid(tour, centers, radii, rho)
    ub = _best_known(shared_data, name)
    assert tour.length <= 1.05 * ub
    # the reference is a proven branch-and-bound result: we cannot be far below it
    assert tour.length >= 0.99 * ub


def test_point_like_regions_approach_euclidean_tour() -> None:
    """Tiny disks and a tiny turning radius: the tour tends to the square's perimeter."""
    centers = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [5.0, -0.5]])
    radii = np.full(5, 1e-3)
    rho = 1e-3
    tour = solve_dtspn(centers, radii, rho, time_limit_s=0.5, rng=np.random.default_rng(0))
    _assert_valid(tour, centers, radii, rho)
    perimeter = 20.0 + 10.0 + 2 * math.hypot(5.0, 0.5)
    assert perimeter - 10 * 1e-3 <= tour.length <= perimeter + 4 * 2 * math.pi * rho


def test_common_point_gives_zero_length() -> None:
    centers = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]])
    radii = np.array([0.7, 0.7, 0.7])
    tour = solve_dtspn(centers, radii, 0.5, time_limit_s=0.2, rng=np.random.default_rng(0))
    _assert_valid(tour, centers, radii, 0.5)
    assert tour.length == 0.0


def test_same_seed_same_tour(shared_data: Path) -> None:
    centers, radii, rho = _instance(shared_data, "dtspn-10-03-050-0")
    # a round budget, the time limit only a safety net far beyond a round (even on a
    # loaded machine compiling the Dubins kernels first): the tour depends on the seed only
    runs = [solve_dtspn(centers, radii, rho, time_limit_s=600.0, max_rounds=1,
                        rng=np.random.default_rng(42)) for _ in range(2)]
    assert runs[0].order == runs[1].order
    np.testing.assert_array_equal(runs[0].configs, runs[1].configs)
    assert runs[0].length == runs[1].length


def test_open_path_from_fixed_start(shared_data: Path) -> None:
    centers, radii, rho = _instance(shared_data, "dtspn-08-02-050-1")
    start = np.array([-1.0, -1.0, 0.3])
    tour = solve_dtspn(centers, radii, rho, time_limit_s=0.4, rng=np.random.default_rng(0),
                       start=start, closed=False)
    assert not tour.closed
    assert sorted(tour.order) == list(range(centers.shape[0]))
    np.testing.assert_array_equal(tour.start, start)
    seq = np.vstack([start, tour.configs])
    legs, _ = dubins_lengths(seq[:-1], seq[1:], rho)
    assert tour.length == pytest.approx(float(legs.sum()), rel=1e-12)
    dist = np.hypot(*(tour.configs[:, :2] - centers[tour.order]).T)
    assert np.all(dist <= radii[tour.order])
    # an open path is never longer than the best closed tour through the same start
    closed = solve_dtspn(centers, radii, rho, time_limit_s=0.4, rng=np.random.default_rng(0),
                         start=start, closed=True)
    assert closed.closed
    assert closed.length == pytest.approx(
        float(tour_legs(closed.configs, rho, closed=True, start=start).sum()), rel=1e-12)
    assert tour.length <= closed.length + 1e-9


def test_start_inside_a_region_visits_it_at_the_start() -> None:
    centers = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]])
    radii = np.array([1.0, 0.5, 0.5])
    start = np.array([0.2, 0.1, 0.0])
    tour = solve_dtspn(centers, radii, 1.0, time_limit_s=0.3, rng=np.random.default_rng(0),
                       start=start, closed=False)
    assert tour.order[0] == 0
    np.testing.assert_array_equal(tour.configs[0], start)


@pytest.mark.parametrize(("centers", "radii", "rho"), [
    (np.zeros((0, 2)), np.zeros(0), 1.0),
    (np.zeros((2, 2)), np.array([1.0, -1.0]), 1.0),
    (np.zeros((2, 2)), np.array([1.0, 0.0]), 1.0),
    (np.array([[0.0, math.nan], [1.0, 1.0]]), np.ones(2), 1.0),
    (np.zeros((2, 2)), np.ones(2), 0.0),
    (np.zeros((2, 2)), np.ones(2), -2.0),
])
def test_bad_problems_raise(centers: np.ndarray, radii: np.ndarray, rho: float) -> None:
    with pytest.raises(PlanningError):
        solve_dtspn(centers, radii, rho, rng=np.random.default_rng(0))


@pytest.mark.parametrize(("text", "fragment"), [
    ("1 2 3\n4 5\n", "line 2"),
    ("1 2 3\n\n4 five 6\n", "line 3"),
    ("1 2 -3\n", "radius must be positive"),
    ("1 2 0\n", "radius must be positive"),
    ("1 nan 1\n", "non-finite"),
    ("inf 2 1\n", "non-finite"),
    ("# only a comment\n\n", "no regions"),
])
def test_parse_rejects_bad_lines(text: str, fragment: str) -> None:
    with pytest.raises(InputError, match=fragment):
        parse_disk_instance(text, source="x.txt")


def test_parse_reads_shared_format(shared_data: Path) -> None:
    path = shared_data / "dtspn-behdani" / "instances" / "dtspn-06-01-025-0.txt"
    centers, radii = parse_disk_instance(path.read_text())
    raw = np.loadtxt(path)
    np.testing.assert_array_equal(centers, raw[:, :2])
    np.testing.assert_array_equal(radii, raw[:, 2])


def test_tests_use_only_the_tuning_half() -> None:
    """The shared instances were split once (benchmarks/dtspn_split.json): settings are
    tuned and tested on one half; the other is only reported by the benchmark."""
    import json
    import re

    root = Path(__file__).resolve().parents[2]
    split = json.loads((root / "benchmarks" / "dtspn_split.json").read_text())
    tune, held = set(split["tune"]), set(split["held_out"])
    assert len(tune) == len(held) == 300 and not tune & held
    used = set()
    for f in (root / "tests" / "planning").glob("test_dtspn*.py"):
        used |= set(re.findall(r"dtspn-\d\d-\d\d-\d\d\d-\d", f.read_text()))
    assert used and used <= tune, sorted(used - tune)


def test_etspn_points_for_a_fixed_order_closed_form_and_brute_force() -> None:
    """The Euclidean-TSPN score of an order: the closed form for collinear disks (the tour
    runs between the two outer disks' inner points, through the middle one) and brute
    force over a finer boundary grid for three separated disks."""
    from covis.planning.dtspn.starts import _etspn_points

    centers = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    radii = np.ones(3)
    pts, length = _etspn_points(centers, radii, np.arange(3))
    assert length == pytest.approx(2 * (10.0 - 2.0), rel=1e-9)
    assert np.all(np.hypot(*(pts - centers).T) <= radii + 1e-12)

    centers = np.array([[0.0, 0.0], [6.0, 1.0], [2.0, 5.0]])
    radii = np.array([0.8, 1.2, 0.5])
    pts, length = _etspn_points(centers, radii, np.arange(3))
    assert np.all(np.hypot(*(pts - centers).T) <= radii + 1e-12)
    assert length == pytest.approx(float(np.hypot(*(np.roll(pts, -1, axis=0) - pts).T).sum()))
    ang = np.arange(96) * (2 * math.pi / 96)
    ring = [c + r * np.c_[np.cos(ang), np.sin(ang)] for c, r in zip(centers, radii, strict=True)]
    a, b, c = (p.reshape(shape) for p, shape in zip(ring, ((-1, 1, 1, 2), (1, -1, 1, 2),
                                                           (1, 1, -1, 2)), strict=True))
    brute = (np.hypot(*np.moveaxis(a - b, -1, 0)) + np.hypot(*np.moveaxis(b - c, -1, 0))
             + np.hypot(*np.moveaxis(c - a, -1, 0))).min()
    assert brute - 1e-9 <= length <= brute * 1.005


def test_alternated_etspn_start_gives_a_valid_tour(shared_data: Path) -> None:
    """The optional start (``etspn_rounds``): a valid tour within 10 % of the best known."""
    from covis.planning.dtspn import DtspnSettings

    name = "dtspn-10-01-100-0"
    centers, radii, rho = _instance(shared_data, name)
    tour = solve_dtspn(centers, radii, rho, time_limit_s=60.0, max_rounds=1,
                       rng=np.random.default_rng(0), settings=DtspnSettings(etspn_rounds=3))
    _assert_valid(tour, centers, radii, rho)
    assert tour.length <= 1.1 * _best_known(shared_data, name) + 1e-9


def test_start_orders_are_distinct_up_to_rotation_and_reversal() -> None:
    from covis.planning.dtspn.starts import _canonical

    order = np.array([3, 0, 4, 1, 2])
    same = [np.roll(order, k) for k in range(5)] + [np.roll(order[::-1], k) for k in range(5)]
    assert {_canonical(o) for o in same} == {(0, 3, 2, 1, 4)}
    assert _canonical(np.array([0, 1, 3, 2, 4])) != _canonical(order)


def test_merged_disks_lie_inside_every_member() -> None:
    """The merged start's disks (``_merge_disks``): every point of a merged disk (a dense
    boundary and the centre, checked by distance to each member's centre) is inside all
    of its members; the members partition the regions; disjoint disks stay as they are;
    a disk inside another replaces the pair."""
    from covis.planning.dtspn.starts import _merge_disks

    rng = np.random.default_rng(3)
    centers = rng.uniform(0.0, 8.0, size=(25, 2))
    radii = rng.uniform(0.5, 1.5, size=25)
    mc, mr, members = _merge_disks(centers, radii)
    assert sorted(g for grp in members for g in grp) == list(range(25))
    assert len(members) < 25 and max(len(g) for g in members) >= 4  # dense: 3 levels merge
    ang = np.linspace(0.0, 2 * math.pi, 361)
    for c, r, grp in zip(mc, mr, members, strict=True):
        assert r > 0.0
        pts = np.vstack([c, c + r * np.c_[np.cos(ang), np.sin(ang)]])
        for g in grp:
            assert np.all(np.hypot(*(pts - centers[g]).T) <= radii[g] * (1 + 1e-12) + 1e-12)
    far = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    fc, fr, fm = _merge_disks(far, np.ones(3))
    assert fm == [[0], [1], [2]] and np.array_equal(fc, far) and np.array_equal(fr, np.ones(3))
    nc, nr, nm = _merge_disks(np.array([[0.0, 0.0], [0.3, 0.0]]), np.array([2.0, 0.5]))
    assert nm == [[0, 1]] and np.allclose(nc, [[0.3, 0.0]]) and np.allclose(nr, [0.5])


def test_merged_start_gives_a_valid_tour() -> None:
    """The optional merged-disk start (``merged_order``) on overlapping disks: every
    region exactly once, each visit in its disk, the length the sum of its legs."""
    from covis.planning.dtspn import DtspnSettings
    from covis.planning.dtspn.starts import _merge_disks

    rng = np.random.default_rng(11)
    centers = rng.uniform(0.0, 6.0, size=(9, 2))
    radii = rng.uniform(0.6, 1.2, size=9)
    assert len(_merge_disks(centers, radii)[2]) < 9  # some disks do overlap
    tour = solve_dtspn(centers, radii, 0.5, time_limit_s=30.0, max_rounds=1,
                       rng=np.random.default_rng(0), settings=DtspnSettings(merged_order=True))
    _assert_valid(tour, centers, radii, 0.5)


def test_etspn_ils_closed_form_and_brute_force_over_orders() -> None:
    """The iterated local search of the Euclidean TSPN (``_etspn_ils``): five collinear
    disks given shuffled give the closed-form tour (twice the distance between the outer
    disks' inner points); on seven random disks its shortest order is within 0.5 % of
    the best of all 360 orders' Euclidean-TSPN scores, and every pool entry is a
    permutation."""
    import itertools

    from covis.planning.dtspn import DtspnSettings
    from covis.planning.dtspn.problem import _Problem
    from covis.planning.dtspn.starts import _etspn_ils, _etspn_points

    centers = np.array([[10.0, 0.0], [0.0, 0.0], [20.0, 0.0], [5.0, 0.0], [15.0, 0.0]])
    radii = np.ones(5)
    prob = _Problem(centers, radii, 1.0, None, True, DtspnSettings())
    pool = _etspn_ils(prob, 10, np.random.default_rng(0))
    _, length = _etspn_points(centers, radii, pool[0])
    assert length == pytest.approx(2 * (20.0 - 2.0), rel=1e-9)

    rng = np.random.default_rng(3)
    centers = rng.uniform(0.0, 12.0, size=(7, 2))
    radii = rng.uniform(0.3, 1.5, size=7)
    prob = _Problem(centers, radii, 1.0, None, True, DtspnSettings())
    pool = _etspn_ils(prob, 30, np.random.default_rng(1))
    assert all(sorted(o.tolist()) == list(range(7)) for o in pool)
    brute = min(_etspn_points(centers, radii, np.r_[0, np.array(p)])[1]
                for p in itertools.permutations(range(1, 7)) if p[0] < p[-1])
    ils = _etspn_points(centers, radii, pool[0])[1]
    assert brute - 1e-9 <= ils <= brute * 1.005
