"""``covis demo --config`` on a file that is not a mapping: one line, the wording of the
other config readers (covis.io.config_file)."""

from __future__ import annotations

from pathlib import Path

import pytest

from covis.errors import InputError
from covis.sim.demo_config import load_demo_config


@pytest.mark.parametrize(("text", "message"), [
    ("", "the file is empty: expected a mapping at the top level"),
    ("# only a comment\n", "the file is empty: expected a mapping at the top level"),
    ("- seed: 1\n", "expected a mapping at the top level, got a list"),
    ("7\n", "expected a mapping at the top level, got a number"),
])
def test_a_config_that_is_not_a_mapping_is_one_line(tmp_path: Path, text: str,
                                                    message: str) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_demo_config(path)
    assert message in str(info.value) and str(path) in str(info.value)
    assert "\n" not in str(info.value)
