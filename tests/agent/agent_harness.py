"""Helpers for agent tests: real agent processes, a router standing in for the orchestrator.

Integration tests run real ``python -m agent`` processes on real Zenoh sessions on loopback
with free ports; they wait on conditions with generous deadlines (the machine is loaded) and
end every process they started, by PID, even when the test fails.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent import keys, wire
from orchestrator import testing

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 90.0  # generous: a training job may be using both cores

# a fixed connected 10-robot topology with degrees 2..4
TEN_EDGES = [
    (0, 1), (0, 2), (1, 2), (1, 3), (2, 4), (3, 4), (3, 5), (4, 6),
    (5, 6), (5, 7), (6, 8), (7, 8), (7, 9), (8, 9), (2, 5),
]  # fmt: skip


#: orchestrator.testing.poll_for with the agent tests' generous deadline
poll_for = functools.partial(testing.poll_for, timeout=WAIT_S)


def free_ports(n: int) -> list[int]:
    """``n`` distinct free TCP ports on 127.0.0.1 (bound to port 0, then released)."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def read_log(path: Path) -> list[dict[str, Any]]:
    """Every record of a robot log; fails if any line is not complete JSON."""
    if not path.exists():
        return []
    text = path.read_text()
    assert text == "" or text.endswith("\n"), f"{path.name}: last line is incomplete"
    return [json.loads(line) for line in text.splitlines()]


def last_record(path: Path, kind: str) -> dict[str, Any] | None:
    recs = [r for r in read_log(path) if r["type"] == kind]
    return recs[-1] if recs else None


def torch_estimates(weights: Path, n: int, edges: Sequence[tuple[int, int]]) -> np.ndarray:
    """The batched torch model on one graph: per-robot estimates (or the one global value)."""
    import torch

    from trainer.export import model_from_weights

    adj = torch.zeros(1, n, n)
    for u, v in edges:
        adj[0, u, v] = adj[0, v, u] = 1.0
    with torch.no_grad():
        return model_from_weights(weights)(adj)[0].double().numpy()


@dataclass
class Robot:
    """One agent process and its files."""

    id: str
    proc: subprocess.Popen[bytes]
    log: Path
    stderr: Path

    def records(self) -> list[dict[str, Any]]:
        return read_log(self.log)

    def has(self, kind: str, **match: Any) -> dict[str, Any] | None:
        for r in self.records():
            if r["type"] == kind and all(r.get(k) == v for k, v in match.items()):
                return r
        return None

    def final(self) -> dict[str, Any]:
        rec = last_record(self.log, "final")
        assert rec is not None, f"{self.id}: no final record; stderr: {self.stderr.read_text()}"
        return rec

    def wait_exit(self, timeout: float = WAIT_S) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"robot {self.id} did not exit within {timeout:.0f} s; {self.tail()}")

    def tail(self, n: int = 4) -> str:
        """The last records of its log and the end of its stderr, for a failure's message."""
        lines = self.log.read_text().splitlines()[-n:] if self.log.exists() else []
        err = self.stderr.read_text()[-400:] if self.stderr.exists() else ""
        return f"last records: {lines}; stderr: {err!r}"


