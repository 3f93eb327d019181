"""The agent's flags: taken only as written (no abbreviations), a did-you-mean for a near
miss, durations bounded and the lease at least one that works; one line, exit 2."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from agent.config import DURATION, MIN_LEASE_MS, TIMEOUT, AgentConfig, ConfigError, parse_args

BASE = ["--id", "1", "--neighbors", "2", "--run-id", "r", "--weights", "w.l2w"]


@pytest.mark.parametrize(
    ("flags", "hint"),
    [
        (["--lease", "500"], "--lease-ms"),
        (["--round-timeout", "300"], "--round-timeout-ms"),
        (["--neighbours", "2"], "--neighbors"),
        (["--autostar"], "--autostart"),
    ],
)
def test_an_abbreviation_is_refused_with_a_hint(flags: list[str], hint: str) -> None:
    with pytest.raises(ConfigError, match=f"did you mean {hint}\\?"):
        parse_args([*BASE, *flags])


@pytest.mark.parametrize(
    "flags",
    [
        ["--round-timeout-ms", "1e308"],
        ["--period-ms", "1e308"],
        ["--ready-timeout-s", "1e12"],
        ["--round-timeout-ms", "inf"],
    ],
)
def test_a_duration_past_a_day_is_refused(flags: list[str]) -> None:
    with pytest.raises(ConfigError, match=f"{flags[0]} must be .* at most .* \\(a day\\)"):
        parse_args([*BASE, *flags])


def test_a_lease_too_short_to_work_is_refused() -> None:
    with pytest.raises(ConfigError, match="--lease-ms must be an integer in 100"):
        parse_args([*BASE, "--lease-ms", str(MIN_LEASE_MS - 1)])
    assert parse_args([*BASE, "--lease-ms", str(MIN_LEASE_MS)]).lease_ms == MIN_LEASE_MS


def test_the_agent_cli_refuses_an_abbreviation_in_one_line_exit_2() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "agent", *BASE, "--seed", "1", "--lease", "500"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "gnn-agent: error: unrecognized arguments: --lease 500 (did you mean --lease-ms?)"
    ]


def test_every_duration_flag_is_bounded() -> None:
    """A field named ..._ms or ..._s is a duration (at most a day), but the lease (its own
    range) and the delay fault's values (orchestrator/faults.py bounds them)."""
    for f in dataclasses.fields(AgentConfig):
        if f.name.endswith(("_ms", "_s")) and f.name not in (
            "lease_ms",
            "delay_ms",
            "delay_jitter_ms",
        ):
            assert f.metadata["kind"] in (DURATION, TIMEOUT), f.name
