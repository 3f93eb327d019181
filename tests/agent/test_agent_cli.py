"""The agent's command line: flags, the robot config file, and bad input stopping it early."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest
from agent_harness import REPO

from agent.config import AgentConfig, ConfigError, parse_args
from agent.faults import DelayRule, DropRule, delay_function

BASE = ["--id", "a", "--neighbors", "b,c", "--weights", "w.l2w", "--run-id", "r1"]


def _agent(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "agent", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


def test_flags_fill_the_config() -> None:
    cfg = parse_args([*BASE, "-l", "tcp/127.0.0.1:1", "-e", "tcp/127.0.0.1:2", "-e", "x/y:3"])
    assert cfg.neighbors == ("b", "c") and cfg.listen == ("tcp/127.0.0.1:1",)
    assert cfg.connect == ("tcp/127.0.0.1:2", "x/y:3") and cfg.mode == "peer"
    assert not cfg.multicast_scouting and cfg.lease_ms == 1000
    cfg = parse_args([*BASE, "--drop", "b:0.5", "--drop", "c:1:2:3", "--autostart"])
    assert cfg.drop == (DropRule("b", 0.5), DropRule("c", 1.0, 2, 3)) and cfg.autostart
    assert (
        parse_args(["--id", "a", "--neighbors", "", "--weights", "w", "--run-id", "r"]).neighbors
        == ()
    )


def test_delay_rule_with_rounds_and_jitter() -> None:
    # FROM:UNTIL is half-open, as every round range (agent/faults.py): rounds 2 and 3
    cfg = parse_args([*BASE, "--delay-ms", "40:2:4", "--delay-jitter-ms", "10", "--seed", "1"])
    assert cfg.delay_ms == DelayRule(40.0, 2, 4) and cfg.delay_jitter_ms == 10.0
    delay = delay_function(cfg.delay_ms, cfg.delay_jitter_ms, cfg.seed, "a")
    assert delay(0) == delay(1) == delay(4) == 0.0
    assert all(0.030 <= delay(r) <= 0.050 for r in (2, 3, 2, 3))
    # drawn from (seed, robot, round): the same again, and another robot's differ
    again = delay_function(cfg.delay_ms, cfg.delay_jitter_ms, cfg.seed, "a")
    other = delay_function(cfg.delay_ms, cfg.delay_jitter_ms, cfg.seed, "b")
    assert [delay(r) for r in (2, 3)] == [again(r) for r in (3, 2)][::-1]
    assert [delay(r) for r in (2, 3)] != [other(r) for r in (2, 3)]
    assert parse_args([*BASE, "--delay-ms", "25"]).delay_ms == DelayRule(25.0, 0, None)
    assert delay_function(None, 0.0, 0, "a")(5) == 0.0
    for bad in ("x", "-5", "5:3:1", "5:2:2", "5:1:2:3"):
        with pytest.raises(ConfigError, match="--delay-ms"):
            parse_args([*BASE, "--delay-ms", bad])


def test_robot_config_file_with_flags_over_it(tmp_path: Path) -> None:
    path = tmp_path / "robot.json"
    data = {**_file_base(), "round_timeout_ms": 50, "drop": ["b:0.1"], "delay_ms": "5:1"}
    path.write_text(json.dumps(data))
    cfg = parse_args(["--robot-config", str(path), "--round-timeout-ms", "70"])
    assert cfg == AgentConfig(
        id="a",
        neighbors=("b", "c"),
        weights="w.l2w",
        run_id="r1",
        round_timeout_ms=70.0,
        drop=(DropRule("b", 0.1),),
        delay_ms=DelayRule(5.0, 1, None),
    )


def _file_base() -> dict[str, object]:
    return {"id": "a", "neighbors": ["b", "c"], "weights": "w.l2w", "run_id": "r1"}


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ({"colour": "red"}, "unknown keys"),
        ({"round_timeout_ms": "fast"}, "wrong type"),
        ({"autostart": 1}, "wrong type"),
        ({"lease_ms": True}, "wrong type"),
        ({"neighbors": [1, 2]}, "list of strings"),
        ({"delay_ms": "soon"}, "delay_ms"),
        ({"delay_ms": True}, "delay_ms"),
        ([1, 2], "JSON object"),
    ],
)
def test_robot_config_file_errors(tmp_path: Path, content: object, message: str) -> None:
    path = tmp_path / "robot.json"
    data = {**_file_base(), **content} if isinstance(content, dict) else content
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=message):
        parse_args(["--robot-config", str(path)])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--id", "a"], "missing required"),
        ([*BASE, "--id", "a/b"], "bad robot id"),
        ([*BASE, "--neighbors", "a,b"], "itself"),
        ([*BASE, "--neighbors", "b,b"], "duplicate"),
        ([*BASE, "--mode", "router"], "invalid choice"),
        ([*BASE, "--round-timeout-ms", "0"], "must be > 0"),
        ([*BASE, "--delay-ms", "-1"], ">= 0"),
        ([*BASE, "--drop", "z:0.5"], "not a neighbour"),
        ([*BASE, "--drop", "b:1.5"], "0 <= P <= 1"),
        ([*BASE, "--drop", "b"], "SENDER:P"),
        ([*BASE, "--exit-at-round", "-2"], ">= 0"),
        ([*BASE, "--lockstep"], "--lockstep needs --period-ms"),
        ([*BASE, "--bogus"], "unrecognized"),
    ],
)
def test_bad_flags(args: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_args(args)


def _help_options(text: str) -> set[str]:
    """The option strings of argparse's option list (``  -l ENDPOINT, --listen ENDPOINT``
    rows, two spaces in), whole: not the flags the help text mentions in prose."""
    found: set[str] = set()
    for line in text.splitlines():
        if not line.startswith("  -"):
            continue
        for item in line.strip().split("  ")[0].split(", "):
            found.add(item.split()[0])
    return found


def test_help_lists_every_flag() -> None:
    """Every field of AgentConfig is an option of ``--help``, by its whole option string
    (a substring test would take --run-id for --id)."""
    out = _agent("--help")
    assert out.returncode == 0
    listed = _help_options(out.stdout)
    want = {"--robot-config", "-h", "--help"}
    for f in fields(AgentConfig):
        flag = "--" + f.name.replace("_", "-")
        want.add(flag)
        if f.metadata["kind"].boolean:
            want.add("--no-" + flag[2:])
        if f.metadata["short"]:
            want.add(f.metadata["short"])
    assert len(want) > 35  # every option of the config, not a handful
    assert sorted(want - listed) == [], "options missing from --help"
    assert sorted(listed - want) == [], "options in --help that AgentConfig does not declare"


def _bad_weights(tmp_path: Path, good: Path) -> dict[str, tuple[Path, str]]:
    data = good.read_bytes()
    files = {
        "missing": (tmp_path / "nope.l2w", "cannot read"),
        "truncated": (tmp_path / "trunc.l2w", "truncated"),
        "foreign": (tmp_path / "foreign.l2w", "not a weights file"),
        "corrupt": (tmp_path / "corrupt.l2w", "checksum"),
    }
    files["truncated"][0].write_bytes(data[: len(data) // 2])
    files["foreign"][0].write_bytes(b"PK\x03\x04" + data[4:])
    flipped = bytearray(data)
    flipped[-1] ^= 0xFF
    files["corrupt"][0].write_bytes(bytes(flipped))
    return files


def test_bad_weights_stop_the_robot_before_joining(tmp_path: Path, make_weights) -> None:
    for name, (path, message) in _bad_weights(tmp_path, make_weights(2)).items():
        log = tmp_path / f"{name}.jsonl"
        out = _agent("--id", "a", "--neighbors", "b", "--weights", str(path), "--run-id", "r",
                     "--log", str(log), "-l", "tcp/127.0.0.1:9")  # fmt: skip
        assert out.returncode == 2, (name, out.stderr)
        assert out.stderr.count("\n") == 1 and message in out.stderr, (name, out.stderr)
        assert out.stderr.startswith("gnn-agent: error: ")
        assert not log.exists(), "a log means the robot went on"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--exit-at-round", "2", "--agree-rounds", "0"], "past the last round"),
        (["--exit-at-round", "7", "--agree-rounds", "5"], "past the last round"),
        (["--agree-rounds", "-1"], "--agree-rounds"),
        (["--neighbors", "a"], "itself"),
        (["--log", "/proc/nope/x.jsonl"], "cannot open log"),
        (["-e", "not-an-endpoint"], "zenoh settings"),
        (["--ready-timeout-s", "soon"], "invalid float"),
    ],
)
def test_bad_flags_exit_2_with_one_line(tmp_path: Path, make_weights, extra, message) -> None:
    args = ["--id", "a", "--neighbors", "b", "--weights", str(make_weights(2)), "--run-id", "r"]
    out = _agent(*args, "--log", str(tmp_path / "a.jsonl"), *extra)
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and message in out.stderr, out.stderr


def test_every_option_round_trips_through_to_argv() -> None:
    """AgentConfig.to_argv is the one writer of an agent's command line: every field, at a
    value other than its default, comes back equal from parse_args."""
    from dataclasses import fields, replace

    cfg = AgentConfig(
        id="a",
        neighbors=("b", "c"),
        weights="w.l2w",
        run_id="r1",
        log="a.jsonl",
        mode="client",
        listen=("tcp/127.0.0.1:7001",),
        connect=("tcp/127.0.0.1:7002", "tcp/127.0.0.1:7003"),
        config="z.json5",
        multicast_scouting=True,
        lease_ms=3000,
        reliability="best_effort",
        round_timeout_ms=123.456789,
        period_ms=0.1 + 0.2,  # a float whose shortest repr has 17 digits
        lockstep=True,
        ready_timeout_s=7.5,
        autostart=True,
        parent_pid=4242,
        team_size=12,
        agree_rounds=17,
        progress_every=4,
        exit_at_round=3,
        stop_at_round=2,
        delay_ms=DelayRule(12.5, 1, 4),
        delay_jitter_ms=2.25,
        drop=(DropRule("b", 0.3, 1, 2), DropRule("c", 1.0, 0, None)),
        seed=99,
    )
    # the classical estimator takes no weights file: its options round-trip on their own
    # ... and so do the TLS options (they need tls/ endpoints)
    classical = replace(
        cfg,
        weights="",
        estimator="classical",
        rounds=250,
        listen=("tls/127.0.0.1:7001",),
        connect=("tls/127.0.0.1:7002",),
        tls_ca="ca.pem",
        tls_cert="a.pem",
        tls_key="a.key",
        links="links.json",
    )
    # ... and a robot that acts (a start and a goal below zero: written --flag=VALUE)
    acting = replace(
        classical, links=None, tls_ca=None, tls_cert=None, tls_key=None, listen=(),
        connect=(), controller="learned", policy="p.l2w", start=(-0.5, 1.25), goal=(2.0, -3.0),
        range=0.75, speed_max=0.125, period_ms=100.0,
    )  # fmt: skip
    default = AgentConfig()
    changed = [
        f.name
        for f in fields(cfg)
        if all(getattr(c, f.name) == getattr(default, f.name) for c in (cfg, classical, acting))
    ]
    assert changed == [], f"set every option in this test: {changed}"
    assert parse_args(cfg.to_argv()) == cfg
    assert parse_args(classical.to_argv()) == classical
    assert parse_args(acting.to_argv()) == acting
    assert "--weights" not in classical.to_argv()
    minimal = AgentConfig(id="a", neighbors=(), weights="w.l2w", run_id="r1")
    assert parse_args(minimal.to_argv()) == minimal
    assert minimal.to_argv() == [
        "--id",
        "a",
        "--neighbors",
        "",
        "--weights",
        "w.l2w",
        "--run-id",
        "r1",
    ]


def test_a_team_size_model_without_team_size_exits_2_in_one_line(make_weights) -> None:
    weights = make_weights(2, features=("one", "degree", "log_size"), aggregation="mean")
    args = ["--id", "a", "--neighbors", "b", "--weights", str(weights), "--run-id", "r1"]
    res = _agent(*args)
    assert res.returncode == 2 and "--team-size" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    res = _agent(*args, "--team-size", "1")  # smaller than me and my neighbour
    assert res.returncode == 2 and "smaller than me" in res.stderr
