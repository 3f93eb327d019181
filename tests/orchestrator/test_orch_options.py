"""`orchestrator run`'s options: one declaration (RunOptions) reaches --help, the parsed
flags, --dry-run, summary.json and the Python API; bad values, near-miss flags and router
endpoints that cannot work are refused up front (exit 2, one line, nothing spawned)."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import REPO, WAIT_S

from agent.config import DURATION, TIMEOUT, flag, parse_args
from orchestrator import Team
from orchestrator.__main__ import build_parser, main
from orchestrator.describe import INSECURE
from orchestrator.generate import ring
from orchestrator.options import AGENT_COMMAND, AUTO, RunOptions, run_values

FIELDS = dataclasses.fields(RunOptions)
#: options of the Python API alone (test fixtures start other programs as agents); every
#: other field must be a flag
API_ONLY = {"agent_command", "agent_args", "die_with_parent"}
RING10 = str(REPO / "topologies/ring10.json")


def run_help() -> str:
    sub = build_parser()._subparsers._group_actions[0].choices["run"]  # type: ignore[union-attr]
    return sub.format_help()


def has_flag(text: str, name: str) -> bool:
    """``--name`` as a whole flag in ``text`` (``--id`` is not inside ``--run-id``)."""
    return re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", text) is not None


def a_value(f: dataclasses.Field) -> tuple[list[str], Any]:
    """Flags that set field ``f`` to a value other than its default, and that value."""
    kind, meta, default = f.metadata["kind"], f.metadata, f.default
    if kind.boolean:
        return ([flag(f.name)] if not default else ["--no-" + flag(f.name)[2:]]), not default
    if meta["choices"]:
        choice = next(c for c in meta["choices"] if c != default)
        return [flag(f.name), choice], choice
    texts = {"int": "7", "duration": "7.5", "timeout": "7.5", "path": "some/where", "ids": "a,b"}
    text = texts.get(kind.name, "x7")
    return [flag(f.name), text], kind.parse(text)


def test_every_option_is_a_flag_in_help_except_the_api_only_ones() -> None:
    text = run_help()
    cli = {f.name for f in FIELDS if f.metadata["cli"]}
    assert {f.name for f in FIELDS} - cli == API_ONLY
    missing = [flag(n) for n in cli if not has_flag(text, flag(n))]
    assert not missing, f"not in run --help: {missing}"
    assert all(f.metadata["help"] for f in FIELDS)
    assert has_flag(text, "--quiet") and "per-robot table" in text


@pytest.mark.parametrize("f", [f for f in FIELDS if f.metadata["cli"]], ids=lambda f: f.name)
def test_each_flag_reaches_its_option(f: dataclasses.Field) -> None:
    flags, want = a_value(f)
    ns = build_parser().parse_args(["run", RING10, *flags])
    values = run_values(ns)
    assert values == {f.name: want}  # only what was given, under the field's name
    assert getattr(RunOptions(**values), f.name) == want  # and the API takes it


def test_every_option_reaches_the_python_api() -> None:
    topo = ring(4)
    for f in FIELDS:
        default = getattr(RunOptions(), f.name)
        assert Team(topo, **{f.name: default}).options == RunOptions()
        team = Team(topo).configure(**{f.name: default})
        assert getattr(team.options, f.name) == default


def test_dry_run_and_summary_record_every_option(tmp_path: Path) -> None:
    """--dry-run prints the options as JSON; a real run (the CLI, --quiet) writes the same
    names to summary.json and prints no per-robot table."""
    names = {f.name for f in FIELDS}
    topo = tmp_path / "ring3.json"
    ring(3).write(topo)
    common = ["run", str(topo), "--estimator", "flood", "--insecure", "--no-picture"]
    res = subprocess.run(
        [sys.executable, "-m", "orchestrator", *common, "--runs-dir", str(tmp_path / "r")],
        cwd=REPO, capture_output=True, text=True, timeout=WAIT_S,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    # a plain run, then the same with --quiet and --dry-run
    dry = subprocess.run(
        [sys.executable, "-m", "orchestrator", *common, "--quiet", "--dry-run"],
        cwd=REPO, capture_output=True, text=True, timeout=WAIT_S,
    )  # fmt: skip
    assert dry.returncode == 0, dry.stderr
    line = next(x for x in dry.stdout.splitlines() if x.startswith("options: "))
    planned = json.loads(line.removeprefix("options: "))
    assert set(planned) == names
    assert planned["quiet"] is True and planned["estimator"] == "flood"
    (run_dir,) = (tmp_path / "r").iterdir()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary["options"]) == names
    assert summary["options"]["insecure"] is True and summary["options"]["quiet"] is False
    assert "estimate" in res.stdout.splitlines()[1]  # the table's header
    # the plan and the report describe the model and the security in the same words
    model = "estimator flood (link-state flooding, exact; at most 128 rounds)"
    assert model in dry.stdout and res.stdout.splitlines()[0].endswith(model)
    assert f"{INSECURE}\n" in dry.stdout and f"{INSECURE}\n" in res.stdout


def test_quiet_prints_the_summary_lines_only(tmp_path: Path) -> None:
    topo = tmp_path / "ring3.json"
    ring(3).write(topo)
    res = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", str(topo), "--estimator", "flood",
         "--insecure", "--no-picture", "--quiet", "--runs-dir", str(tmp_path / "r")],
        cwd=REPO, capture_output=True, text=True, timeout=WAIT_S,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("run ") and lines[-1].startswith("status: ok")
    assert not any(x.split()[:1] in (["robot"], ["0"], ["1"], ["2"]) for x in lines)
    assert any(x.startswith("true lambda_2") for x in lines)


def refused(capsys: pytest.CaptureFixture[str], tmp_path: Path, *args: str) -> str:
    """Run ``orchestrator run ring10 ARGS`` in-process (no --dry-run): exit 2, one line on
    stderr, nothing written (no run directory: nothing was spawned)."""
    runs = tmp_path / "runs"
    code = main(["run", RING10, "--runs-dir", str(runs), "--no-picture", *args])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert not runs.exists()
    return err


def test_every_duration_option_is_bounded() -> None:
    """A field named ..._ms or ..._s is a duration (checked: at most a day) or the lease."""
    for f in FIELDS:
        if f.name.endswith(("_ms", "_s")) and f.name != "lease_ms":
            assert f.metadata["kind"] in (DURATION, TIMEOUT), f.name


@pytest.mark.parametrize(
    "flag_name", ["--round-timeout-ms", "--ready-timeout-s", "--run-timeout-s", "--period-ms"]
)
@pytest.mark.parametrize("value", ["1e308", "1e12", "inf", "nan", "-1"])
def test_a_duration_past_a_day_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, flag_name: str, value: str
) -> None:
    err = refused(capsys, tmp_path, flag_name, value)
    assert flag_name in err and "a day" in err


def test_a_day_is_taken(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    args = ["--round-timeout-ms", "86400000", "--run-timeout-s", "86400", "--dry-run"]
    assert main(["run", RING10, "--runs-dir", str(tmp_path), *args]) == 0


def test_a_scenario_period_past_a_day_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    scenario = tmp_path / "s.json"
    scenario.write_text('{"period_ms": 1e308, "faults": []}')
    err = refused(capsys, tmp_path, "--scenario", str(scenario))
    assert "period" in err


@pytest.mark.parametrize("lease", ["1", "99"])
def test_a_lease_too_short_to_work_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, lease: str
) -> None:
    err = refused(capsys, tmp_path, "--lease-ms", lease)
    assert "--lease-ms" in err and "100.." in err and "expires" in err


def test_a_big_team_s_lease_grows_with_it_three_times_as_fast_over_hosts() -> None:
    from orchestrator.options import RunOptions

    assert RunOptions().scaled(1000).lease_ms == 40_000
    assert RunOptions(hosts=Path("hosts.json")).scaled(1000).lease_ms == 120_000
    assert RunOptions(hosts=Path("hosts.json")).scaled(5).lease_ms == 1000
    assert RunOptions(hosts=Path("hosts.json"), lease_ms=500).scaled(1000).lease_ms == 500


@pytest.mark.parametrize(
    ("endpoint", "why"),
    [
        ("tcp/127.0.0.1:0", "1..65535"),
        ("tcp/127.0.0.1:99999", "1..65535"),
        ("tcp/8.8.8.8:7447", "not an address of this machine"),
        ("tcp/no-such-host.invalid:7447", "does not resolve"),
        ("tcp127.0.0.1:7447", "not an endpoint"),
    ],
)
def test_a_router_endpoint_that_cannot_work_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, endpoint: str, why: str
) -> None:
    err = refused(capsys, tmp_path, "--router", endpoint)
    assert endpoint in err and why in err


def test_a_router_port_in_use_is_refused_and_a_free_one_taken(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        err = refused(capsys, tmp_path, "--router", f"tcp/127.0.0.1:{port}")
        assert "in use" in err
    args = ["--router", f"tcp/localhost:{port}", "--dry-run", "--insecure"]
    assert main(["run", RING10, "--runs-dir", str(tmp_path), *args]) == 0
    assert f"tcp/localhost:{port}" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "hint"),
    [
        (["run", RING10, "--kil", "robot=3,round=2"], "did you mean --kill?"),
        (["run", RING10, "--kll", "robot=3,round=2"], "did you mean --kill?"),
        (["run", RING10, "--insecur"], "did you mean --insecure?"),
        (["run", RING10, "--period", "5"], "did you mean --period-ms?"),
        (["rnu", RING10], "did you mean run?"),
        (["validate", "--max-robot", "3", RING10], "did you mean --max-robots?"),
    ],
)
def test_an_abbreviated_or_near_miss_flag_is_refused_with_a_hint(
    capsys: pytest.CaptureFixture[str], args: list[str], hint: str
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(args)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert len(err.strip().splitlines()) == 1 and err.strip().endswith(f"({hint})"), err


def test_the_weights_default_is_auto() -> None:
    assert RunOptions().weights == AUTO and "(default: auto)" in run_help()


def test_every_run_flag_is_in_the_docs() -> None:
    doc = (REPO / "docs/orchestrator.md").read_text()
    text = run_help()
    flags = sorted(set(re.findall(r"(?<![\w-])--[a-z][a-z-]+", text)) - {"--help"})
    flags = [f for f in flags if not f.startswith("--no-")]
    missing = [f for f in flags if not has_flag(doc, f)]
    assert not missing, f"docs/orchestrator.md does not list {missing}"


@pytest.mark.parametrize("spawn", ["fork", "exec"])
def test_each_robot_watches_its_real_parent_in_one_written_command(
    tmp_path: Path, spawn: str
) -> None:
    """A robot's command is written once, with the parent it watches: the zygote it is
    forked from, or this orchestrator for --spawn exec; it parses back to its config."""
    team = Team(
        ring(3), runs_dir=tmp_path, estimator="flood", insecure=True, picture=False, spawn=spawn
    )
    summary = team.run()
    assert summary.status == "ok"
    (run,) = team.runs
    parent = run.sup.zygote.pid if spawn == "fork" else os.getpid()
    for rid, robot in summary["robots"].items():
        argv = robot["command"]
        assert argv[:3] == list(AGENT_COMMAND)
        cfg = parse_args(argv[3:])
        assert cfg.id == rid and cfg.parent_pid == parent
