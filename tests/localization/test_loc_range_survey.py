"""Declared range-offset surveys (``ranges.node_offsets_m`` / ``pair_offsets_m``), known answers.

The synthetic driving case-4 team (``driving_team``, five robots driving after 5 s) is made
without per-pair offsets, then known per-node offsets (antenna delays) and per-pair offsets
are added to its ranges.  Truth: the generator's antenna positions.  The reference is the
same team without the added offsets: declaring the true offsets must bring the error back
to that level, and a survey derived (``survey_range_offsets``) from a calibration recording
of the same module set (another seed: other motion and noise, the same offsets) must do the
same on a recording it was not read from.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from covis.cli import app
from covis.evaluation import align_2d
from covis.evaluation.localize import survey_range_offsets
from covis.io.localize_config import load_run_config
from covis.io.uwb_replay import read_ranges
from covis.runs.localize import run_localize
from covis.sim.uwb_bag import SyntheticTeam, driving_team, write_tiers_bag

pytestmark = pytest.mark.slow   # four 20 s bags through covis localize

NS = 1_000_000_000
T0_NS = 1_700_000_000 * NS
CASE4 = Path(__file__).resolve().parents[2] / "configs" / "tiers-uwb-case4.yaml"
NAMES = [str(k) for k in range(1, 9)]
LEVER = (-0.14, 0.0, 0.0)


def _offsets(seed: int) -> tuple[dict[str, float], dict[tuple[str, str], float]]:
    """Known per-node offsets (spread 0.08 m) and per-pair offsets (the case-4 spread)."""
    rng = np.random.default_rng(1000 + seed)
    node = {n: float(rng.normal(0.0, 0.08)) for n in NAMES}
    pair = {(a, b): float(rng.normal(0.0, 0.086)) for i, a in enumerate(NAMES)
            for b in NAMES[i + 1:]}
    return node, pair


def _team(seed: int, node: dict[str, float] | None, pair: dict[tuple[str, str], float] | None
          ) -> SyntheticTeam:
    team = driving_team(np.random.default_rng(seed), duration_s=20.0, pair_offset_sigma_m=0.0,
                        nlos_rate=0.0)
    if node is None or pair is None:
        return team
    return replace(team, ranges=[(t, a, b, r + node[a] + node[b] + pair[min(a, b), max(a, b)])
                                 for t, a, b, r in team.ranges])


def _config(tmp: Path, name: str, ranges: dict[str, Any], *, truth_all: bool = False) -> Path:
    raw = yaml.safe_load(CASE4.read_text())
    raw["ranges"].update(ranges)
    if truth_all:   # a calibration recording: every module under truth, antennas known
        for n in NAMES:   # (node 8 is the module of no robot: no lever arm)
            raw["nodes"][n] = {**(raw["nodes"][n] or {}),
                               "antenna_m": list(LEVER) if n != "8" else [0.0, 0.0, 0.0],
                               "truth": f"/vrpn_client_node/turtlebot{n}/pose"}
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _antenna_rmse(team: SyntheticTeam, results: Any, after_s: float = 5.0) -> float:
    """Per-epoch aligned RMSE against the generator's antenna positions after ``after_s``."""
    truth = {k: (team.antenna_xy(k) if k != "8" else team.truth_xy_yaw[k][:, :2])
             for k in NAMES}
    tt = team.truth_t_ns
    sq: list[float] = []
    for res in results:
        t = res.t_ns - T0_NS
        if t < after_s * NS or set(res.positions_xy) != set(NAMES):
            continue
        tru = np.stack([[np.interp(t, tt, truth[k][:, c]) for c in range(2)] for k in NAMES])
        est = np.stack([res.positions_xy[k] for k in NAMES])
        sq.extend(align_2d(est, tru).errors_m ** 2)
    return float(np.sqrt(np.mean(sq)))


def _run(tmp: Path, name: str, team: SyntheticTeam, ranges: dict[str, Any]) -> float:
    bag = write_tiers_bag(team, tmp / f"{name}_bag", t0_ns=T0_NS)
    cfg = load_run_config(_config(tmp, name, ranges))
    summary = run_localize(bag, cfg, tmp / f"{name}.out")
    resolved = yaml.safe_load((tmp / f"{name}.out" / "config.resolved.yaml").read_text())
    for k, v in ranges.items():    # the declaration is part of the resolved config
        assert resolved["ranges"][k] == v
    return _antenna_rmse(team, summary.run.results)


