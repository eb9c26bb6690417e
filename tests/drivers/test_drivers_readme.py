"""The README's driver section is its part in docs/readme/, at its place in the assembly order."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _order() -> list[str]:
    tree = ast.parse((ROOT / "docs" / "assemble_readme.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "ORDER":
            return list(ast.literal_eval(node.value))
    raise AssertionError("no ORDER in docs/assemble_readme.py")


def test_readme_has_the_driver_part_in_order() -> None:
    order = _order()
    assert "driver" in order
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    part = (ROOT / "docs" / "readme" / "driver.md").read_text(encoding="utf-8").strip()
    assert part in readme
    pos = readme.index(part)
    k = order.index("driver")
    for before in order[:k]:
        heading = (ROOT / "docs" / "readme" / f"{before}.md").read_text(
            encoding="utf-8").strip().splitlines()[0]
        assert readme.index(heading) < pos, f"{before} should come before driver"
    for after in order[k + 1:]:
        heading = (ROOT / "docs" / "readme" / f"{after}.md").read_text(
            encoding="utf-8").strip().splitlines()[0]
        assert readme.index(heading) > pos, f"{after} should come after driver"
