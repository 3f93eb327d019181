"""The CLI: run, validate, random, --dry-run, and bad input that spawns nothing (exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S, cli

from orchestrator.formats import load_topology
from orchestrator.generate import random_geometric


def test_help_lists_the_subcommands() -> None:
    out = cli("--help").stdout
    assert all(word in out for word in ("run", "validate", "random"))
    assert "--kill" in cli("run", "--help").stdout


def test_run_a_shipped_topology_prints_the_table_and_fills_the_run_dir(
    tmp_path: Path, weights4: Path
) -> None:
    scenario = tmp_path / "s.json"
    scenario.write_text(json.dumps({"faults": [{"kind": "kill", "robot": 7, "round": 1}]}))
    res = cli(
        "run",
        "topologies/ring10.json",
        "--weights",
        str(weights4),
        "--runs-dir",
        str(tmp_path / "runs"),
        "--scenario",
        str(scenario),
        "--run-id",
        "cli-run",
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    header = ["robot", "estimate", "error", "rel_err", "truth", "agreed", "rounds"]
    assert lines[1].split() == [*header, "missing", "status"]  # truth: robot 7 is lost
    rows = [ln.split() for ln in lines[2:12]]
    assert [r[0] for r in rows] == [str(i) for i in range(10)]
    assert rows[7][-1] == "killed" and all(r[-1] == "done" for i, r in enumerate(rows) if i != 7)
    # the nine survivors agree on one team estimate (robot 7 died in model round 1)
    assert len({r[5] for i, r in enumerate(rows) if i != 7}) == 1 and rows[7][5] == "-"
    assert {r[4] for i, r in enumerate(rows) if i != 7} == {"0.1206"}  # scored: a 9-robot line
    assert "true lambda_2 0.3820" in res.stdout and "lost: 7" in res.stdout
    assert "agreed team estimate" in res.stdout
    # a ring: every robot has degree 2, and the test model has no random input
    assert "outside the model's training envelope" in res.stderr
    d = tmp_path / "runs" / "cli-run"
    summary = json.loads((d / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["picture"] == str(d / "topology.png")
    assert (d / "topology.png").exists() and len(list((d / "robots").glob("*.jsonl"))) == 10


def test_dry_run_prints_the_plan_and_spawns_nothing(tmp_path: Path, weights4: Path) -> None:
    runs = tmp_path / "runs"
    res = cli(
        "run",
        "topologies/grid3x3.json",
        "--weights",
        str(weights4),
        "--runs-dir",
        str(runs),
        "--dry-run",
        "--kill",
        "robot=4,round=2",
        "--drop",
        "link=0:1,p=50%",
        "--partition",
        "groups=0:1:2,from=1",
    )
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "true lambda_2 1.0000" in out and "faults: 3" in out
    assert "--exit-at-round 2" in out and "--drop 1:0.5:0:4" in out and "--drop 3:1.0:1:4" in out
    # no pid of this short-lived process: a copied command would exit at once
    # the plan says which parent a run's robots watch
    assert "--parent-pid " not in out and "gets --parent-pid" in out
    assert "--team-size 9" in out
    assert not runs.exists()


@pytest.mark.parametrize(
    ("args", "problem"),
    [
        (["--kill", "robot=99,round=1"], "robot '99' is not in topology"),
        (["--kill", "robot=1"], "exactly one of round=R or time"),
        (["--stall", "robot=1,round=9,ms=10"], "past the last round"),
        (["--weights", "/nonexistent.l2w"], "cannot read weights file"),
    ],
)
def test_bad_faults_or_weights_exit_2_with_one_line(
    tmp_path: Path, weights4: Path, args: list[str], problem: str
) -> None:
    runs = tmp_path / "runs"
    base = ["run", "topologies/ring10.json", "--weights", str(weights4), "--runs-dir", str(runs)]
    res = cli(*base, *args)
    assert res.returncode == 2 and problem in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not runs.exists()


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ('{"robots": [0, 1, 2], "links": [[0, 1]]}', "disconnected"),
        ('{"robots": [0, 1], "links": [[0, 1], [0, 1]]}', "duplicate link"),
        ('{"robots": [0, 1], "links": [[0, 5]]}', "unknown robot '5'"),
        ("{not json", "malformed JSON"),
    ],
)
def test_bad_topology_exits_2_naming_the_file_and_spawns_nothing(
    tmp_path: Path, weights4: Path, content: str, problem: str
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    runs = tmp_path / "runs"
    res = cli("run", str(bad), "--weights", str(weights4), "--runs-dir", str(runs))
    assert res.returncode == 2 and res.stdout == ""
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and problem in err[0]
    assert not runs.exists()
    val = cli("validate", "topologies/ring10.json", str(bad))
    assert val.returncode == 2 and "ok topologies/ring10.json" in val.stdout
    assert problem in val.stderr


def test_random_writes_a_connected_team_that_validates(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    res = cli("random", "--robots", "15", "--range", "0.4", "--seed", "3", "-o", str(out))
    assert res.returncode == 0, res.stderr
    topo = load_topology(out)
    want = random_geometric(15, 0.4, seed=3)
    assert topo.links == want.links and topo.meta["seed"] == 3 and topo.is_connected()
    assert cli("validate", str(out)).returncode == 0
    stdout = cli("random", "--robots", "15", "--range", "0.4", "--seed", "3").stdout
    assert json.loads(stdout) == json.loads(out.read_text())
    res = cli("random", "--robots", "30", "--range", "0.01")
    assert res.returncode == 2 and "raise --range" in res.stderr


@pytest.mark.parametrize("insecure", [False, True], ids=["tls", "insecure"])
def test_dry_run_shows_remote_robots_and_who_dials_whom(
    tmp_path: Path, weights4: Path, insecure: bool
) -> None:
    path = tmp_path / "t.json"
    robots = [
        0,
        1,
        {"id": 2, "endpoint": "tcp/10.0.0.7:7447"},
        {"id": 3, "endpoint": "tcp/127.0.0.1:7999"},
    ]
    path.write_text(json.dumps({"robots": robots, "links": [[0, 1], [1, 2], [0, 2], [1, 3]]}))
    extra = ["--insecure"] if insecure else []
    res = cli("run", str(path), "--weights", str(weights4), "--dry-run", *extra)
    assert res.returncode == 0, res.stderr
    cmds = {ln.split(":")[0].strip(): ln for ln in res.stdout.splitlines() if ln.startswith("  ")}
    assert "by hand, in its bundle " in cmds["2 (remote)"]
    assert "bundles/2: python3 -m agent --robot-config robot.json;" in cmds["2 (remote)"]
    # every link is TLS unless --insecure: a topology's tcp/ endpoint is dialled as tls/
    p = "tcp" if insecure else "tls"
    # the later robot of a link dials the earlier one; local robots dial the remote one
    assert (
        f"--connect {p}/127.0.0.1:<port-0>" in cmds["1"]
        and f"--connect {p}/10.0.0.7:7447" in cmds["1"]
    )
    assert f"--connect {p}/10.0.0.7:7447" in cmds["0"] and "<port-1>" not in cmds["0"]
    assert (
        f"--listen {p}/127.0.0.1:7999" in cmds["3"]
        and f"--connect {p}/127.0.0.1:<port-1>" in cmds["3"]
    )
    assert "<port-" not in cmds["2 (remote)"]  # it dials the router only
    assert ("--tls-cert" in cmds["2 (remote)"]) is not insecure
    assert ("security: none" in res.stdout) is insecure
    res = cli("run", str(path), "--weights", str(weights4), "--kill", "robot=2,time=1")
    assert res.returncode == 2 and "run on other hosts" in res.stderr


BAD_OPTIONS = [
    (["--round-timeout-ms", "0"], "--round-timeout-ms"),
    (["--round-timeout-ms", "-5"], "--round-timeout-ms"),
    (["--round-timeout-ms", "nan"], "--round-timeout-ms"),
    (["--round-timeout-ms", "inf"], "--round-timeout-ms"),
    (["--period-ms", "-1"], "--period-ms"),
    (["--ready-timeout-s", "0"], "--ready-timeout-s"),
    (["--run-timeout-s", "0"], "--run-timeout-s"),
    (["--router", "nonsense"], "--router"),
    (["--agree-rounds", "-1"], "--agree-rounds"),
]


@pytest.mark.parametrize(("extra", "name"), BAD_OPTIONS, ids=[" ".join(b[0]) for b in BAD_OPTIONS])
def test_a_bad_option_exits_2_naming_it_before_anything_starts(
    tmp_path: Path, weights4: Path, extra: list[str], name: str
) -> None:
    runs = tmp_path / "runs"
    res = cli(
        "run", "topologies/rgg10.json", "--weights", str(weights4), "--runs-dir", str(runs), *extra
    )
    assert res.returncode == 2
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("orchestrator: error:")]
    assert len(errors) == 1 and name in errors[0], res.stderr
    assert "Traceback" not in res.stderr and not runs.exists()  # nothing spawned, no run dir


def test_ids_may_not_start_with_a_dash(tmp_path: Path) -> None:
    topo = tmp_path / "t.json"
    topo.write_text(json.dumps({"robots": ["a", "--help"], "links": [["a", "--help"]]}))
    res = cli("validate", str(topo))
    assert res.returncode == 2 and "'--help' is not valid" in res.stderr


@pytest.mark.slow
def test_files_that_are_not_plain_or_too_deep_or_too_big_are_refused(tmp_path: Path) -> None:
    import os

    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    bom = tmp_path / "bom.txt"
    bom.write_bytes(b"\xef\xbb\xbf0 1\n1 2\n")  # an edge list with a UTF-8 byte-order mark
    big = tmp_path / "big.txt"
    big.write_text("".join(f"{i} {i + 1}\n" for i in range(1200)))
    for path, words in (
        (fifo, "not a regular file"),
        (deep, "nested deeper"),
        (big, "limit of 1000"),
    ):
        res = cli("validate", str(path))
        assert res.returncode == 2 and words in res.stderr and "Traceback" not in res.stderr
    assert cli("validate", str(bom)).returncode == 0
    assert cli("validate", str(big), "--max-robots", "2000").returncode == 0


@pytest.mark.parametrize("spawn", ["fork", "exec"])
def test_a_team_that_would_not_fit_in_memory_is_refused_before_spawning(
    tmp_path: Path, weights4: Path, monkeypatch: pytest.MonkeyPatch, spawn: str
) -> None:
    """Memory for one robot, a team of three: the run is refused with a one-line error, and
    no robot process (nor the zygote) was ever started, nor the run directory written."""
    from orchestrator import plan, supervisor
    from orchestrator.generate import ring
    from orchestrator.team import Team

    started: list[str] = []

    def spy(what: str):  # records the call and starts nothing
        return lambda *a, **k: started.append(what)

    for name in ("spawn", "spawn_forked", "start_zygote"):
        monkeypatch.setattr(supervisor.Supervisor, name, spy(name))
    monkeypatch.setattr(subprocess, "Popen", spy("Popen"))
    monkeypatch.setattr(plan, "available_mb", lambda: plan.AGENT_PSS_MB)  # one robot's worth
    runs = tmp_path / "runs"
    team = Team(ring(3), weights=weights4, runs_dir=runs, spawn=spawn, picture=False)
    with pytest.raises(ValueError, match="MB are available") as info:
        team.start()
    assert "\n" not in str(info.value) and "3 local robots" in str(info.value)
    assert started == [] and not runs.exists()
    monkeypatch.setattr(plan, "available_mb", lambda: 3 * plan.AGENT_PSS_MB)  # the control
    assert team.plan().topology is not None  # three robots' worth: the same team is planned


def test_a_reader_that_stops_early_gets_no_traceback(tmp_path: Path) -> None:
    """`orchestrator ... | head -1`: the pipe closes after the first line; the CLI ends
    quietly, exit 0, not with a BrokenPipeError traceback."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", "rgg10", "--dry-run", "--runs-dir",
         str(tmp_path)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().startswith("topology rgg10")
        proc.stdout.close()  # the reader is gone: the next write gets EPIPE
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in err and proc.returncode == 0, err
