"""The run record: the published JSON Schema, the one reader, `--json`, the degraded status."""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from conftest import REPO, cli
from summary_check import SCHEMA_FILE, check_summary, validator

from orchestrator.options import AUTO
from orchestrator.results.summary import (
    EXIT_STATUS,
    SCHEMA_ID,
    SUMMARY_VERSION,
    RunSummary,
    SummaryError,
    from_dict,
    json_schema,
    load_summary,
    schema_text,
)
from orchestrator.testing import TeamFactory

SAMPLE = Path(__file__).resolve().parent / "fixtures" / "summary-line3-kill.json"
DOC = REPO / "docs" / "orchestrator.md"


def test_the_published_schema_is_the_records_schema_versioned_by_name_and_id() -> None:
    assert SCHEMA_FILE.name == f"summary-v{SUMMARY_VERSION}.schema.json"
    assert SCHEMA_FILE.read_text() == schema_text()  # else: python scripts/summary_schema.py
    assert json.loads(SCHEMA_FILE.read_text())["$id"] == SCHEMA_ID
    assert SCHEMA_ID.endswith(f":v{SUMMARY_VERSION}")


@pytest.mark.parametrize(
    "change",
    [
        lambda d: d.pop("mae"),  # a missing field
        lambda d: d.__setitem__("maee", d.pop("mae")),  # a renamed one
        lambda d: d["robots"]["0"].__setitem__("estimat", d["robots"]["0"].pop("estimate")),
        lambda d: d["timings"].pop("total_s"),
        lambda d: d.__setitem__("status", "fine"),  # not a run status
        lambda d: d["robots"]["0"].__setitem__("rounds_completed", "4"),  # a wrong type
        lambda d: d["faults"][0].pop("fired"),  # a fault entry without what fired
    ],
)
def test_the_schema_and_the_reader_refuse_a_missing_renamed_or_mistyped_field(
    change: Any, tmp_path: Path
) -> None:
    data = json.loads(SAMPLE.read_text())
    validator().validate(data)  # the sample itself is valid
    change(data)
    with pytest.raises(jsonschema.ValidationError):
        validator().validate(data)
    bad = tmp_path / "bad" / "summary.json"
    bad.parent.mkdir()
    bad.write_text(json.dumps(data))
    with pytest.raises(SummaryError, match=str(bad)):
        load_summary(bad)
    bad.unlink()  # not a run's summary: the autouse check must not read it


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["timings"].__setitem__("extra", 1), "summary.timings: unknown key(s) extra"),
        (lambda d: d["timings"].pop("total_s"), "summary.timings: missing key(s) total_s"),
        (lambda d: d.__setitem__("timings", []), "summary.timings: not an object"),
        (lambda d: d.__setitem__("mae", None), None),  # an optional field may be null
        (lambda d: d.__setitem__("mae", True), "summary.mae: True is not a float"),
        (lambda d: d.__setitem__("mae", 1), None),  # an int is a number
        (lambda d: d.__setitem__("estimated", 1.5), "summary.estimated: 1.5 is not a int"),
        (lambda d: d.__setitem__("estimated", 3.0), None),  # an integer to the schema too
        (lambda d: d.__setitem__("run_dir", 3), "summary.run_dir: not a string"),
        (lambda d: d.__setitem__("leftover_pids", {}), "summary.leftover_pids: not a list"),
        (lambda d: d["leftover_pids"].append("7"), "summary.leftover_pids[0]: '7' is not a int"),
        (
            lambda d: d["interval"].__setitem__("agreed", [0.1]),
            "summary.interval.agreed: not 2 values",
        ),
        (lambda d: d.__setitem__("dropped", []), "summary.dropped: not an object"),
        (
            lambda d: d["dropped"].__setitem__("stale", "3"),
            "summary.dropped.stale: '3' is not a int",
        ),
        (lambda d: d.__setitem__("status", "fine"), "summary.status: 'fine' is not one of ok, "),
    ],
)
def test_the_reader_names_the_field_it_refuses_and_why(change: Any, message: str | None) -> None:
    """Each kind of type the reader walks (a record, an optional, a literal, a list of any
    length or of a fixed one, a dict, a path, a plain value) refuses a wrong value by its place."""
    data = json.loads(SAMPLE.read_text())
    change(data)
    if message is None:
        validator().validate(data)
        from_dict(data)
        return
    with pytest.raises(jsonschema.ValidationError):
        validator().validate(data)
    with pytest.raises(SummaryError, match="^" + re.escape(message)):
        from_dict(data)


def test_the_reader_refuses_another_version(tmp_path: Path) -> None:
    data = json.loads(SAMPLE.read_text())
    data["version"] = 3
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    with pytest.raises(SummaryError, match="version 3; this reader reads 4"):
        load_summary(path)


def _names(schema: dict[str, Any]) -> set[str]:
    """Every property name of the schema, at every depth."""
    out: set[str] = set()
    for key, sub in (schema.get("properties") or {}).items():
        out.add(key)
        out |= _names(sub)
    for key in ("items", "additionalProperties"):
        if isinstance(schema.get(key), dict):
            out |= _names(schema[key])
    for sub in schema.get("anyOf") or []:
        out |= _names(sub)
    return out


