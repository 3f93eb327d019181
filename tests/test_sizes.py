"""Rooms that say their job: no class over 300 lines, no function over 60, without a reason.

Every module of agent/, trainer/ and orchestrator/ (its folders included) is parsed (ast).
A function (a method, a nested function) of more than `MAX_FUNCTION` lines or a class of
more than `MAX_CLASS` lines (``end_lineno - lineno + 1``: from its ``def`` or ``class`` line
to its last) fails, unless the line right above it (above its decorators, if any) is a
comment ``# long: <the reason>``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("agent", "trainer", "orchestrator")
MAX_FUNCTION, MAX_CLASS = 60, 300
REASON = re.compile(r"#\s*long:\s*\S")  # a `# long:` comment with a reason after it

#: still long here, split on other branches: the integrator empties this at the merge (the
#: last test fails until then)
PENDING: set[str] = set()

Def = ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef


def _defs(node: ast.AST, prefix: str = "") -> list[tuple[str, Def]]:
    """Every function and class under ``node``, nested ones included, by qualified name."""
    found: list[tuple[str, Def]] = []
    for child in ast.iter_child_nodes(node):
        if isinstance(child, Def):
            name = f"{prefix}{child.name}"
            found.append((name, child))
            found += _defs(child, f"{name}.")
        else:
            found += _defs(child, prefix)
    return found


def too_long(path: Path, root: Path = REPO) -> dict[str, int]:
    """``"<path>:<qualified name>" -> lines`` of each function or class of module ``path``
    over its limit with no ``# long:`` reason above it."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    out = {}
    for name, node in _defs(ast.parse(text, str(path))):
        size = node.end_lineno - node.lineno + 1 if node.end_lineno else 0
        limit = MAX_CLASS if isinstance(node, ast.ClassDef) else MAX_FUNCTION
        first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
        above = lines[first - 2].strip() if first >= 2 else ""
        if size > limit and not REASON.match(above):
            out[f"{path.relative_to(root).as_posix()}:{name}"] = size
    return out


def modules(package: str) -> list[Path]:
    return sorted((REPO / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_no_class_or_function_is_long_without_a_reason(package: str) -> None:
    assert len(modules(package)) > 5  # the package's modules were read
    long = {k: n for path in modules(package) for k, n in too_long(path).items()}
    unexplained = {k: n for k, n in long.items() if k not in PENDING}
    assert unexplained == {}, (
        f"over {MAX_FUNCTION} lines (a function) or {MAX_CLASS} (a class): split it, or write "
        "`# long: <reason>` on the line above it"
    )


def test_the_check_counts_lines_and_reads_the_reason(tmp_path: Path) -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(59))  # def + 59 = 60 lines: fits
    inner = body.replace("    ", "        ")  # the same, as a method's body
    module = tmp_path / "m.py"
    module.write_text(
        f"def fits():\n{body}\n"
        f"def over():\n{body}    return 1\n\n"
        f"# long: one table, read top to bottom\ndef excused():\n{body}    return 1\n\n"
        f"# long:\ndef no_reason():\n{body}    return 1\n\n"
        f"# long: the decorator is below the reason\n@staticmethod\ndef decorated():\n{body}"
        "    return 1\n\n"
        f"class C:\n    def method(self):\n{inner}        return 1\n"
    )
    assert too_long(module, tmp_path) == {"m.py:over": 61, "m.py:no_reason": 61,
                                          "m.py:C.method": 61}  # fmt: skip
    big = tmp_path / "big.py"
    big.write_text("class Big:\n" + "".join(f"    x{i} = {i}\n" for i in range(300)))
    assert too_long(big, tmp_path) == {"big.py:Big": 301}


def test_every_pending_entry_is_still_long() -> None:
    """A PENDING name split (or gone) is taken out of the set: at the merge it is empty."""
    long = {k for package in PACKAGES for path in modules(package) for k in too_long(path)}
    assert PENDING - long == set(), "split on its branch: remove it from PENDING"