def _declared(node: dict[str, float], pair: dict[tuple[str, str], float]) -> dict[str, Any]:
    return {"node_offsets_m": node, "pair_offsets_m": {f"{a}-{b}": v for (a, b), v in pair.items()}}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Seed 0 with and without the known offsets, no declaration: the two reference RMSEs."""
    tmp = tmp_path_factory.mktemp("survey")
    node, pair = _offsets(0)
    team = _team(0, node, pair)
    return {"tmp": tmp, "node": node, "pair": pair, "team": team,
            "clean": _run(tmp, "clean", _team(0, None, None), {}),
            "biased": _run(tmp, "biased", team, {})}


def test_the_offsets_cost_accuracy(reference: dict[str, Any]) -> None:
    assert reference["biased"] > 2.0 * reference["clean"], reference


def test_declaring_the_true_offsets_removes_their_error(reference: dict[str, Any]) -> None:
    r = reference
    declared = _run(r["tmp"], "declared", r["team"], _declared(r["node"], r["pair"]))
    assert declared < 1.05 * r["clean"] + 0.002, (r["clean"], r["biased"], declared)


def test_a_survey_from_a_calibration_recording_serves_another(reference: dict[str, Any]
                                                              ) -> None:
    r = reference
    tmp, node, pair = r["tmp"], r["node"], r["pair"]
    # calibration recording: the same modules (same offsets), other motion and noise
    cal_bag = write_tiers_bag(_team(7, node, pair), tmp / "cal_bag", t0_ns=T0_NS,
                              truth_nodes=tuple(NAMES))
    cal_cfg = load_run_config(_config(tmp, "cal", {}, truth_all=True))
    rows, truth = read_ranges(cal_bag, cal_cfg)
    survey = survey_range_offsets(rows, truth, cal_cfg)
    offsets = survey["ranges"]["pair_offsets_m"]
    # each pair's offset is recovered: common 0.27 + o_a + o_b + o_ab (white 0.03 m noise
    # at 7 Hz over 20 s: the median is good to a few mm)
    want = {f"{a}-{b}": 0.27 + node[a] + node[b] + v for (a, b), v in pair.items()}
    assert set(offsets) == set(want)
    err = np.array([offsets[k] - want[k] for k in want])
    assert np.max(np.abs(err)) < 0.012, err
    assert 0.0 <= survey["ranges"]["pair_offsets_sigma_m"] < 0.01
    # per node: the least-squares node offsets of the true pair offsets (complete graph:
    # every node's value is determined; the per-pair part is what they leave)
    by_node = survey_range_offsets(rows, truth, cal_cfg, per="node")["ranges"]
    got = np.array([by_node["node_offsets_m"][n] for n in NAMES])
    lsq = np.linalg.lstsq(
        np.array([[1.0 * (n in (a, b)) for n in NAMES] for a, b in pair]),
        np.array([want[f"{a}-{b}"] for a, b in pair]), rcond=None)[0]
    assert np.max(np.abs(got - lsq)) < 0.01, (got, lsq)
    # the same survey through covis localize --survey-offsets: a config fragment that a
    # config of another recording takes as it is
    out = tmp / "survey.yaml"
    res = CliRunner().invoke(app, ["localize", str(cal_bag), "--config", str(tmp / "cal.yaml"),
                                   "--out", str(tmp / "cal.out"), "--quiet",
                                   "--survey-offsets", str(out)])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert text.startswith("# Range-offset survey") and "CALIBRATION" in text
    assert yaml.safe_load(text) == {"ranges": survey["ranges"]}
    assert load_run_config(_config(tmp, "merged", yaml.safe_load(text)["ranges"])
                           ).ranges.pair_offsets_m == offsets
    # the survey (offsets and their sigma) declared on another recording of the modules
    surveyed = _run(tmp, "surveyed", r["team"], survey["ranges"])
    assert surveyed < 1.15 * r["clean"] + 0.003, (r["clean"], r["biased"], surveyed)


def test_pair_keys_and_declared_offsets() -> None:
    from covis.localization.bias import RangeBiases
    from covis.localization.config import BiasConfig
    from covis.localization.range_survey import RangeSurvey, parse_pair_key

    # ids may hold '-': the key must split into two known ids in exactly one way
    assert parse_pair_key("m-1-2", ["m-1", "2", "m"]) == ("2", "m-1")
    with pytest.raises(ValueError, match="more than one way"):
        parse_pair_key("a-b-c", ["a", "b", "c", "a-b", "b-c"])
    s = RangeSurvey({"a": 0.1, "b": 0.2}, {("a", "c"): 0.05}, node_sigma_m=0.02,
                    pair_sigma_m=0.01)
    assert s.offset_m("c", "a") == pytest.approx(0.15)
    assert s.offset_m("a", "b") == pytest.approx(0.3)
    assert s.pair_variance("c", "a") == pytest.approx(0.02**2 + 0.01**2)
    assert s.pair_variance("b", "c") == pytest.approx(0.02**2)
    # Algorithm 1's fixed biases take the same declarations (either key order)
    rb = RangeBiases(BiasConfig(mode="none", per_node_m={"a": 0.1},
                                per_pair_m={"c-b": 0.3}), ["a", "b", "c"])
    assert rb.correct(5.0, 1, 2) == pytest.approx(4.7)
    assert rb.correct(5.0, 0, 2) == pytest.approx(4.9)
