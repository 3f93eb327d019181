"""`orchestrator logs RUN_DIR --csv`: a real run's logs as one long table
(orchestrator/results/logs.py)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from conftest import cli


@pytest.mark.slow
def test_a_real_run_exports_one_row_per_robot_per_round(tmp_path: Path, weights4: Path) -> None:
    runs = tmp_path / "runs"
    res = cli(
        "run", "topologies/ring10.json", "--weights", str(weights4), "--runs-dir", str(runs),
        "--run-id", "logs", "--kill", "robot=7,round=1", "--insecure", "--no-picture",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    run_dir = runs / "logs"
    summary = json.loads((run_dir / "summary.json").read_text())
    out = cli("logs", str(run_dir), "--csv")
    assert out.returncode == 0 and out.stderr == ""
    table = list(csv.DictReader(io.StringIO(out.stdout)))
    assert list(table[0]) == [
        "robot",
        "round",
        "estimate",
        "agreed",
        "truth",
        "partial",
        "estimator",
    ]
    assert [r["robot"] for r in table] == sorted((r["robot"] for r in table), key=int)
    for rid, robot in summary["robots"].items():
        mine = [r for r in table if r["robot"] == rid]
        model = [r for r in mine if int(r["round"]) < 4]  # T = 4
        agree = [r for r in mine if int(r["round"]) >= 4]
        assert [int(r["round"]) for r in mine] == list(range(len(mine)))
        assert all(r["estimator"] == "gnn" and r["truth"] for r in mine)
        if rid == "7":  # killed at the start of round 1: one round logged, no answer
            assert len(mine) == 1 and mine[0]["partial"] == "true" and robot["truth"] is None
            continue
        assert float(mine[0]["truth"]) == robot["truth"]  # the 9-robot line it ended in
        assert [r["partial"] for r in model] == ["true", "true", "true", "false"]
        assert all(r["estimate"] and not r["agreed"] for r in model)
        assert float(model[-1]["estimate"]) == robot["estimate"]  # the answer: round T - 1
        assert agree and all(r["agreed"] and not r["estimate"] for r in agree)
        assert float(agree[-1]["agreed"]) == robot["agreed"]
    written = tmp_path / "t.csv"
    assert cli("logs", str(run_dir), "--csv", "-o", str(written)).returncode == 0
    assert written.read_text() == out.stdout


def test_a_directory_that_is_not_a_run_is_one_line_and_exit_2(tmp_path: Path) -> None:
    res = cli("logs", str(tmp_path), "--csv")
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.strip().splitlines() == [
        f"orchestrator: error: {tmp_path}: not a run directory (no robots/ in it)"
    ]
