"""README.md is generated from docs/README.head.md + docs/readme/*.md: the two must agree."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _assembler():
    spec = importlib.util.spec_from_file_location(
        "assemble_readme", ROOT / "docs" / "assemble_readme.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_is_the_assembled_parts() -> None:
    assembled = _assembler().assemble(ROOT)
    readme = (ROOT / "README.md").read_text()
    if readme != assembled:
        a, b = readme.splitlines(), assembled.splitlines()
        first = next(
            (i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), min(len(a), len(b))
        )
        raise AssertionError(
            f"README.md line {first + 1} differs from the parts "
            f"(README: {a[first] if first < len(a) else '<end>'!r}; "
            f"parts: {b[first] if first < len(b) else '<end>'!r}); "
            "edit docs/readme/*.md and run python3 docs/assemble_readme.py"
        )


def test_every_part_is_used(tmp_path: Path) -> None:
    module = _assembler()
    parts = {p.stem for p in (ROOT / "docs" / "readme").glob("*.md")}
    assert parts == set(module.ORDER), f"parts not in ORDER: {parts ^ set(module.ORDER)}"
    # assemble() joins the head and the parts in ORDER
    (tmp_path / "docs" / "readme").mkdir(parents=True)
    (tmp_path / "docs" / "README.head.md").write_text("# head\n")
    for name in module.ORDER:
        (tmp_path / "docs" / "readme" / f"{name}.md").write_text(f"### {name}\n")
    text = module.assemble(tmp_path)
    assert text.startswith("# head\n\n### demo\n") and text.endswith("### benchmarks\n")