@dataclass
class AgentHarness:
    """Hand-started agents (no orchestrator) for a topology; every process is SIGKILLed by
    PID at teardown."""

    root: Path
    run_id: str
    robots: dict[str, Robot] = field(default_factory=dict)

    def spawn(self, rid: str, args: Sequence[str]) -> Robot:
        log, err = self.root / f"{rid}.jsonl", self.root / f"{rid}.stderr"
        argv = [sys.executable, "-m", "agent", "--id", rid, "--run-id", self.run_id]
        argv += ["--log", str(log), *args]
        with open(err, "wb") as fh:
            proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=fh, cwd=REPO)
        robot = Robot(rid, proc, log, err)
        self.robots[rid] = robot
        return robot

    def spawn_graph(
        self,
        n: int,
        edges: Sequence[tuple[int, int]],
        weights: Path,
        common: Sequence[str] = (),
        extra: dict[int, Sequence[str]] | None = None,
        router: str | None = None,
    ) -> list[Robot]:
        """Robots ``r0..r{n-1}``; on each edge (u, v), u < v, robot u dials robot v."""
        ports = free_ports(n)
        near: dict[int, list[int]] = {i: [] for i in range(n)}
        for u, v in edges:
            near[u].append(v)
            near[v].append(u)
        out = []
        for i in range(n):
            args = ["--neighbors", ",".join(f"r{j}" for j in sorted(near[i]))]
            args += ["--weights", str(weights), "-l", endpoint(ports[i])]
            for j in sorted(near[i]):
                if j > i:
                    args += ["-e", endpoint(ports[j])]
            if router:
                args += ["-e", router]
            args += [*common, *(extra or {}).get(i, ())]
            out.append(self.spawn(f"r{i}", args))
        return out

    def wait_all(self, timeout: float = WAIT_S) -> dict[str, int]:
        deadline = time.monotonic() + timeout
        codes: dict[str, int] = {}
        for rid, r in self.robots.items():
            try:
                codes[rid] = r.proc.wait(max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                stuck = [
                    f"{q.id}: {q.tail()}" for q in self.robots.values() if q.proc.poll() is None
                ]
                pytest.fail(f"robots did not exit within {timeout:.0f} s: " + " | ".join(stuck))
        return codes

    def kill_all(self) -> None:
        for r in self.robots.values():
            if r.proc.poll() is None:
                os.kill(r.proc.pid, signal.SIGKILL)
            try:
                r.proc.wait(30)
            except subprocess.TimeoutExpired:
                pass


class Router:
    """A router session in the test process, standing in for the orchestrator."""

    def __init__(self, run_id: str, port: int) -> None:
        import zenoh

        self.run_id, self.endpoint = run_id, endpoint(port)
        conf = zenoh.Config()
        for key, value in (
            ("mode", "router"),
            ("listen/endpoints", [self.endpoint]),
            ("scouting/multicast/enabled", False),
            ("scouting/delay", 0),
            ("transport/link/tx/lease", 1000),
            ("transport/link/tx/keep_alive", 4),
        ):
            conf.insert_json5(key, json.dumps(value))
        self._zenoh = zenoh
        self._lock = threading.Lock()
        self.tokens: set[str] = set()
        self.results: dict[str, wire.Result] = {}
        self.session = zenoh.open(conf)
        self._handles = [
            self.session.liveliness().declare_subscriber(
                keys.everything(run_id), self._on_token, history=True
            ),
            self.session.declare_subscriber(keys.all_of(run_id, "result"), self._on_result),
        ]

    def _on_token(self, sample: Any) -> None:
        with self._lock:
            key = str(sample.key_expr)
            if sample.kind == self._zenoh.SampleKind.PUT:
                self.tokens.add(key)
            else:
                self.tokens.discard(key)

    def _on_result(self, sample: Any) -> None:
        msg = wire.decode(sample.payload.to_bytes(), run=self.run_id, key=str(sample.key_expr))
        assert isinstance(msg, wire.Result)
        with self._lock:
            self.results[msg.sender] = msg

    def has_token(self, key: str) -> bool:
        with self._lock:
            return key in self.tokens

    def all_ready(self, ids: Sequence[str]) -> bool:
        return all(self.has_token(keys.ready(self.run_id, r)) for r in ids)

    def start(self) -> None:
        self._handles.append(self.session.liveliness().declare_token(keys.start(self.run_id)))

    def put(self, key: str, payload: bytes) -> None:
        # BLOCK, not zenoh's default DROP: right after a 64 KiB put the queue can be full, and
        # a dropped put would make a test that counts every message flaky
        import zenoh

        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def close(self) -> None:
        self._handles.clear()
        self.session.close()
