"""Assemble README.md from docs/README.head.md and the per-command sections.

Run: python3 docs/assemble_readme.py          (writes README.md)
     python3 docs/assemble_readme.py --check  (exit 1 if README.md differs from the parts)

The sections live in docs/readme/<name>.md, in the order of ORDER. README.md is generated:
edit the parts, then run this script.
"""

from __future__ import annotations

import sys
from pathlib import Path

ORDER = ["demo", "api", "rigidity", "localize", "dtspn", "plan", "runtime", "driver",
         "benchmarks"]

ROOT = Path(__file__).resolve().parents[1]


def assemble(root: Path = ROOT) -> str:
    """The README text the parts under ``root/docs`` make."""
    parts = [(root / "docs" / "README.head.md").read_text().rstrip() + "\n"]
    for name in ORDER:
        text = (root / "docs" / "readme" / f"{name}.md").read_text().strip()
        parts.append(text + "\n")
    return "\n".join(parts)


def main(argv: list[str]) -> int:
    text = assemble()
    readme = ROOT / "README.md"
    if argv == ["--check"]:
        if readme.read_text() != text:
            print(
                "README.md differs from docs/README.head.md + docs/readme/*.md: "
                "edit the parts and run python3 docs/assemble_readme.py",
                file=sys.stderr,
            )
            return 1
        return 0
    if argv:
        print("usage: python3 docs/assemble_readme.py [--check]", file=sys.stderr)
        return 2
    readme.write_text(text)
    print(f"wrote {readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
