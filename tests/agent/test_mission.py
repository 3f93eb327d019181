"""Mission files (agent/mission.py): the round trip, every bad file's one-line error, and the
generator (seeded; each kind does what it says under the goal controller)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.mission import Mission, MissionError, generate, load, straight_disconnects, write

GOOD: dict[str, Any] = {
    "format": "gnn-lambda2-mission", "version": 1, "name": "three", "range": 1.0, "speed": 0.2,
    "robots": [{"id": "a", "start": [0, 0], "goal": [5, 0]},
               {"id": "b", "start": [0.5, 0], "goal": [5.5, 0]},
               {"id": "c-2", "start": [0.5, 0.5], "goal": [5.5, 0.5]}],
}  # fmt: skip


def bad(**change: Any) -> dict[str, Any]:
    data = json.loads(json.dumps(GOOD))
    for key, value in change.items():
        if key.startswith("robot0_"):
            data["robots"][0][key[len("robot0_") :]] = value
        else:
            data[key] = value
    return data


def test_a_mission_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "m.json"
    path.write_text(json.dumps(GOOD))
    m = load(path)
    assert m.ids == ("a", "b", "c-2") and m.radius == 1.0 and m.speed == 0.2
    assert m.starts.shape == (3, 2) and np.allclose(m.goals[2], [5.5, 0.5])
    write(tmp_path / "again.json", m)
    assert load(tmp_path / "again.json") == m
    g = generate("split", 7, seed=2)
    write(path, g)
    assert load(path) == g


CASES = [
    ("not json", "not valid JSON"),
    (bad(format="gnnl2-topology"), "'format' must be"),
    (bad(version=2), "'version' must be 1"),
    (bad(version=True), "'version' must be 1"),
    (bad(range=0), "'range' must be a finite number > 0"),
    (bad(speed=-1), "'speed' must be a finite number > 0"),
    (bad(speed="fast"), "'speed' must be a finite number > 0"),
    (bad(robots=GOOD["robots"][:1]), "at least 2 robots"),
    (bad(extra=1), "unknown key"),
    (bad(robot0_colour="red"), "unknown key"),
    (bad(robot0_id="b"), "listed twice"),
    (bad(robot0_id="-x"), "bad id"),
    (bad(robot0_start=[0, 0, 0]), "start must be [x, y]"),
    (bad(robot0_goal=[1.0, float("inf")]), "goal must be [x, y]"),
    (bad(robot0_start=[5, 5]), "start formation is disconnected under the range 1"),
    (bad(name=3), "'name' must be a string"),
]


@pytest.mark.parametrize(("content", "message"), CASES)
def test_a_bad_file_is_one_line_naming_it(tmp_path: Path, content: Any, message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(MissionError) as err:
        load(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text


def test_a_missing_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="cannot read"):
        load(tmp_path / "none.json")


def test_the_generator_is_seeded() -> None:
    assert generate("spread", 8, seed=4) == generate("spread", 8, seed=4)
    assert generate("spread", 8, seed=4) != generate("spread", 8, seed=5)
    assert generate("march", 8, seed=4).radius == 2.5  # the default range
    custom = generate("march", 8, seed=4, radius=3.0, speed=0.5)
    assert (custom.radius, custom.speed) == (3.0, 0.5)


@pytest.mark.parametrize(("kind", "cuts"), [("spread", True), ("split", True), ("march", False)])
def test_each_kind_does_what_it_says_going_straight(kind: str, cuts: bool) -> None:
    m = generate(kind, 8, seed=1)
    assert isinstance(m, Mission) and len(m) == 8 and m.meta["straight_disconnects"] is cuts
    assert straight_disconnects(m) is cuts


def test_bad_generator_arguments_are_one_line() -> None:
    with pytest.raises(MissionError, match="--kind must be one of"):
        generate("scatter", 8)
    with pytest.raises(MissionError, match="--robots must be 2 to"):
        generate("spread", 1)
    with pytest.raises(MissionError, match="--speed must be"):
        generate("spread", 5, speed=0.0)
    with pytest.raises(MissionError, match="leaves the start cluster disconnected"):
        generate("spread", 5, radius=0.4)
