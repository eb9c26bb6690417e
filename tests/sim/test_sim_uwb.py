"""UWB model statistics: Gaussian noise, NLOS bias only when blocked, loss, range limit."""

from __future__ import annotations

import numpy as np
import pytest

from covis.graph import RangeMeasurement
from covis.sim import Box, UwbModel, World, segment_blocked


def _grid_nodes(n: int, rng: np.random.Generator, x_range=(-6.0, 6.0)) -> dict[str, np.ndarray]:
    return {f"n{i}": np.array([rng.uniform(*x_range), rng.uniform(-6, 6), rng.uniform(0, 2)])
            for i in range(n)}


def test_los_noise_mean_and_std() -> None:
    model = UwbModel(outlier_prob_los=0.0, packet_loss=0.0)
    rng = np.random.default_rng(0)
    world = World(boxes=())
    errs = []
    for _ in range(20):
        r = model.simulate(world, _grid_nodes(30, rng), rng)
        assert not r.nlos.any()
        errs.append(r.measured_m - r.true_m)
    e = np.concatenate(errs)  # 20 x 435 samples
    assert abs(e.mean()) < 4 * 0.10 / np.sqrt(e.size)
    assert e.std() == pytest.approx(0.10, rel=0.03)


def test_default_noise_is_robustly_gaussian_with_rare_outliers() -> None:
    model = UwbModel()
    rng = np.random.default_rng(1)
    r = model.simulate(World(boxes=()), _grid_nodes(60, rng), rng)
    e = r.measured_m - r.true_m
    mad_sigma = 1.4826 * np.median(np.abs(e - np.median(e)))
    assert mad_sigma == pytest.approx(0.10, rel=0.08)
    frac = r.outlier.mean()
    assert frac < 0.01  # LoS outliers are rare (0.2 % by default)
    assert np.all(e[r.outlier] > 1.0 - 0.5)


def test_nlos_bias_only_when_blocked() -> None:
    wall = Box(np.array([-0.5, -100.0, 0.0]), np.array([0.5, 100.0, 3.0]))
    world = World(boxes=(wall,))
    model = UwbModel(packet_loss=0.0, outlier_prob_los=0.0, outlier_prob_nlos=0.0)
    rng = np.random.default_rng(2)
    left = {f"l{i}": np.array([-3.0 - i * 0.3, 0.5 * i, 1.0]) for i in range(10)}
    right = {f"r{i}": np.array([3.0 + i * 0.2, -0.4 * i, 1.5]) for i in range(10)}
    errs_nlos, errs_los = [], []
    for _ in range(30):
        r = model.simulate(world, {**left, **right}, rng)
        cross = np.array([a[0] != b[0] for a, b in r.pairs])
        np.testing.assert_array_equal(r.nlos, cross)  # exactly the pairs across the wall
        e = r.measured_m - r.true_m
        errs_nlos.append(e[cross])
        errs_los.append(e[~cross])
    en, el = np.concatenate(errs_nlos), np.concatenate(errs_los)
    # bias U(0.3, 1.0): mean 0.65, variance 0.7^2/12 + 0.1^2
    assert en.mean() == pytest.approx(0.65, abs=4 * np.sqrt(0.7**2 / 12 + 0.01) / np.sqrt(en.size))
    assert en.std() == pytest.approx(np.sqrt(0.7**2 / 12 + 0.01), rel=0.06)
    assert abs(el.mean()) < 4 * 0.1 / np.sqrt(el.size)
    assert en.min() > 0.3 - 5 * 0.1


def test_packet_loss_rate_and_max_range() -> None:
    model = UwbModel(max_range_m=8.0)
    rng = np.random.default_rng(3)
    world = World(boxes=())
    received, in_range = 0, 0
    for _ in range(10):
        r = model.simulate(world, _grid_nodes(40, rng), rng)
        near = r.true_m <= 8.0
        assert not np.any(r.received & ~near)  # nothing beyond max range
        received += int(r.received.sum())
        in_range += int(near.sum())
    loss = 1 - received / in_range
    assert loss == pytest.approx(0.05, abs=4 * np.sqrt(0.05 * 0.95 / in_range))


