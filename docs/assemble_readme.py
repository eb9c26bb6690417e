"""Assemble README.md from docs/README.head.md and the per-command sections.

Run: python3 docs/assemble_readme.py  (the sections live in docs/readme/<command>.md)
"""

from __future__ import annotations

from pathlib import Path

ORDER = ["demo", "api", "rigidity", "localize", "dtspn", "plan", "driver", "benchmarks"]

root = Path(__file__).resolve().parents[1]
parts = [(root / "docs" / "README.head.md").read_text().rstrip() + "\n"]
for name in ORDER:
    text = (root / "docs" / "readme" / f"{name}.md").read_text().strip()
    parts.append(text + "\n")
(root / "README.md").write_text("\n".join(parts))
print(f"wrote {root / 'README.md'}")
