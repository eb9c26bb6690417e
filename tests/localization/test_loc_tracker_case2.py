"""TIERS case 2: which UWB node is which body (docs/tiers-uwb-case2.md), and the configs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from covis.evaluation import derive_node_mapping

ROOT = Path(__file__).resolve().parents[2]
RECORDINGS = {"outside": "outside-line_2", "inside": "inside-over_parallel_2"}


@pytest.fixture
def case2(shared_data: Path) -> Path:
    """The TIERS case-2 recordings (skipped without the shared data; failed under CI)."""
    return shared_data / "tiers-uwb-case2"


def _load(data: Path, folder: str) -> tuple[dict[tuple[str, str], tuple[np.ndarray, np.ndarray]],
                                 dict[str, tuple[np.ndarray, np.ndarray]]]:
    from covis.io.bag import iter_messages

    ranges: dict[tuple[str, str], list[tuple[float, float]]] = {}
    truth: dict[str, list[tuple[float, float, float, float]]] = {}
    for m in iter_messages(data / folder):
        msg = m.msg
        g = re.match(r"/uwb/tof/n_(\w+)/n_(\w+)/distance$", m.topic)
        if g and msg is not None:
            key = (min(g[1], g[2]), max(g[1], g[2]))
            ranges.setdefault(key, []).append((m.t_ns * 1e-9, float(msg.range)))  # type: ignore[attr-defined]
        elif (m.topic.startswith("/platform") or m.topic.startswith("/vrpn")) and msg is not None:
            p = msg.pose.position  # type: ignore[attr-defined]
            truth.setdefault(m.topic, []).append((m.t_ns * 1e-9, p.x, p.y, p.z))
    rr = {k: (np.array(v)[:, 0], np.array(v)[:, 1]) for k, v in ranges.items()}
    tr = {k: (np.array(v)[:, 0], np.array(v)[:, 1:]) for k, v in truth.items()}
    return rr, tr


@pytest.mark.parametrize("layout", ["outside", "inside"])
def test_node_mapping_matches_config(layout: str, case2: Path) -> None:
    """The exhaustive ranges-vs-mocap assignment (common offset) equals the config's."""
    ranges, truth = _load(case2, RECORDINGS[layout])
    mp = derive_node_mapping(ranges, truth)
    cfg = yaml.safe_load((ROOT / "configs" / f"tiers-uwb-case2-{layout}.yaml").read_text())
    # the modules: the config's truth topics
    for node in ("5", "6"):
        assert mp.assignment[node] == cfg["nodes"][node]["truth"]
    # the platforms: the config's surveyed positions are those platforms' mocap positions
    for node in ("1", "2", "3", "4"):
        body = mp.assignment[node]
        assert body is not None and body.startswith("/platform_0")
        xyz = truth[body][1][:90].mean(axis=0)
        assert np.allclose(cfg["nodes"][node]["position"], xyz, atol=0.006)
    assert mp.margin > 1.0
    assert 0.3 < mp.offset_m < 0.5     # raw ranges read a few tens of cm long


@pytest.mark.parametrize("layout", ["outside", "inside"])
def test_covis_localize_case2_anchored(layout: str, tmp_path: Path, case2: Path) -> None:
    """The layout's config through `covis localize` (first 15 s): the platforms are the
    anchors, so the tags come out in the motion-capture frame and are scored unaligned."""
    import json

    from typer.testing import CliRunner

    from covis.cli import app

    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["localize", str(case2 / RECORDINGS[layout]), "--config",
                                   str(ROOT / "configs" / f"tiers-uwb-case2-{layout}.yaml"),
                                   "--out", str(out), "--quiet", "--max-duration-s", "15"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["localized_fraction"] >= 0.9
    # whole recordings, measured: 0.19 m outside (docs/tiers-uwb-case2.md); the tags are
    # 1 m below/above coplanar anchors inside, where the along-track CRLB is 0.16-0.25 m
    assert m["rmse_unaligned_m"] < (0.3 if layout == "outside" else 0.4)
    assert set(m["anchor_residual_sigma"]) == {"1", "2", "3", "4"}
    assert m["pair_error_cm"]["pairs"] > 100       # the two tags' distance, every epoch
    rows = (out / "positions.csv").read_text().splitlines()
    assert rows[0] == "t,node,x,y,sigma_x_m,sigma_y_m,frame"
    assert {r.split(",")[1] for r in rows[1:]} == {"1", "2", "3", "4", "5", "6"}
    assert (out / "trajectories" / "5_true.tum").is_file()
    # the anchored breakdown, recomputed from the written files: positions.csv against the
    # truth TUMs interpolated at each row (epochs in a WAIT state are not scored)
    assert m["anchored"] is True and m["nlos_rejected"] >= 0
    import numpy as np

    wait = {r.split(",")[0] for r in (out / "rigidity.csv").read_text().splitlines()[1:]
            if r.split(",")[-1].startswith("WAIT")}
    for n in ("5", "6"):
        tum = np.loadtxt(out / "trajectories" / f"{n}_true.tum")
        fields = [r.split(",") for r in rows[1:]]
        est = np.array([[float(f[0]), float(f[2]), float(f[3])] for f in fields
                        if f[1] == n and f[0] not in wait])     # t, x, y
        tx = np.interp(est[:, 0], tum[:, 0], tum[:, 1])
        ty = np.interp(est[:, 0], tum[:, 0], tum[:, 2])
        rmse = float(np.sqrt(np.mean((est[:, 1] - tx) ** 2 + (est[:, 2] - ty) ** 2)))
        assert m["unaligned"]["per_node_rmse_m"][n] == pytest.approx(rmse, rel=0.02, abs=0.002)
