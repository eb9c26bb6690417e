"""The public surface: top-level names (lazy), subpackage exports, the README example."""

from __future__ import annotations

import importlib
import math
import re
import subprocess
import sys
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PUBLIC = ("CollaborativeLocalizer", "LocalizerConfig", "RangeMeasurement", "LocalizationEpoch",
          "Mission", "MissionConfig", "solve_dtspn")
SUBPACKAGES = ("graph", "localization", "planning", "reconstruction", "mission", "sim", "io",
               "report", "runtime", "evaluation", "runs")


def test_top_level_names_are_the_library_objects() -> None:
    import covis
    from covis.graph import RangeMeasurement
    from covis.localization import CollaborativeLocalizer, LocalizationEpoch, LocalizerConfig
    from covis.mission import Mission, MissionConfig
    from covis.planning.dtspn import solve_dtspn

    expected = {"CollaborativeLocalizer": CollaborativeLocalizer,
                "LocalizerConfig": LocalizerConfig, "RangeMeasurement": RangeMeasurement,
                "LocalizationEpoch": LocalizationEpoch, "Mission": Mission,
                "MissionConfig": MissionConfig, "solve_dtspn": solve_dtspn}
    for name in PUBLIC:
        assert getattr(covis, name) is expected[name], name
        assert name in covis.__all__ and name in dir(covis)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        covis.nope  # noqa: B018


def test_import_covis_is_lazy() -> None:
    """A fresh interpreter: ``import covis`` loads no pipeline package, nor numpy."""
    code = ("import sys, covis; "
            "print(sorted(m for m in sys.modules if m.startswith(('covis.', 'numpy'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "['covis._lazy', 'covis.errors']"


@pytest.mark.parametrize("name", SUBPACKAGES)
def test_subpackage_says_what_it_offers(name: str) -> None:
    mod = importlib.import_module(f"covis.{name}")
    doc = mod.__doc__ or ""
    assert len(doc.split()) >= 10, f"covis.{name} docstring is a stub: {doc!r}"
    exported = getattr(mod, "__all__", [])
    if name != "runtime":    # not built yet; its docstring says so
        assert exported, f"covis.{name} exports nothing"
    for attr in exported:
        assert getattr(mod, attr) is not None, f"covis.{name}.{attr}"


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### Python: localize your own ranges", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, flags=re.DOTALL)
    assert match is not None, "no python block in the README's API section"
    return match.group(1)


def test_readme_is_assembled_from_its_parts() -> None:
    part = (ROOT / "docs" / "readme" / "api.md").read_text(encoding="utf-8").strip()
    assert part in (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_example_localizes_the_ranges(capsys: pytest.CaptureFixture[str]) -> None:
    code = _readme_example()
    assert len(code.strip().splitlines()) <= 10
    namespace: dict[str, object] = {}
    exec(compile(code, "README.md", "exec"), namespace)
    printed = capsys.readouterr().out
    assert printed.startswith("LOCALIZED ")
    result = namespace["result"]
    ranges_m = namespace["ranges_m"]
    est = {n: np.asarray(p) for n, p in result.positions_xy.items()}  # type: ignore[attr-defined]
    # Independent truth: the layout the README's ranges were measured on (rounded to 1 cm).
    truth = {"a": (0.0, 0.0), "b": (4.0, 0.0), "c": (1.0, 3.0), "d": (5.0, 4.0)}
    for (a, b), r in ranges_m.items():  # type: ignore[attr-defined]
        assert abs(r - math.dist(truth[a], truth[b])) < 0.005
    # gauge: a at the origin, b on +x; the mirror image is not observable from ranges
    mirror = np.array([1.0, np.sign(est["c"][1]) * np.sign(truth["c"][1])])
    for n in truth:
        np.testing.assert_allclose(est[n], np.array(truth[n]) * mirror, atol=0.02)
    for a, b in combinations(truth, 2):
        assert abs(np.linalg.norm(est[a] - est[b]) - math.dist(truth[a], truth[b])) < 0.02
