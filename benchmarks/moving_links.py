"""How a moving team's links change, measured: the first state over a new link under each
mechanism zenoh-python allows, and what motion costs per round against a static team.

    .venv/bin/python benchmarks/moving_links.py [--part zenoh|team|both] [--robots 10]
                                                [--rounds 40] [--period-ms 200] [--seed 1]

``zenoh`` (sessions in this process, loopback, tcp, the robots' settings of agent/transport.py):

- *gate* (agent/moving.py: every possible neighbour dialled when the session opens, the
  robot decides which links carry states): a new link is one that is already up, so its
  first state takes one put-to-callback trip; measured as half a ping-pong on a linked pair;
- *dial*: a peer that dials an endpoint nobody listens on yet (zenoh retries it with the
  robots' ``connect/retry``): from the moment the listener opens to the first state
  delivered, for a listener that appears 0.3, 1 and 3 s after the dialler opened;
- *client*: two clients of one router, the subscriber declared on an open session while
  the publisher puts every millisecond: from the declaration to the first state.

``team`` (real robots, `orchestrator.Team`): a connected unit-square random geometric team of
``--robots`` (range 0.45, seed ``--seed``), the flood estimator for ``--rounds`` rounds at
``--period-ms``, ``--repeats`` times three runs side by side: ``static`` (no motion: the
flood stops by itself once exact), ``still`` (``--motion rigid`` at rest: the links file and
the gate, links that never change, every round run) and ``moving`` (random waypoint at 0.1
units/s, no pause). Per run: the link changes, the links zenoh holds (every pair linked in
some round), the median time a round waits for its states (``duration_ms``) and in the rounds
where the robot gained a neighbour, and per robot-round the states received, heard and
dropped as ``off_link``, the bytes sent, the late states and the rounds logged.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402

from agent.transport import CONNECT_RETRY  # noqa: E402


def free_port() -> int:
    """A loopback port nobody listens on now (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _conf(mode: str, listen: list[str], connect: list[str]) -> zenoh.Config:
    conf = zenoh.Config()
    settings: dict[str, Any] = {
        "mode": mode,
        "scouting/multicast/enabled": False,
        "scouting/gossip/autoconnect": {"peer": ["router"]},
        "scouting/delay": 0,
        "connect/retry": CONNECT_RETRY,
        "listen/endpoints": listen,
        "connect/endpoints": connect,
    }
    for key, value in settings.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def _first(key: str, session: zenoh.Session, start: float) -> tuple[Any, threading.Event]:
    got: list[float] = []
    hit = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        if not got:
            got.append(time.monotonic() - start)
            hit.set()

    return (session.declare_subscriber(key, on), got), hit


def gate_trip(trips: int = 200) -> float:
    """Half the median ping-pong on a linked peer pair, in ms."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    with zenoh.open(_conf("peer", [ep], [])) as a, zenoh.open(_conf("peer", [], [ep])) as b:
        pong = threading.Event()
        b.declare_subscriber("bench/ping", lambda s: b.put("bench/pong", b"x"))
        a.declare_subscriber("bench/pong", lambda s: pong.set())
        time.sleep(0.5)  # matched (the robots use a liveliness barrier instead)
        times = []
        for _ in range(trips):
            pong.clear()
            t0 = time.perf_counter()
            a.put("bench/ping", b"x")
            if pong.wait(2.0):
                times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times) / 2


def dial_delay(after_s: float) -> float | None:
    """Seconds from a listener opening to the first state from a peer that has been dialling
    it for ``after_s`` s (None: none in 10 s)."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    with zenoh.open(_conf("peer", [], [ep])) as dialler:
        stop = threading.Event()

        def keep_putting() -> None:
            while not stop.is_set():
                dialler.put("bench/state", b"x")
                time.sleep(0.001)

        time.sleep(after_s)
        t0 = time.monotonic()
        with zenoh.open(_conf("peer", [ep], [])) as listener:
            (sub, got), hit = _first("bench/state", listener, t0)
            putter = threading.Thread(target=keep_putting, daemon=True)
            putter.start()
            hit.wait(10.0)
            stop.set()
            putter.join()
            del sub
            return got[0] if got else None


def client_delay() -> float | None:
    """Seconds from declaring a subscriber on an open client session to its first state."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    with (
        zenoh.open(_conf("router", [ep], [])),
        zenoh.open(_conf("client", [], [ep])) as pub,
        zenoh.open(_conf("client", [], [ep])) as sub,
    ):
        stop = threading.Event()

        def keep_putting() -> None:
            while not stop.is_set():
                pub.put("bench/state", b"x")
                time.sleep(0.001)

        putter = threading.Thread(target=keep_putting, daemon=True)
        putter.start()
        time.sleep(0.5)
        (handle, got), hit = _first("bench/state", sub, time.monotonic())
        hit.wait(10.0)
        stop.set()
        putter.join()
        del handle
        return got[0] if got else None


def part_zenoh() -> None:
    print("first state over a new link (loopback, tcp):")
    print(f"  gate (linked up front): {gate_trip():.3f} ms (half a ping-pong)")
    for after in (0.3, 1.0, 3.0):
        d = dial_delay(after)
        text = "none in 10 s" if d is None else f"{1e3 * d:.0f} ms"
        print(f"  dial (listener appears {after:g} s after the dialler): {text}")
    runs = [client_delay() for _ in range(5)]
    text = ", ".join("none" if d is None else f"{1e3 * d:.1f}" for d in runs)
    print(f"  client (subscriber declared on an open session, 5 runs): {text} ms")


def _records(summary: Any) -> list[list[dict]]:
    out = []
    for r in summary.to_dict()["robots"].values():
        lines = Path(r["log"]).read_text().splitlines()
        out.append([json.loads(x) for x in lines if '"type":"round"' in x])
    return out


def _team_figures(summary: Any) -> dict[str, float]:
    records = _records(summary)
    flat = [rec for robot in records for rec in robot]
    gained = [
        cur["duration_ms"]
        for robot in records
        for prev, cur in zip(robot, robot[1:], strict=False)
        if "neighbors" in cur and set(cur["neighbors"]) - set(prev["neighbors"])
    ]
    return {
        "round_ms": statistics.median(r["duration_ms"] for r in flat),
        "gained_ms": statistics.median(gained) if gained else float("nan"),
        "recv": statistics.mean(r["traffic"]["recv_msgs"] for r in flat),
        "heard": statistics.mean(len(r["heard"]) for r in flat),
        "off_link": statistics.mean(r["dropped"].get("off_link", 0) for r in flat),
        "sent_bytes": statistics.mean(r["traffic"]["sent_bytes"] for r in flat),
        "late": sum(len(r["late"]) for r in flat),
        "rounds": max(len(robot) for robot in records),
    }


#: the team part's runs: no motion; a motion that moves nobody (the gate and the links file,
#: links that never change); random waypoint
RUNS: dict[str, dict[str, Any] | None] = {
    "static": None,
    "still": {"motion": "rigid"},
    "moving": {"motion": "waypoint", "speed": 0.1, "pause_s": 0.0},
}


def part_team(robots: int, rounds: int, period_ms: float, seed: int, repeats: int) -> None:
    from orchestrator.generate import random_geometric
    from orchestrator.options import AUTO
    from orchestrator.team import Team

    topo = random_geometric(robots, 0.45, seed=seed)
    common = dict(estimator="flood", weights=AUTO, rounds=rounds, period_ms=period_ms,
                  quiet=True, seed=seed)  # fmt: skip
    print(f"team: {robots} robots ({len(topo.links)} links), {rounds} rounds of "
          f"{period_ms:g} ms, flood")  # fmt: skip
    for k in range(repeats):
        for name, motion in RUNS.items():
            with tempfile.TemporaryDirectory() as tmp:
                team = Team(topo, runs_dir=tmp, **common)
                held, changes = len(topo.links), 0
                if motion is not None:
                    tl = team.move(**motion).plan().timeline
                    assert tl is not None
                    held, changes = len(set().union(*map(set, tl.links))), tl.changes
                s = team.run(picture=False)
                f = _team_figures(s)
            print(f"  {name} #{k + 1}: status {s.status}, {changes} link changes, zenoh "
                  f"links held {held}; median round wait {f['round_ms']:.2f} ms (in rounds "
                  f"gaining a neighbour {f['gained_ms']:.2f} ms); per robot-round: states "
                  f"received {f['recv']:.2f} (heard {f['heard']:.2f}, dropped off_link "
                  f"{f['off_link']:.2f}), "
                  f"sent {f['sent_bytes']:.0f} B; late states {f['late']:.0f}; rounds "
                  f"logged {f['rounds']:.0f}", flush=True)  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=("zenoh", "team", "both"), default="both")
    p.add_argument("--robots", type=int, default=10)
    p.add_argument("--rounds", type=int, default=40)
    p.add_argument("--period-ms", type=float, default=200.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--repeats", type=int, default=2)
    ns = p.parse_args()
    if ns.part in ("zenoh", "both"):
        part_zenoh()
    if ns.part in ("team", "both"):
        part_team(ns.robots, ns.rounds, ns.period_ms, ns.seed, ns.repeats)


if __name__ == "__main__":
    main()
