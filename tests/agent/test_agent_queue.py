"""What a flood can make a robot hold between zenoh and its main thread (issue 12, point 4):
at most link.MAX_QUEUED states and link.MAX_QUEUED_BYTES bytes; the rest is dropped
on arrival and counted (``overflow``), oversized payloads before they are copied."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent import keys, link, runtime, wire
from agent.config import parse_args
from agent.log import JsonLog


class Payload:
    """A zenoh ZBytes stand-in: its length is known without a copy."""

    def __init__(self, data: bytes) -> None:
        self.data, self.copies = data, 0

    def __len__(self) -> int:
        return len(self.data)

    def to_bytes(self) -> bytes:
        self.copies += 1
        return self.data


class Sample:
    def __init__(self, data: bytes) -> None:
        self.key_expr = keys.state("t", "0")
        self.payload = Payload(data)


@pytest.fixture
def robot(tmp_path: Path) -> runtime.Robot:
    argv = ["--id", "1", "--neighbors", "0,2", "--estimator", "classical", "--run-id", "t"]
    cfg = parse_args([*argv, "--log", str(tmp_path / "1.jsonl")])
    return runtime.Robot(cfg, None, JsonLog(cfg.log), None)


def test_the_queue_holds_at_most_max_queued_bytes(robot: runtime.Robot) -> None:
    size = wire.MAX_MESSAGE_BYTES  # the largest payload that is queued at all
    fits = link.MAX_QUEUED_BYTES // size
    assert 0 < fits < link.MAX_QUEUED  # the bytes bound is the one that acts here
    for _ in range(fits + 5):
        robot.link.on_state(Sample(b"\x01" * size))
    assert robot.link.events.qsize() == fits and robot.link.overflow == 5
    # the main thread takes one: room for exactly one more
    robot._handle(robot.link.events.get_nowait())
    robot.link.on_state(Sample(b"\x01" * size))
    robot.link.on_state(Sample(b"\x01" * size))
    assert robot.link.events.qsize() == fits and robot.link.overflow == 6


def test_the_queue_holds_at_most_max_queued_states(robot: runtime.Robot) -> None:
    for _ in range(link.MAX_QUEUED + 3):
        robot.link.on_state(Sample(b"\x01" * 16))
    assert robot.link.events.qsize() == link.MAX_QUEUED and robot.link.overflow == 3


def test_an_oversized_payload_is_dropped_before_it_is_copied(robot: runtime.Robot) -> None:
    sample = Sample(b"\x00" * (wire.MAX_MESSAGE_BYTES + 1))
    robot.link.on_state(sample)
    assert (
        robot.link.oversized == 1 and robot.link.events.qsize() == 0 and sample.payload.copies == 0
    )


class Channel:
    """zenoh's channel stand-in: gives these samples, then raises as a closed channel does."""

    def __init__(self, *samples: object) -> None:
        self.samples = list(samples)

    def recv(self) -> object:
        if not self.samples:
            raise RuntimeError("channel is empty and closed")
        return self.samples.pop(0)


def test_the_reader_survives_a_bad_sample_and_ends_with_the_channel(
    robot: runtime.Robot, capsys: pytest.CaptureFixture[str]
) -> None:
    robot.link.read_states(Channel(object(), Sample(b"\x01" * 8)))  # returns: the channel closed
    assert robot.link.events.qsize() == 1  # the good sample after the bad one got through
    assert "state reader" in capsys.readouterr().err
