"""The robot runtime stays light: importing agent pulls in neither torch nor scipy."""

import subprocess
import sys

PROBE = """
import importlib, pkgutil, sys
import agent
names = sorted(m.name for m in pkgutil.walk_packages(agent.__path__, "agent."))
for name in names:
    importlib.import_module(name)
heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "scipy", "trainer"))
print(len(names), ",".join(heavy))
"""


def test_agent_imports_without_torch_or_scipy() -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120, check=True
    ).stdout.split()
    assert int(out[0]) >= 2, "expected agent submodules to import"
    assert len(out) == 1, f"agent pulled in heavy modules: {out[1]}"