def test_every_summary_field_is_in_the_docs_field_list() -> None:
    text = DOC.read_text()
    start = text.index('`summary.json` (`"format": "gnnl2-run-summary"`')
    section = text[start : text.index("\n## ", start)]
    assert f"version {SUMMARY_VERSION}" in section[:200]
    named = set(re.findall(r"`([a-z_0-9]+)`", section))
    # `options` holds every RunOptions field: the doc's table of run options names each one
    # by its flag (tests/orchestrator/test_orch_options.py checks that table), not this list
    schema = json_schema()
    options = schema["properties"]["options"]
    options = schema["$defs"][options["$ref"].rsplit("/", 1)[1]] if "$ref" in options else options
    keep = set(options["properties"]) & {"router", "weights", "lease_ms", "round_timeout_ms"}
    every = _names({**schema, "properties": {**schema["properties"], "options": {}}}) | keep
    missing = sorted(every - named)
    assert not missing, f"docs/orchestrator.md's summary fields lack {missing}"


def test_exit_statuses_are_documented() -> None:
    text = DOC.read_text()
    for status, code in EXIT_STATUS.items():
        assert f"`{status}` {code}" in text


def test_json_prints_the_final_record_the_same_bytes_as_the_file(
    tmp_path: Path, weights4: Path
) -> None:
    pytest.importorskip("matplotlib")
    runs = tmp_path / "runs"
    out = cli(
        "run", "topologies/ring10.json", "--weights", str(weights4), "--runs-dir", str(runs),
        "--run-id", "j", "--agree-rounds", "0", "--insecure", "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    path = runs / "j" / "summary.json"
    assert out.stdout == path.read_text()
    summary = check_summary(path)
    assert summary.picture == str(runs / "j" / "topology.png") and Path(summary.picture).exists()


def test_a_period_shorter_than_a_round_is_warned_and_ends_degraded(
    tmp_path: Path, weights4: Path
) -> None:
    """A 1 ms period on 10 robots (a round takes about 8 ms here): warned before spawning,
    states missed, status degraded (exit 5) with a `missed` warning naming the counts."""
    runs = tmp_path / "runs"
    out = cli(
        "run", "topologies/rgg10.json", "--weights", str(weights4), "--runs-dir", str(runs),
        "--run-id", "p", "--period-ms", "1", "--agree-rounds", "20", "--insecure",
        "--round-timeout-ms", "500",
    )  # fmt: skip
    assert "warning: --period-ms 1 is shorter than a round of 10 robots" in out.stderr
    summary = check_summary(runs / "p" / "summary.json")
    kinds = [w.kind for w in summary.warnings]
    assert kinds[0] == "period" and "missed" in kinds, out.stdout
    late = sum(r.late for r in summary.robots.values())
    by = sum(1 for r in summary.robots.values() if r.late)
    assert late > 0
    missed = next(w for w in summary.warnings if w.kind == "missed")
    assert missed.message.startswith(f"{late} of ") and f"missed by {by} of 10 robots" in (
        missed.message
    )
    assert missed.message.endswith("use a longer --period-ms (40)")
    assert summary.status == "degraded" and out.returncode == EXIT_STATUS["degraded"] == 5
    assert "status: degraded" in out.stdout


@pytest.mark.slow
def test_flood_classical_and_fault_runs_write_valid_records(team: TeamFactory) -> None:
    """Real summaries of the three estimators, one with every agent-side fault kind, each
    valid against the schema and read back to the same bytes (check_summary)."""
    flood = team("topologies/ring10.json", estimator="flood", weights=AUTO).run(picture=False)
    classical = team(
        "topologies/ring10.json", estimator="classical", weights=AUTO, rounds=10, agree_rounds=20
    )
    faults = (
        team("topologies/rgg10.json", round_timeout_ms=500)
        .kill(3, at_round=2)
        .stall(5, ms=300, at_round=1)
        .delay(7, ms=5)
        .drop(0.2, link=(0, 2))
        .partition([["8", "9"]], from_round=1, until_round=3)
    )
    runs = [flood, classical.run(picture=False), faults.run(picture=False)]
    records = [check_summary(s.run_dir / "summary.json") for s in runs]
    assert [r.estimator.name for r in records] == ["flood", "classical", "gnn"]
    assert all(isinstance(r.closed, bool) for r in records[0].robots.values())
    assert all(r.closed is None for r in records[1].robots.values())
    assert len(records[1].by_round.round) > 1
    assert [f["kind"] for f in records[2].faults] == ["kill", "stall", "delay", "drop", "partition"]
    assert records[2].robot(3).status == "killed" and records[2].status == "ok"
    assert records == runs  # what the API returned is what the file holds
    for r in records:
        _totals_are_the_robots(r)
    assert sum(records[2].dropped.values()) > 0  # the fault run's robots dropped states
    assert records[1].agreement.mae is not None  # the classical robots agreed


def _totals_are_the_robots(r: RunSummary) -> None:
    """The run's totals, read back from the file, are what its robots' entries add up to."""
    robots = list(r.robots.values())
    dropped: Counter[str] = Counter()
    for rob in robots:
        dropped.update(rob.dropped)
    assert r.dropped == dict(dropped)
    errors = [abs(x.error) for x in robots if x.error is not None]
    assert r.mae == pytest.approx(sum(errors) / len(errors))
    agreed = [abs(x.agreed_error) for x in robots if x.agreed_error is not None]
    assert r.agreement.mae == (pytest.approx(sum(agreed) / len(agreed)) if agreed else None)
    assert r.estimated == sum(x.estimate is not None for x in robots)
    lost = tuple(rid for rid, x in r.robots.items() if x.status != "done")
    assert r.surviving.lost == lost
    # no cut is on at the end of these runs: the survivors are connected when one group
    assert r.surviving.connected == (len(r.scored_against.groups) == 1)
