"""The documented dependency direction, `trainer -> agent <- orchestrator`, over every import.

Every module of agent/, trainer/ and orchestrator/ is parsed (ast), and every import in it,
at the top or inside a function, is checked: agent imports neither trainer nor orchestrator
(a robot runs without either), and trainer and orchestrator do not import each other (what
needs both lives in benchmarks/ or scripts/, e.g. benchmarks/sweep_real.py).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("agent", "trainer", "orchestrator")
#: package -> the project packages it may not import
FORBIDDEN = {"agent": {"trainer", "orchestrator"}, "trainer": {"orchestrator"},
             "orchestrator": {"trainer"}}  # fmt: skip


def imported(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, top-level package) of every import in a module of ``package``, absolute or
    relative (a relative import stays in its own package)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name.split(".")[0]) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: within the module's own package
                found.append((node.lineno, package))
            elif node.module:
                found.append((node.lineno, node.module.split(".")[0]))
    return found


def violations(package: str) -> list[str]:
    return [
        f"{path.relative_to(REPO)}:{line} imports {name}"
        for path in sorted((REPO / package).rglob("*.py"))
        for line, name in imported(path, package)
        if name in FORBIDDEN[package]
    ]


@pytest.mark.parametrize("package", PACKAGES)
def test_the_dependency_direction_holds(package: str) -> None:
    assert len(list((REPO / package).rglob("*.py"))) > 5  # the package's modules were read
    assert violations(package) == []


def test_the_check_sees_imports_inside_functions(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("import os\n\ndef f():\n    from orchestrator.team import Team\n"
                      "    import trainer.sweep, numpy\n    from . import x\n")  # fmt: skip
    assert imported(module, "agent") == [
        (1, "os"), (4, "orchestrator"), (5, "trainer"), (5, "numpy"), (6, "agent")
    ]  # fmt: skip
