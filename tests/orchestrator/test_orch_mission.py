"""``orchestrator mission``: it writes a mission file that loads, says what it wrote in one
line, and refuses bad arguments in one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import cli

from agent.mission import load


@pytest.mark.slow
def test_mission_writes_a_file_and_refuses_bad_arguments(tmp_path: Path) -> None:
    out = tmp_path / "split.json"
    res = cli("mission", str(out), "--kind", "split", "--robots", "6", "--seed", "2")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == (
        f"wrote {out}: split6-s2, 6 robots, range 2.5, speed 0.25; going straight disconnects "
        "the team"
    )
    m = load(out)
    assert len(m) == 6 and m.meta["generator"] == "split"
    res = cli("mission", str(tmp_path / "m.json"), "--kind", "march", "--robots", "1")
    assert res.returncode == 2 and res.stderr.strip() == (
        "orchestrator: error: --robots must be 2 to 1000, not 1"
    )
    res = cli("mission", str(tmp_path / "m.json"), "--kind", "spread", "--robots", "5",
              "--range", "0.3")  # fmt: skip
    assert res.returncode == 2 and "leaves the start cluster disconnected" in res.stderr
    assert not (tmp_path / "m.json").exists()
    assert "--kind" in cli("mission", "--help").stdout
