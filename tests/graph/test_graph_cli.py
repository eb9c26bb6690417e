"""`covis rigidity FILE.json`: happy paths and every bad-input case (exit 2, one line)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from covis.cli import app
from covis.graph import crlb_anchor_free

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "rigidity"
KEYS = {
    "n_nodes", "n_edges", "connected", "algebraic_connectivity", "rank", "expected_rank",
    "infinitesimally_rigid", "rigidity_eigenvalue", "generically_rigid", "redundantly_rigid",
    "globally_rigid", "rigid_components", "crlb_rmse_m",
}

K4 = {
    "dim": 2,
    "positions": {"a": [0.0, 0.0], "b": [3.0, 0.2], "c": [2.5, 4.0], "d": [-0.5, 2.5]},
    "edges": [["a", "b"], ["a", "c"], ["a", "d"], ["b", "c"], ["b", "d"], ["c", "d"]],
}


def run(tmp_path: Path, doc: object | str | bytes, name: str = "in.json") -> tuple[int, str, str]:
    path = tmp_path / name
    if isinstance(doc, bytes):
        path.write_bytes(doc)
    else:
        path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    res = CliRunner().invoke(app, ["rigidity", str(path)])
    return res.exit_code, res.stdout, res.stderr


def test_k4_with_sigma(tmp_path: Path) -> None:
    code, out, err = run(tmp_path, {**K4, "sigma_m": 0.1})
    assert code == 0, err
    got = json.loads(out)
    assert KEYS <= set(got)
    assert got["n_nodes"] == 4 and got["n_edges"] == 6 and got["connected"] is True
    assert got["algebraic_connectivity"] == pytest.approx(4.0)  # K_n: n
    assert got["rank"] == got["expected_rank"] == 5 and got["infinitesimally_rigid"] is True
    assert got["generically_rigid"] and got["redundantly_rigid"] and got["globally_rigid"]
    assert got["rigid_components"] == [["a", "b", "c", "d"]]
    p = np.array(list(K4["positions"].values()))
    e = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
    ref = crlb_anchor_free(p, e, 0.1)
    assert list(got["crlb_rmse_m"]) == ["a", "b", "c", "d"]
    np.testing.assert_allclose(list(got["crlb_rmse_m"].values()), ref, rtol=1e-12)
    r = np.zeros((6, 8))
    for k, (i, j) in enumerate(e):
        r[k, 2 * i : 2 * i + 2] = p[i] - p[j]
        r[k, 2 * j : 2 * j + 2] = p[j] - p[i]
    assert got["rigidity_eigenvalue"] == pytest.approx(np.linalg.eigvalsh(r.T @ r)[3], rel=1e-9)


def test_no_sigma_gives_null_crlb_and_per_edge_sigmas(tmp_path: Path) -> None:
    code, out, _ = run(tmp_path, K4)
    assert code == 0 and json.loads(out)["crlb_rmse_m"] is None
    code, out, _ = run(tmp_path, {**K4, "sigmas_m": [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]})
    same = json.loads(out)["crlb_rmse_m"]
    code2, out2, _ = run(tmp_path, {**K4, "sigma_m": 0.1})
    assert code == code2 == 0 and same == json.loads(out2)["crlb_rmse_m"]


def test_coincident_nodes_without_sigma_are_fine(tmp_path: Path) -> None:
    code, out, err = run(tmp_path, {**K4, "positions": {**K4["positions"], "b": [0.0, 0.0]}})
    assert code == 0, err
    got = json.loads(out)
    # The zero-length bar a-b gives a zero row; K4 minus a-b is still infinitesimally rigid
    # at these positions (a and b are each held by two non-parallel bars to c and d).
    assert got["rank"] == got["expected_rank"] == 5 and got["infinitesimally_rigid"]
    assert got["crlb_rmse_m"] is None


def test_dim3_has_null_combinatorial_fields(tmp_path: Path) -> None:
    doc = {
        "dim": 3,
        "positions": {"a": [0, 0, 0], "b": [1, 0, 0], "c": [0, 1, 0], "d": [0, 0, 1]},
        "edges": [["a", "b"], ["a", "c"], ["a", "d"], ["b", "c"], ["b", "d"], ["c", "d"]],
        "sigma_m": 0.05,
    }
    code, out, err = run(tmp_path, doc)
    assert code == 0, err
    got = json.loads(out)
    assert got["rank"] == got["expected_rank"] == 6 and got["infinitesimally_rigid"]
    for key in ("generically_rigid", "redundantly_rigid", "globally_rigid", "rigid_components"):
        assert got[key] is None
    assert all(v > 0 for v in got["crlb_rmse_m"].values())


@pytest.mark.parametrize("example", sorted(EXAMPLES.glob("*.json")), ids=lambda p: p.name)
def test_examples_run(example: Path) -> None:
    res = CliRunner().invoke(app, ["rigidity", str(example)])
    assert res.exit_code == 0, res.stderr
    assert KEYS <= set(json.loads(res.stdout))


BAD = [
    ("unknown node", {**K4, "edges": [["a", "z"]]}, "edges[0]", "'z'"),
    ("self-loop", {**K4, "edges": [["a", "a"]]}, "edges[0]", "self-loop"),
    ("duplicate", {**K4, "edges": [["a", "b"], ["b", "a"]]}, "edges[1]", "duplicate"),
    ("nan", {**K4, "positions": {**K4["positions"], "c": [float("nan"), 1.0]}}, "positions.c", "nan"),
    ("inf", '{"dim": 2, "positions": {"a": [0, 1e999], "b": [1, 1]}, "edges": []}', "positions.a", "inf"),
    ("wrong dimension", {**K4, "positions": {**K4["positions"], "b": [1.0, 2.0, 3.0]}}, "positions.b", "2 numbers"),
    ("dim 4", {**K4, "dim": 4}, "dim", "4"),
    ("dim missing", {k: v for k, v in K4.items() if k != "dim"}, "dim", "missing"),
    ("sigmas length", {**K4, "sigmas_m": [0.1, 0.2]}, "sigmas_m", "2 entries for 6 edges"),
    ("sigma zero", {**K4, "sigma_m": 0}, "sigma_m", "> 0"),
    ("sigma negative", {**K4, "sigmas_m": [0.1, 0.1, -0.1, 0.1, 0.1, 0.1]}, "sigmas_m[2]", "-0.1"),
    ("invalid json", '{"dim": 2, "positions": ', "invalid JSON", "line 1"),
    ("not an object", "[1, 2]", "top level", "list"),
    ("string coordinate", {**K4, "positions": {"a": ["0", 1], "b": [1, 1]}}, "positions.a", "'0'"),
    ("edge not a pair", {**K4, "edges": [["a", "b", "c"]]}, "edges[0]", "pair"),
    ("duplicate node id", '{"dim": 2, "positions": {"a": [0, 0], "a": [1, 1]}, "edges": []}', "in.json", "'a' appears twice"),
    ("coincident with sigma", {**K4, "positions": {**K4["positions"], "b": [0.0, 0.0]}, "sigma_m": 0.1}, "edges[0]", "share one position"),
    ("empty positions", {"dim": 2, "positions": {}, "edges": []}, "positions", "non-empty"),
    ("unknown key", {**K4, "sigmaa": 1}, "sigmaa", "unknown key"),
    ("binary file", b"\xff\xfe\x00binary", "in.json", "not a text"),
]


@pytest.mark.parametrize(("case", "doc", "field", "value"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_one_line_exit_2(tmp_path: Path, case: str, doc: object, field: str,
                                   value: str) -> None:
    code, out, err = run(tmp_path, doc)
    assert code == 2, (case, out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert "in.json" in lines[0] and field in lines[0] and value in lines[0], lines[0]


def test_missing_file_and_directory(tmp_path: Path) -> None:
    for target in (tmp_path / "nope.json", tmp_path):
        res = CliRunner().invoke(app, ["rigidity", str(target)])
        assert res.exit_code == 2
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and str(target) in lines[0] and "Traceback" not in res.stderr


def test_console_script_subprocess(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**K4, "edges": [["a", "q"]]}))
    covis = Path(sys.executable).parent / "covis"
    proc = subprocess.run([str(covis), "rigidity", str(bad)], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "'q'" in proc.stderr and "Traceback" not in proc.stderr
    good = subprocess.run([str(covis), "rigidity", str(EXAMPLES / "team_wheel.json")],
                          capture_output=True, text=True, check=False)
    assert good.returncode == 0 and json.loads(good.stdout)["globally_rigid"] is True


def test_command_modules_name_every_registered_command() -> None:
    import typer.main

    from covis.cli import COMMAND_MODULES

    group = typer.main.get_command(app)
    assert set(group.commands) == set(COMMAND_MODULES)  # type: ignore[attr-defined]


def test_main_loads_only_the_named_command(tmp_path: Path) -> None:
    path = tmp_path / "k4.json"
    path.write_text(json.dumps({**K4, "sigma_m": 0.1}))
    probe = (
        "import sys\n"
        "from covis.cli import main\n"
        f"sys.argv = ['covis', 'rigidity', {str(path)!r}]\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as exc:\n"
        "    code = exc.code\n"
        "loaded = sorted(m for m in sys.modules if m.startswith('covis.cli.'))\n"
        "heavy = 'typer' in sys.modules or 'pydantic' in sys.modules\n"
        "print('LOADED', code, ' '.join(loaded), heavy, 'scipy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout
    doc = json.loads(out[:out.index("LOADED")])
    assert doc["n_nodes"] == 4 and doc["generically_rigid"] is True
    last = out[out.index("LOADED"):].split()
    assert last[1] == "0"
    assert set(last[2:-2]) == {"covis.cli._rigidity_core"}  # the plain form skips typer
    assert last[-2] == "False"  # neither typer nor pydantic
    assert last[-1] == "False"  # a 4-node framework needs no scipy


def test_fast_path_matches_the_typer_command(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from covis.cli._errors import MAX_COORDINATE
    from covis.cli._rigidity_core import MAX_COORDINATE as CORE_MAX
    from covis.cli._rigidity_core import run_file

    assert CORE_MAX == MAX_COORDINATE
    docs: list[object | str | bytes] = [{**K4, "sigma_m": 0.1}, K4] + [b[1] for b in BAD]
    for k, doc in enumerate(docs):
        path = tmp_path / f"case{k}.json"
        if isinstance(doc, bytes):
            path.write_bytes(doc)
        else:
            path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
        typer_res = CliRunner().invoke(app, ["rigidity", str(path)])
        code = run_file(str(path))
        out, err = capsys.readouterr()
        assert (code, out, err) == (typer_res.exit_code, typer_res.stdout, typer_res.stderr)
    for target in (tmp_path / "nope.json", tmp_path):
        typer_res = CliRunner().invoke(app, ["rigidity", str(target)])
        code = run_file(str(target))
        out, err = capsys.readouterr()
        assert code == 2 and (out, err) == (typer_res.stdout, typer_res.stderr)


def test_large_framework_needs_no_scipy_and_matches_dense(tmp_path: Path) -> None:
    # 160 nodes (beyond every dense size: the block-tridiagonal paths): no scipy import, and
    # the JSON's CRLB, rigidity eigenvalue and lambda_2 equal dense eigendecompositions
    from covis.graph import rigidity_eigenvalue
    from covis.graph.connectivity import algebraic_connectivity

    rng = np.random.default_rng(3)
    n = 160
    p = rng.uniform(0.0, 12.0, (n, 2))
    iu = np.triu_indices(n, 1)
    near = np.linalg.norm(p[iu[0]] - p[iu[1]], axis=1) < 2.5
    e = np.stack([iu[0][near], iu[1][near]], axis=1)
    path = tmp_path / "big.json"
    path.write_text(json.dumps({"dim": 2, "positions": {f"n{i}": p[i].tolist() for i in range(n)},
                                "edges": [[f"n{a}", f"n{b}"] for a, b in e.tolist()],
                                "sigma_m": 0.1}))
    probe = (
        "import sys, json\n"
        "from covis.cli._rigidity_core import load_framework, rigidity_document\n"
        f"doc = rigidity_document(load_framework(__import__('pathlib').Path({str(path)!r})))\n"
        "print(json.dumps({'doc': doc, 'scipy': 'scipy' in sys.modules}))\n"
    )
    out = json.loads(subprocess.run([sys.executable, "-c", probe], capture_output=True,
                                    text=True, check=True).stdout)
    assert not out["scipy"]
    doc = out["doc"]
    ref = crlb_anchor_free(p, e, np.full(len(e), 0.1), method="dense")
    assert np.isfinite(ref).all()
    np.testing.assert_allclose([doc["crlb_rmse_m"][f"n{i}"] for i in range(n)], ref, rtol=1e-9)
    gram = np.zeros((2 * n, 2 * n))
    lap = np.zeros((n, n))
    for a, b in e.tolist():
        u = p[a] - p[b]
        blk = np.outer(u, u)
        for i, j, sign in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            gram[2 * i:2 * i + 2, 2 * j:2 * j + 2] += sign * blk
            lap[i, j] += sign
    lam4 = np.linalg.eigvalsh(gram)[3]
    lam2 = np.linalg.eigvalsh(lap)[1]
    assert doc["rigidity_eigenvalue"] == pytest.approx(lam4, rel=1e-9)
    assert doc["algebraic_connectivity"] == pytest.approx(lam2, rel=1e-9)
    # the library's sparse paths directly (also in 3D), against the same truths
    assert rigidity_eigenvalue(p, e, method="sparse") == pytest.approx(lam4, rel=1e-9)
    assert algebraic_connectivity(n, e, method="sparse") == pytest.approx(lam2, rel=1e-9)
    q = rng.uniform(0.0, 6.0, (n, 3))
    near3 = np.linalg.norm(q[iu[0]] - q[iu[1]], axis=1) < 2.6
    e3 = np.stack([iu[0][near3], iu[1][near3]], axis=1)
    dense3 = rigidity_eigenvalue(q, e3, method="dense")
    assert dense3 > 0.0
    assert rigidity_eigenvalue(q, e3, method="sparse") == pytest.approx(dense3, rel=1e-9)


def test_lean_scipy_import_skips_unused_numpy_submodules() -> None:
    # beyond the NumPy-only sizes the CLI imports scipy without numpy.f2py / numpy.testing,
    # and numpy's public names are restored after
    probe = (
        "import sys, json\n"
        "import numpy\n"
        "before = list(numpy.__all__), sorted(dir(numpy))\n"
        "from covis.cli._rigidity_core import _import_scipy_lean\n"
        "_import_scipy_lean()\n"
        "print(json.dumps({'scipy': 'scipy.sparse.linalg' in sys.modules,\n"
        "    'f2py': 'numpy.f2py' in sys.modules, 'testing': 'numpy.testing' in sys.modules,\n"
        "    'restored': before == (list(numpy.__all__), sorted(dir(numpy)))}))\n"
    )
    out = json.loads(subprocess.run([sys.executable, "-c", probe], capture_output=True,
                                    text=True, check=True).stdout)
    assert out["scipy"] and out["restored"]
    assert not out["f2py"] and not out["testing"]
