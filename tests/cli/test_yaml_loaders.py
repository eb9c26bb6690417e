"""Every YAML covis reads goes through one loader (``covis.io.config_file``): a key given
twice in one mapping is an error naming the file, the key and its lines (PyYAML alone keeps
the later value silently), at any depth; the same key in two different mappings is not."""

from __future__ import annotations

from pathlib import Path

import pytest

from covis.errors import InputError
from covis.io.config_file import read_yaml_mapping, yaml_mapping
from covis.sim.demo_config import load_demo_config
from covis.sim.scenario import load_scenario

NESTED = "base: default\nuwb:\n  sigma_m: 0.1\nvio:\n  sigma_m: 0.2\nuwb:\n  sigma_m: 0.3\n"
# lines:  1              2     3              4     5              6     7


def _write(tmp: Path, text: str) -> Path:
    path = tmp / "s.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("load", [read_yaml_mapping, load_scenario, load_demo_config],
                         ids=["read_yaml_mapping", "load_scenario", "load_demo_config"])
def test_a_key_given_twice_is_an_error_with_its_lines(load: object, tmp_path: Path) -> None:
    path = _write(tmp_path, NESTED)
    with pytest.raises(InputError) as err:
        load(path)   # type: ignore[operator]
    assert str(err.value) == f"{path}: duplicate key 'uwb' (line 6; first given on line 2)"


def test_a_nested_key_given_twice_names_its_line() -> None:
    with pytest.raises(InputError, match=r"^f\.yaml: duplicate key 'sigma_m' \(line 4; "
                                         r"first given on line 3\)$"):
        yaml_mapping("base: default\nuwb:\n  sigma_m: 0.1\n  sigma_m: 0.3\n", source="f.yaml")


def test_the_same_key_in_two_mappings_is_no_duplicate(tmp_path: Path) -> None:
    text = "base: default\nuwb:\n  sigma_m: 0.1\nvio:\n  sigma_m: 0.2\n"
    assert yaml_mapping(text, source="f.yaml") == {"base": "default", "uwb": {"sigma_m": 0.1},
                                                   "vio": {"sigma_m": 0.2}}
    scn = load_scenario(_write(tmp_path, "base: default\nuwb:\n  sigma_m: 0.25\n"))
    assert scn.uwb.sigma_m == 0.25


@pytest.mark.parametrize(("text", "needle"), [
    ("", "the file is empty: expected a mapping at the top level"),
    ("- a\n- b\n", "expected a mapping at the top level, got a list"),
    ("base: [1\n", "invalid YAML (line 2)"),
    ("base: nope\n", "base: unknown scenario 'nope'; choose one of"),
    ("base: default\nseed: abc\n", "seed: must be a non-negative integer (value 'abc')"),
    ("base: default\nuwb: {sigma: 0.1}\n", "uwb.sigma: unknown key"),
])
def test_load_scenario_bad_input_names_the_file(text: str, needle: str, tmp_path: Path) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"{path}: ") and needle in str(err.value), str(err.value)
