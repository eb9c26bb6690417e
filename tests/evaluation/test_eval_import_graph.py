"""Dependencies point one way: the pipeline never imports the evaluation (nor the runs,
the report or the CLI that sit on top of it), and the report only draws."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src" / "covis"
PIPELINE = ("graph", "localization", "planning", "reconstruction", "mission", "sim", "io",
            "runtime", "drivers")
ON_TOP = ("covis.evaluation", "covis.runs", "covis.report", "covis.cli")


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Every module a file imports (top level, inside functions, under TYPE_CHECKING),
    relative imports resolved; ``from a import b`` yields both ``a`` and ``a.b``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package[: len(package) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def _under(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def test_the_scanner_sees_imports_of_every_form(tmp_path: Path) -> None:
    # the checker itself must be able to fail: a run module imports the evaluation
    assert "covis.evaluation.localize" in imports_of(SRC / "runs" / "localize.py")
    assert "covis.evaluation.demo.compute_metrics" in imports_of(SRC / "runs" / "demo.py")
    # a lazy import inside a function is seen too (the CLI imports its runs lazily)
    assert _under("covis.runs.demo", tuple(imports_of(SRC / "cli" / "demo.py")))


def test_pipeline_packages_import_nothing_from_evaluation_runs_report_or_cli() -> None:
    offending = []
    files = [p for pkg in PIPELINE if (SRC / pkg).is_dir() for p in (SRC / pkg).rglob("*.py")]
    assert len(files) > 40
    for path in files:
        for name in imports_of(path):
            if _under(name, ON_TOP):
                offending.append(f"{path.relative_to(SRC)}: {name}")
    assert offending == []


def test_evaluation_is_only_used_on_top() -> None:
    users = {_module_name(p) for p in SRC.rglob("*.py")
             if any(_under(n, ("covis.evaluation",)) for n in imports_of(p))}
    assert users, "nothing imports covis.evaluation: the scan is broken"
    assert all(_under(u, ON_TOP) for u in users), sorted(users)


def test_report_only_draws() -> None:
    # the report renders results; it does not run a mission, a simulation or a replay
    runners = ("covis.runs", "covis.sim.mission_driver.run_mission", "covis.mission.Mission",
               "covis.io.uwb_replay.replay_bag", "covis.evaluation.demo.compute_metrics")
    for path in (SRC / "report").rglob("*.py"):
        assert not [n for n in imports_of(path) if _under(n, runners)], path
