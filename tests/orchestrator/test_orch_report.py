"""Reading robot logs back, classifying robots and runs, the printed table."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from summary_check import check_summary

from agent.keys import ID_PATTERN
from orchestrator.results.report import classify, format_report, log_stats, read_log, run_status
from orchestrator.results.summary import RunWarning, load_summary
from orchestrator.rundir import new_run_id

RECORDS = [
    {"type": "start", "time": 1.0},
    {"type": "ready", "time": 1.1},
    {
        "type": "round",
        "round": 0,
        "duration_ms": 2.0,
        "heard": ["a"],
        "missing": ["b"],
        "late": ["b"],
        "dead": [],
        "dropped": {"injected": 1},
    },
    {
        "type": "round",
        "round": 1,
        "duration_ms": 4.0,
        "heard": [],
        "missing": ["a", "b"],
        "late": ["a"],
        "dead": ["b"],
        "dropped": {"injected": 2, "forged": 1},
    },
    {"type": "fault", "round": 2, "fault": "exit", "time": 1.3},
]


def test_a_torn_last_line_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    text = "\n".join(json.dumps(r) for r in RECORDS)
    path.write_text(text + '\n{"type": "round", "rou')
    assert read_log(path) == RECORDS
    assert read_log(tmp_path / "absent.jsonl") == []


def test_log_stats_of_a_killed_robot_sum_the_per_round_counts() -> None:
    s = log_stats(RECORDS)
    assert s.rounds_completed == 2 and s.missing == 3 and s.late == 2 and s.dead == ["b"]
    assert s.dropped == {"injected": 3, "forged": 1} and s.round_ms == [2.0, 4.0]
    assert s.final is None and s.faults[0]["fault"] == "exit" and s.ready_time == 1.1


def test_the_final_record_has_the_last_word() -> None:
    final = {"type": "final", "status": "done", "rounds_completed": 4, "dropped": {"stale": 5}}
    s = log_stats([*RECORDS[:4], final])
    assert s.rounds_completed == 4 and s.dropped == {"stale": 5} and s.final == final


@pytest.mark.parametrize(
    ("kw", "want"),
    [
        ({"finished": True}, "done"),
        ({"doomed": True, "returncode": -9}, "killed"),
        ({"returncode": -9}, "crashed"),
        ({"ready": False, "stopped_by": "SIGINT"}, "not-ready"),
        ({"ready": False, "stopped_by": "SIGINT", "interrupted": True}, "interrupted"),
        ({"ready": False, "interrupted": True}, "interrupted"),  # Ctrl-C before its spawn
        ({"stopped_by": "SIGINT", "interrupted": True}, "interrupted"),
        ({"stopped_by": "SIGTERM", "timed_out": True}, "timeout"),
        ({"stopped_by": "SIGINT"}, "stopped"),
        ({"returncode": 1}, "crashed"),
    ],
)
def test_classify(kw: dict, want: str) -> None:
    base = {
        "finished": False,
        "doomed": False,
        "ready": True,
        "returncode": None,
        "stopped_by": None,
        "interrupted": False,
        "timed_out": False,
    }
    assert classify(**{**base, **kw}) == want


def test_run_status() -> None:
    flags = {"interrupted": False, "started": True, "timed_out": False}
    assert run_status({"a": "done", "b": "killed"}, {"b"}, **flags) == "ok"
    assert run_status({"a": "killed", "b": "done"}, {"b"}, **flags) == "failed"
    assert run_status({"a": "crashed"}, set(), **flags) == "failed"
    assert run_status({"a": "done"}, set(), **{**flags, "started": False}) == "not-ready"
    assert run_status({"a": "done"}, set(), **{**flags, "timed_out": True}) == "timeout"
    assert run_status({"a": "done"}, set(), **{**flags, "interrupted": True}) == "interrupted"


SAMPLE = Path(__file__).resolve().parent / "fixtures" / "summary-line3-kill.json"


def test_format_report_shows_lost_robots_and_the_surviving_truth() -> None:
    summary = check_summary(SAMPLE)  # a v4 summary of a 3-robot line with robot 1 killed
    text = format_report(summary)
    assert "1              -          -        -        -       2        0  killed" in text
    assert "rel_err" in text.splitlines()[1]
    assert "0         0.9000    +0.9000        -   0.0000       4        0  done" in text
    assert (
        "scored against each robot's group (robot(s) 1 lost): 1 group(s), 1 robots 0.0000" in text
    )
    assert "robot 1 exit (agent hook) round 2 t = 0.010 s" in text and "lost: 1" in text


def test_the_report_words_keys_and_explains_stale() -> None:
    text = format_report(load_summary(SAMPLE))
    assert "credentials made in 0.05 s, 11 private keys deleted)" in text
    assert "dropped messages: stale 3 (stale: arrived after the robot had moved past its round" in (
        text
    )
    kept = replace(
        load_summary(SAMPLE), security=replace(load_summary(SAMPLE).security, keys_kept=True)
    )
    assert "private keys kept)" in format_report(kept)


def test_the_report_gives_the_proven_bound_and_says_when_the_interval_was_cut() -> None:
    summary = load_summary(SAMPLE)
    one = replace(summary.scored_against.groups[0], upper_bound=0.25)
    bounded = replace(
        summary,
        scored_against=replace(summary.scored_against, groups=(one,), why=None),
        agreement=replace(summary.agreement, robots=1, estimate=0.2, interval=(0.1, 0.25)),
        interval=replace(summary.interval, agreed=(0.1, 0.25), cut_at_bound=True),
    )
    text = format_report(bounded)
    assert "(proven upper bound from hop levels and degrees 0.2500)" in text
    assert "90 % interval [0.1000, 0.2500] (cut at the proven bound)" in text
    uncut = replace(bounded, interval=replace(bounded.interval, cut_at_bound=False))
    assert "cut at the proven bound" not in format_report(uncut)
    flood = replace(bounded, estimator=replace(summary.estimator, name="flood"))
    assert "proven upper bound" not in format_report(flood)  # the flood is exact


def test_a_summary_written_before_the_bound_and_the_cut_still_reads(tmp_path: Path) -> None:
    import json

    raw = json.loads(SAMPLE.read_text())
    del raw["interval"]["cut_at_bound"]
    for group in raw["scored_against"]["groups"]:
        del group["upper_bound"]
    old = tmp_path / "old-summary.json"  # not summary.json: written by no run of this version
    old.write_text(json.dumps(raw))
    summary = load_summary(old)
    assert summary.interval.cut_at_bound is False
    assert summary.scored_against.groups[0].upper_bound is None


def test_a_quiet_report_has_no_robot_table_but_every_summary_line() -> None:
    summary = load_summary(SAMPLE)
    warned = replace(summary, warnings=(RunWarning("missed", "9 states were missed", ()),))
    full, quiet = format_report(warned).splitlines(), format_report(warned, quiet=True).splitlines()
    table = [ln for ln in full if ln.startswith(("robot ", "0  ", "1  "))]
    assert len(table) == 3 and not set(table) & set(quiet)
    assert quiet == [ln for ln in full if ln not in table]
    assert "warning: 9 states were missed" in quiet and quiet[-1].startswith("status: ok")


def test_run_ids_are_valid_and_distinct() -> None:
    ids = {new_run_id("a name with spaces/and slashes" * 3) for _ in range(20)}
    assert len(ids) == 20 and all(ID_PATTERN.fullmatch(i) for i in ids)


def test_a_summary_written_before_the_hosts_option_still_reads() -> None:
    import json

    data = json.loads(SAMPLE.read_text())
    del data["options"]["hosts"]  # as every summary before --hosts
    from orchestrator.results.summary import from_dict

    assert from_dict(data).options.hosts is None
