"""Bad input a new user met, every command: one ``covis: error:`` line, exit 2, no output.

One table holds every case; each row runs the console entry point (``covis.cli.main``'s
``run``, so typer's own usage errors go through the same path as the commands' errors)
and only error paths, so the whole table takes a few seconds.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from _range_bag import PATTERN, write_range_bag
from covis.cli import app
from covis.cli._errors import run


def _localize_config(tmp: Path, **over: object) -> Path:
    cfg: dict[str, object] = {"ranges": {"topic_pattern": PATTERN},
                              "nodes": {"1": {}, "2": {}, "3": {}, "4": {}},
                              "origin": "1", "axis": "2",
                              "localizer": {"bias": {"mode": "none"}}}
    cfg.update(over)
    path = tmp / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _bag(tmp: Path, header_stamp_ns: Callable[[int, str, str], int] = lambda t, a, b: t) -> Path:
    """Four nodes on a square, 2 s of ranges at 10 Hz; header stamps from ``header_stamp_ns``."""
    xy = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (4.0, 3.0), "4": (0.0, 3.0)}
    return write_range_bag(tmp / "bag", xy, epochs=20, header_stamp_ns=header_stamp_ns)


def _scenario(tmp: Path, **over: object) -> Path:
    data = yaml.safe_load((Path(__file__).parents[1] / "examples" / "plan" / "two_mavs.yaml")
                          .read_text())
    data.update(over)
    path = tmp / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _demo_config(tmp: Path, mav0: dict[str, float] | None = None,
                 ugv0: dict[str, float] | None = None,
                 mission: dict[str, object] | None = None) -> Path:
    """A default ``covis demo`` config.resolved.yaml with mav0/ugv0 moved, mission edited."""
    from covis.sim.demo_config import demo_config
    from covis.sim.scenario import default_scenario

    data = demo_config(default_scenario(0), seed=0).resolved()
    data["scenario"]["mavs"][0].update(mav0 or {})
    data["scenario"]["ugvs"][0].update(ugv0 or {})
    data["mission"].update(mission or {})
    data.pop("team")
    path = tmp / "config.resolved.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _binary(tmp: Path) -> Path:
    path = tmp / "config.bin"
    path.write_bytes(bytes(range(256)) * 4)
    return path


def _write_yaml(tmp: Path, data: object) -> Path:
    path = tmp / "written.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _a_file(tmp: Path) -> Path:
    path = tmp / "a_file"
    path.write_text("I am a file, not a folder\n")
    return path


def _disks(tmp: Path, text: str) -> Path:
    path = tmp / "disks.txt"
    path.write_text(text)
    return path


def _framework(tmp: Path, scale: float) -> Path:
    import json

    path = tmp / "fw.json"
    path.write_text(json.dumps({"dim": 2, "positions": {"a": [0, 0], "b": [scale, 0],
                                                        "c": [0, scale]},
                                "edges": [["a", "b"], ["b", "c"], ["a", "c"]],
                                "sigma_m": 0.1}))
    return path


def _text(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def _mcap_magic(tmp: Path) -> Path:
    """A file that starts as an MCAP does (the checks before the output's)."""
    path = tmp / "r.mcap"
    path.write_bytes(b"\x89MCAP0\r\n")
    return path


def _write_json(tmp: Path, doc: object) -> Path:
    path = tmp / "fw.json"
    path.write_text(json.dumps(doc))
    return path


def _a_folder(tmp: Path) -> Path:
    path = tmp / "a_folder"
    path.mkdir(exist_ok=True)
    return path


def _empty(tmp: Path) -> Path:
    path = tmp / "empty.yaml"
    path.write_text("")
    return path


HW_CONFIG = Path(__file__).parents[1] / "configs" / "hardware" / "team-2ugv-3mav.yaml"


@dataclass(frozen=True)
class Case:
    name: str
    args: Callable[[Path], list[str]]
    needle: str
    partial_ok: bool = False    # streamed outputs written before the problem stay valid


OUT = "out"

CASES = [
    # covis localize
    Case("localize --out is a file",
         lambda t: [str(_bag(t)), "-c", str(_localize_config(t)), "-o", str(_a_file(t))],
         "exists and is not a folder"),
    Case("localize --out under a file",
         lambda t: [str(_bag(t)), "-c", str(_localize_config(t)), "-o",
                    str(_a_file(t) / "sub")], "which is a file, not a folder"),
    Case("localize --config binary",
         lambda t: [str(_bag(t)), "-c", str(_binary(t)), "-o", str(t / OUT)],
         "not a text file"),
    Case("localize --config typo in a nested key",
         lambda t: [str(_bag(t)), "-c",
                    str(_localize_config(t, localizer={"smoothing": {"range_sigma": 0.05}})),
                    "-o", str(t / OUT)],
         "cfg.yaml: localizer.smoothing.range_sigma: unknown key (did you mean 'range_sigma_m'?)"),
    Case("localize --config typo in bias",
         lambda t: [str(_bag(t)), "-c", str(_localize_config(t, localizer={"bias": {"mod": "none"}})),
                    "-o", str(t / OUT)], "localizer.bias.mod: unknown key"),
    *[Case(f"localize --max-duration-s {v}",
           lambda t, v=v: [str(_bag(t)), "-c", str(_localize_config(t)), "-o", str(t / OUT),
                           "--max-duration-s", v], "--max-duration-s: must be a positive number")
      for v in ("-1", "0", "nan")],
    Case("localize stamp: header with unusable header stamps",
         lambda t: [str(_bag(t, header_stamp_ns=lambda ns, a, b: ns - 86_400 * 10**9)), "-c",
                    str(_localize_config(t, ranges={"topic_pattern": PATTERN,
                                                    "stamp": "header"})),
                    "-o", str(t / OUT)],
         "ranges.stamp: header: the header stamps are unusable", partial_ok=True),
    # declared range-offset surveys: every id and pair key names a configured node
    *[Case(f"localize survey {name}",
           lambda t, rng=rng: [str(_bag(t)), "-c", str(_localize_config(
               t, ranges={"topic_pattern": PATTERN, **rng})), "-o", str(t / OUT)], needle)
      for name, rng, needle in (
          ("unknown node", {"node_offsets_m": {"9": 0.1}},
           "cfg.yaml: ranges.node_offsets_m: node '9' is not in nodes (value 0.1)"),
          ("pair of an unknown node", {"pair_offsets_m": {"1-9": 0.2}},
           "cfg.yaml: ranges.pair_offsets_m: pair '1-9': names a node that is not in nodes "
           "(value 0.2)"),
          ("pair key without '-'", {"pair_offsets_m": {"1_2": 0.2}},
           "ranges.pair_offsets_m: pair '1_2': a pair key is 'a-b'"),
          ("pair of a node with itself", {"pair_offsets_m": {"3-3": 0.2}},
           "ranges.pair_offsets_m: pair '3-3': a pair of a node with itself"),
          ("pair given twice", {"pair_offsets_m": {"1-2": 0.2, "2-1": 0.3}},
           "ranges.pair_offsets_m: pair '2-1' is the same pair as '1-2'"),
          ("non-finite offset", {"pair_offsets_m": {"1-2": float("nan")}},
           "ranges.pair_offsets_m.1-2: Input should be a finite number"),
          ("negative sigma", {"node_offsets_sigma_m": -0.01},
           "ranges.node_offsets_sigma_m: Input should be greater than or equal to 0"),
      )],
    # config fields checked against the bag: the config file and field named, the bag as
    # what it was checked against
    *[Case(f"localize {name} not in the bag",
           lambda t, over=over: [str(_bag(t)), "-c", str(_localize_config(t, **over)),
                                 "-o", str(t / OUT)], needle)
      for name, over, needle in (
          ("truth topic", {"nodes": {"1": {"truth": "/nope"}, "2": {}, "3": {}, "4": {}}},
           "cfg.yaml: nodes.1.truth: '/nope': not a topic of the bag "),
          ("vio topic", {"nodes": {"1": {}, "2": {"vio": "/r2/odom"}, "3": {}, "4": {}}},
           "cfg.yaml: nodes.2.vio: '/r2/odom': not a topic of the bag "),
          ("epoch topic", {"epoch_topic": "/covis/epoch"},
           "cfg.yaml: epoch_topic: '/covis/epoch': not a topic of the bag "),
          ("origin node", {"nodes": {"1": {}, "2": {}, "3": {}, "4": {}, "9": {}},
                           "origin": "9"},
           "cfg.yaml: origin: '9': the node never appears in a range topic of the bag "),
          ("range topic pattern", {"ranges": {"topic_pattern": "/dwm/{a}/{b}/range"}},
           "cfg.yaml: ranges.topic_pattern: '/dwm/{a}/{b}/range': matches no "
           "sensor_msgs/msg/Range topic of the bag "),
      )],
    Case("localize --config key given twice",
         lambda t: [str(_bag(t)), "-c", str(_text(t, "cfg.yaml", (
             "nodes: {'1': {}, '2': {}, '3': {}, '4': {}}\norigin: '1'\norigin: '3'\n"
             "axis: '2'\n"))), "-o", str(t / OUT)],
         "cfg.yaml: duplicate key 'origin' (line 3; first given on line 2)"),
    Case("localize --config antenna_m too short",
         lambda t: [str(_bag(t)), "-c", str(_localize_config(
             t, nodes={"1": {"antenna_m": [0.1, 0.2]}, "2": {}, "3": {}, "4": {}})),
                    "-o", str(t / OUT)],
         "cfg.yaml: nodes.1.antenna_m: too few values: item 3 is missing (value [0.1, 0.2])"),
    Case("localize --survey-per bad",
         lambda t: [str(_bag(t)), "-c", str(_localize_config(t)), "-o", str(t / OUT),
                    "--survey-offsets", str(t / "s.yaml"), "--survey-per", "edge"],
         "--survey-per: expected 'pair' or 'node', got 'edge'"),
    Case("localize --survey-offsets is a folder",
         lambda t: [str(_bag(t)), "-c", str(_localize_config(t)), "-o", str(t / OUT),
                    "--survey-offsets", str(_a_folder(t))], "a_folder: is a folder"),
    Case("localize --survey-offsets without truth",
         lambda t: [str(_bag(t)), "-c", str(_localize_config(t)), "-o", str(t / OUT),
                    "--survey-offsets", str(t / "s.yaml")],
         "no range could be compared with the truth"),
    # covis plan
    Case("plan --out under a file",
         lambda t: [str(_scenario(t)), "--out", str(_a_file(t) / "sub")],
         "which is a file, not a folder"),
    Case("plan --seed -1", lambda t: [str(_scenario(t)), "--out", str(t / OUT), "--seed", "-1"],
         "--seed: must be a non-negative integer, got -1"),
    Case("plan scenario typo",
         lambda t: [str(_scenario(t, limits={"max_speed_m_s": 1.0, "max_accel_m_s2": 0.5,
                                             "turning_radius_m": 0.5, "min_altitude_m": 0.5,
                                             "max_altitude_m": 4.0, "max_sped": 2})),
                    "--out", str(t / OUT)],
         "limits.max_sped: unknown key"),
    Case("plan scenario binary", lambda t: [str(_binary(t)), "--out", str(t / OUT)],
         "not a text file"),
    Case("plan scenario a folder", lambda t: [str(_a_folder(t)), "--out", str(t / OUT)],
         "a_folder: is a folder, not a planning scenario (YAML) file"),
    Case("plan scenario missing", lambda t: [str(t / "nope.yaml"), "--out", str(t / OUT)],
         "nope.yaml: file not found"),
    # covis dtspn
    Case("dtspn instance a folder", lambda t: [str(_a_folder(t)), "--rho", "1"],
         "a_folder: is a folder, not a DTSPN instance (text) file"),
    Case("dtspn instance binary", lambda t: [str(_binary(t)), "--rho", "1"], "not a text file"),
    Case("dtspn --seed -1",
         lambda t: [str(_disks(t, "0 0 1\n5 0 1\n0 5 1\n")), "--rho", "1", "--seed", "-1"],
         "--seed"),
    Case("dtspn 1e300 coordinate",
         lambda t: [str(_disks(t, "0 0 1\n1e300 0 1\n0 5 1\n")), "--rho", "1"],
         "region 1: value 1e+300 is not finite or beyond"),
    Case("dtspn --rho abc (typer)",
         lambda t: [str(_disks(t, "0 0 1\n5 0 1\n")), "--rho", "abc"],
         "Invalid value for '--rho'"),
    # covis demo
    Case("demo --config binary", lambda t: ["--config", str(_binary(t)), "--out", str(t / OUT)],
         "not a text file"),
    Case("demo --config typo",
         lambda t: ["--config", str(_write_yaml(t, {"seed": 0, "scenario": {"ugvs": []},
                                                    "mision": {}})), "--out", str(t / OUT)],
         "mision: unknown key (did you mean 'mission'?)"),
    # a start layout the mission cannot recover from: refused before the run
    Case("demo --config MAV inside a box",
         lambda t: ["--config", str(_demo_config(t, mav0={"x": 5.5, "y": 0.0})),
                    "--out", str(t / OUT)],
         "config.resolved.yaml: scenario.mavs[0]: MAV 'mav0' starts inside (or within 0.25 m "
         "of) obstacles[0]"),
    Case("demo --config MAVs inside each other",
         lambda t: ["--config", str(_demo_config(t, mav0={"x": 3.5, "y": -1.0})),
                    "--out", str(t / OUT)],
         "scenario.mavs[1]: 'mav0' and 'mav1' start 0.20 m apart, inside each other"),
    Case("demo --config UGV outside the room",
         lambda t: ["--config", str(_demo_config(t, ugv0={"x": -9.0})), "--out", str(t / OUT)],
         "scenario.ugvs[0]: 'ugv0' at (-9, 0) starts outside the room"),
    Case("demo --config mission.mode localize",
         lambda t: ["--config", str(_demo_config(t, mission={"mode": "localize"})),
                    "--out", str(t / OUT)],
         "config.resolved.yaml: mission.mode: the demo runs the whole mission, 'full' only "
         "(got 'localize'; covis localize runs Algorithm 1 alone)"),
    Case("demo --scenario unknown", lambda t: ["--scenario", "nope", "--out", str(t / OUT)],
         "covis: error: --scenario: unknown scenario 'nope'; choose one of"),
    Case("demo --seed -1", lambda t: ["--seed", "-1", "--out", str(t / OUT)],
         "seed must be a non-negative integer"),
    # covis schedule
    Case("schedule --seed -3",
         lambda t: [str(_framework(t, 3.0)), "--budget", "100", "--rate", "5", "--seed", "-3"],
         "--seed"),
    # the framework cannot be scheduled as asked: the file is named
    *[Case(f"schedule {name}",
           lambda t, args=args: [str(_framework(t, 3.0)), *args], needle)
      for name, args, needle in (
          ("budget too small", ["--budget", "1", "--rate", "5"],
           "fw.json: 0 exchanges per cycle (budget 1/s at 5 Hz) cannot make 3 nodes rigid"),
          ("auto rate, budget too small", ["--budget", "0.1", "--rate", "auto"],
           "fw.json: a budget of 0.1 ranges/s cannot hold one rigid"),
          ("cycle too large", ["--budget", "1e300", "--rate", "1e-300"],
           "--budget: 1e+300 exchanges per second at 1e-300 Hz is inf per cycle, more than "
           "the 10000 a cycle may hold"),
      )],
    Case("schedule framework of 2 nodes",
         lambda t: [str(_write_json(t, {"dim": 2, "positions": {"a": [0, 0], "b": [3, 0]},
                                        "edges": [["a", "b"]], "sigma_m": 0.1})),
                    "--budget", "100", "--rate", "5"],
         "fw.json: a rigid ranging graph in dim 2 needs at least 3 nodes, got 2"),
    Case("schedule candidate pairs not rigid",
         lambda t: [str(_write_json(t, {"dim": 2, "positions": {"a": [0, 0], "b": [3, 0],
                                                                "c": [0, 3]},
                                        "edges": [["a", "b"], ["a", "c"]], "sigma_m": 0.1})),
                    "--budget", "100", "--rate", "5"],
         "fw.json: the candidate pairs are not rigid"),
    # covis rigidity
    Case("rigidity 1e160 coordinates", lambda t: [str(_framework(t, 1e160))],
         "positions.b: coordinate 1e+160 is beyond"),
    Case("rigidity framework a folder", lambda t: [str(_a_folder(t))],
         "a_folder: is a folder, not a framework (JSON) file"),
    # --config a folder, an empty file, a YAML list
    *[Case(f"{cmd} --config {kind}",
           lambda t, cmd=cmd, make=make: (
               [str(_bag(t)), "-c", str(make(t)), "-o", str(t / OUT)] if cmd == "localize"
               else ["--config", str(make(t)), "--out", str(t / OUT)]), needle)
      for cmd in ("localize", "demo")
      for kind, make, needle in (
          ("a folder", _a_folder, "a_folder: is a folder, not a file"),
          ("an empty file", _empty, "expected a mapping at the top level"),
          ("a YAML list", lambda t: _write_yaml(t, ["a", "b"]),
           "expected a mapping at the top level"))],
    Case("demo --out under a file", lambda t: ["--out", str(_a_file(t) / "sub"), "--quick"],
         "sub: is under"),
    # a key given twice in a YAML file: the later one must not silently win
    Case("plan scenario key given twice",
         lambda t: [str(_text(t, "scenario.yaml", (
             Path(__file__).parents[1] / "examples" / "plan" / "two_mavs.yaml").read_text()
             + "fov_h_rad: 1.0\n")), "--out", str(t / OUT)],
         "scenario.yaml: duplicate key 'fov_h_rad' (line "),
    Case("demo --config key given twice (nested)",
         lambda t: ["--config", str(_text(t, "config.resolved.yaml",
                                          "seed: 0\nmission:\n  mode: full\n  mode: localize\n")),
                    "--out", str(t / OUT)],
         "config.resolved.yaml: duplicate key 'mode' (line 4; first given on line 3)"),
    # an output that cannot be created (root may write by the permission bits, not in /proc)
    *[Case(f"{name} {opt} /proc/x", args, f"covis: error: {opt} /proc/x")
      for name, opt, args in (
          ("localize", "--out",
           lambda t: [str(_bag(t)), "-c", str(_localize_config(t)), "-o", "/proc/x"]),
          ("demo", "--out", lambda t: ["--out", "/proc/x", "--quick"]),
          ("plan", "--out", lambda t: [str(_scenario(t)), "--out", "/proc/x"]),
          ("team report", "--out",
           lambda t: ["report", str(_mcap_magic(t)), "--out", "/proc/x"]),
          ("team up", "--record", lambda t: ["up", "--record", "/proc/x/r.mcap"]),
          ("driver mission", "--out",
           lambda t: ["mission", str(_bag(t)), "-c", str(HW_CONFIG), "--localize-config",
                      str(_localize_config(t)), "--origin", "1", "--axis", "2", "-o",
                      "/proc/x"]),
          ("driver merge", "--out", lambda t: ["merge", str(_bag(t)), "-o", "/proc/x/m.mcap"]),
          ("driver px4", "--record", lambda t: ["px4", "--record", "/proc/x/p.mcap"]),
      )],
    Case("demo --config missing", lambda t: ["--config", "nope.yaml", "--out", str(t / OUT)],
         "covis: error: --config nope.yaml: file not found"),
    Case("team up --trace-dir a file", lambda t: ["up", "--trace-dir", str(_a_file(t))],
         "a_file: exists and is not a folder"),
    Case("team up --scenario unknown", lambda t: ["up", "--scenario", "nope"],
         "covis: error: --scenario: unknown scenario 'nope'; choose one of"),
    Case("team report --scenario unknown",
         lambda t: ["report", str(_mcap_magic(t)), "--scenario", "nope"],
         "covis: error: --scenario: unknown scenario 'nope'; choose one of"),
    Case("node --sim unknown", lambda t: ["--role", "team", "--sim", "nope"],
         "covis: error: --sim: unknown scenario 'nope'; choose one of"),
    Case("node --trace /proc/x", lambda t: ["--role", "team", "--trace", "/proc/x/t.jsonl"],
         "covis: error: --trace /proc/x/t.jsonl: cannot be created"),
    Case("driver topics --origin not a robot",
         lambda t: ["topics", "-c", str(HW_CONFIG), "--localize-config", str(t / "l.yaml"),
                    "--origin", "nope", "--axis", "ugv2"],
         "covis: error: --origin: no robot 'nope' in "),
    Case("rigidity empty file", lambda t: [str(_text(t, "fw.json", "\n"))],
         "fw.json: the file is empty: expected a JSON object"),
    Case("record /proc/x",
         lambda t: ["/proc/x/r.mcap", "--robots", "ugv0:ugv"],
         "covis: error: /proc/x/r.mcap: cannot be created"),
    # covis driver
    *[Case(f"driver {sub} --duration-s {v}",
           lambda t, sub=sub, v=v, args=args, rec=rec: [sub, *args, "--duration-s", v, *rec(t)],
           "--duration-s: must be a positive number of seconds")
      for sub, args, rec in (
          ("uwb", ["--port", "/dev/covis-no-such-port", "--protocol", "dwm1001-tlv", "--id", "1"],
           lambda t: ["--record", str(t / OUT / "u.mcap")]),
          ("px4", [], lambda t: ["--record", str(t / OUT / "p.mcap")]),
          ("relay", ["-c", str(HW_CONFIG), "--robot", "ugv1"], lambda t: []))
      for v in ("-1", "0", "nan")],
    Case("driver uwb --record under a file",
         lambda t: ["uwb", "--port", "/dev/covis-no-such-port", "--protocol", "dwm1001-tlv",
                    "--id", "1", "--record", str(_a_file(t) / "u.mcap")],
         "u.mcap: is under"),
    Case("driver px4 --record a folder",
         lambda t: ["px4", "--record", str(_a_folder(t))], "a_folder: is a folder"),
    Case("driver topics --config a folder",
         lambda t: ["topics", "-c", str(_a_folder(t))], "is a folder, not a config file"),
    Case("driver topics --localize-config under a file",
         lambda t: ["topics", "-c", str(HW_CONFIG), "--localize-config",
                    str(_a_file(t) / "l.yaml"), "--origin", "ugv1", "--axis", "ugv2"],
         "l.yaml: is under"),
    Case("driver merge a folder", lambda t: ["merge", str(_a_folder(t)), "-o", str(t / "m.mcap")],
         "is a folder, not an MCAP file"),
    Case("driver merge --out under a file",
         lambda t: ["merge", str(_bag(t)), "-o", str(_a_file(t) / "m.mcap")], "m.mcap: is under"),
    Case("driver mission --out a file",
         lambda t: ["mission", str(_bag(t)), "-c", str(HW_CONFIG), "--localize-config",
                    str(_localize_config(t)), "--origin", "1", "--axis", "2", "-o",
                    str(_a_file(t))], "a_file: exists and is not a folder"),
    Case("driver mission --seed -1",
         lambda t: ["mission", str(_bag(t)), "-c", str(HW_CONFIG), "--localize-config",
                    str(_localize_config(t)), "--origin", "1", "--axis", "2", "-o",
                    str(t / OUT), "--seed", "-1"], "Invalid value for '--seed'"),
    Case("driver mission --max-duration-s nan",
         lambda t: ["mission", str(_bag(t)), "-c", str(HW_CONFIG), "--localize-config",
                    str(_localize_config(t)), "--origin", "1", "--axis", "2", "-o",
                    str(t / OUT), "--max-duration-s", "nan"],
         "--max-duration-s: must be a positive number"),
    Case("driver mission --origin not a node",
         lambda t: ["mission", str(_bag(t)), "-c", str(HW_CONFIG), "--localize-config",
                    str(_localize_config(t)), "--origin", "ugv1", "--axis", "2", "-o",
                    str(t / OUT)], "--origin: 'ugv1' is not a node of"),
]


def _invoke(command: str, args: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_info:
        run(app, [command, *args] if command else args)
    code = exit_info.value.code
    return int(code) if isinstance(code, int) else 1


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_one_line_exit_2(case: Case, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    command = case.name.split()[0]
    args = case.args(tmp_path)
    capsys.readouterr()
    code = _invoke(command, args)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, captured
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("covis: error: "), lines[0]
    assert captured.err.startswith("covis: error: "), repr(captured.err)  # no blank line first
    assert case.needle in lines[0], lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert captured.out == ""
    out = tmp_path / OUT
    if case.partial_ok:
        # the streamed files end on a complete row; the summary names what was written
        assert "outputs up to" in lines[0]
        rows = (out / "positions.csv").read_text().splitlines()
        assert rows[0] == "t,node,x,y,sigma_x_m,sigma_y_m,frame"
        assert all(len(r.split(",")) == 7 for r in rows)
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["complete"] is False
        assert metrics["error"] in lines[0]
    else:
        assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())


@pytest.mark.parametrize("argv", [["nope"], ["localize", "--no-such-option"], ["dtspn"]])
def test_typer_usage_errors_are_one_line(argv: list[str],
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert _invoke("", argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("covis: error: "), captured.err


def test_help_still_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert _invoke("", ["--help"]) == 0
    assert "localize" in capsys.readouterr().out


def test_a_complete_localize_run_says_so(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / OUT
    (out / "trajectories").mkdir(parents=True)
    (out / "trajectories" / "9.tum").write_text("0 0 0 0 0 0 0 1\n")   # an earlier run's
    assert _invoke("localize", [str(_bag(tmp_path)), "-c", str(_localize_config(tmp_path)),
                                "-o", str(out), "-q"]) == 0, capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["error"] is None
    # every output is this run's: the stale trajectory of a node it has not is gone
    assert sorted(p.name for p in (out / "trajectories").glob("*.tum")) == [
        "1.tum", "2.tum", "3.tum", "4.tum"]


def test_version_is_the_package_version(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    assert _invoke("", ["--version"]) == 0
    assert capsys.readouterr().out == f"covis {version('covis')}\n"


def test_help_lists_whole_descriptions_without_rst(capsys: pytest.CaptureFixture[str]) -> None:
    assert _invoke("", ["--help"]) == 0
    text = capsys.readouterr().out
    commands = text.split("Commands:")[1]
    assert "``" not in commands and "..." not in commands, text
    assert "Run the whole mission (localize, orient, scan, plan, fly, merge) and write a " \
           "report." in " ".join(text.split())
    assert _invoke("demo", ["--help"]) == 0
    assert "--seed N " in capsys.readouterr().out