def test_measure_returns_range_measurements_in_mapping_order() -> None:
    model = UwbModel(packet_loss=0.0)
    pos = {"ugv0": np.zeros(3), "mav0": np.array([3.0, 4.0, 0.0]), "uwb0": np.array([0, 1.0, 0])}
    ms = model.measure(World(boxes=()), pos, 1.5, np.random.default_rng(0))
    assert [(m.a, m.b) for m in ms] == [("ugv0", "mav0"), ("ugv0", "uwb0"), ("mav0", "uwb0")]
    assert all(isinstance(m, RangeMeasurement) and m.t_s == 1.5 and m.sigma_m == 0.10 for m in ms)
    assert ms[0].range_m == pytest.approx(5.0, abs=0.6)


def test_segment_blocked_agrees_with_nlos_flags_in_a_cluttered_world() -> None:
    rng = np.random.default_rng(4)
    boxes = tuple(Box(c - 0.5, c + 0.5) for c in rng.uniform([-4, -4, 0.5], [4, 4, 0.5], (6, 3)))
    world = World(boxes=boxes)
    nodes = _grid_nodes(15, rng)
    r = UwbModel().simulate(world, nodes, rng)
    a = np.array([nodes[p] for p, _ in r.pairs])
    b = np.array([nodes[q] for _, q in r.pairs])
    np.testing.assert_array_equal(r.nlos, segment_blocked(world, a, b))
    assert r.nlos.any() and not r.nlos.all()


def test_schedule_pairs_are_ranged_in_order_and_the_air_time_budget_collides() -> None:
    nodes = {f"n{i}": np.array([float(i), 0.0, 0.0]) for i in range(6)}
    cycle = [("n0", "n1"), ("n2", "n5"), ("n0", "n1"), ("n3", "n4"), ("n1", "n4")]
    ideal = UwbModel(packet_loss=0.0, outlier_prob_los=0.0)
    r = ideal.simulate(World(boxes=()), nodes, np.random.default_rng(0), pairs=cycle)
    assert r.pairs == cycle and r.received.all() and not r.collided.any()
    np.testing.assert_allclose(r.true_m, [1.0, 3.0, 1.0, 1.0, 3.0])
    # 10 Hz with 30 ms per exchange: 3 exchanges fit in an epoch, the rest collide
    tight = UwbModel(packet_loss=0.0, outlier_prob_los=0.0, exchange_air_time_s=0.03)
    assert tight.exchanges_per_epoch == 3
    r2 = tight.simulate(World(boxes=()), nodes, np.random.default_rng(0), pairs=cycle)
    np.testing.assert_array_equal(r2.collided, [False, False, False, True, True])
    np.testing.assert_array_equal(r2.received, ~r2.collided)
    np.testing.assert_array_equal(r2.measured_m, r.measured_m)  # same draws, same order
    ms = tight.measure(World(boxes=()), nodes, 0.5, np.random.default_rng(0), pairs=cycle)
    assert [(m.a, m.b) for m in ms] == cycle[:3]


def test_all_pairs_under_a_budget_lose_what_does_not_fit() -> None:
    rng = np.random.default_rng(5)
    nodes = _grid_nodes(20, rng)  # 190 pairs at 10 Hz need 190 exchanges per 0.1 s
    model = UwbModel(packet_loss=0.0, exchange_air_time_s=0.001)  # 100 per epoch
    r = model.simulate(World(boxes=()), nodes, rng)
    assert int((~r.collided).sum()) == 100 and int(r.received.sum()) == 100


def test_unknown_scheduled_node_is_an_error() -> None:
    from covis.errors import SimulationError

    with pytest.raises(SimulationError, match="unknown UWB node 'zz'"):
        UwbModel().simulate(World(boxes=()), {"a": np.zeros(3)}, np.random.default_rng(0),
                            pairs=[("a", "zz")])
