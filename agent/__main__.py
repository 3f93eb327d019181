"""Run one robot: ``python -m agent --help`` (entry point ``gnn-agent``).

Example, two robots on one machine with no orchestrator (``--estimator classical`` instead of
``--weights FILE`` runs the classical power iteration, agent/classical.py)::

    python -m agent --id a --neighbors b --weights weights/local-T4.l2w --run-id demo \\
        -l tcp/127.0.0.1:7501 --autostart --log a.jsonl
    python -m agent --id b --neighbors a --weights weights/local-T4.l2w --run-id demo \\
        -l tcp/127.0.0.1:7502 -e tcp/127.0.0.1:7501 --autostart --log b.jsonl

Exit status: 0 done, 1 internal error, 2 bad flags / weights / log path (one line on stderr,
before joining Zenoh), 3 not ready or not started in time, 128+N after signal N.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agent.config import AgentConfig
    from agent.log import JsonLog
    from agent.schedule import LinkSchedule
    from agent.weights import Weights

# until the robot has a log (then `_final_on_signal`, then Robot.run's own handlers), a SIGINT
# or SIGTERM ends the process at once and quietly: no KeyboardInterrupt traceback from inside
# an import in robots/<id>.out that would read like a crash. (Before this line runs, during
# the interpreter's own start-up, the orchestrator's robots have SIGINT ignored:
# orchestrator/supervisor.py `Supervisor.spawn`.)
_SIGNALS = (signal.SIGINT, signal.SIGTERM)
for _sig in _SIGNALS:
    signal.signal(_sig, lambda signum, frame: os._exit(128 + signum))

# one robot, one core: BLAS worker threads only cost memory and contend with the other robots
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# hashlib's OpenSSL backend maps libcrypto (3.5 MB of RSS) for the one sha256 of the weights
# file; CPython's builtin sha256 gives the same digest. The agent uses no TLS from Python.
if "hashlib" not in sys.modules and any(importlib.util.find_spec(m) for m in ("_sha256", "_sha2")):
    sys.modules.setdefault("_hashlib", None)  # type: ignore[arg-type]


def warm(argv: Sequence[str]) -> None:
    """Go through the start of a robot's start-up in this process, keeping what it builds:
    the zygote does it once before forking, so its robots find the flag parser built, the
    weights loaded (`agent.weights.preload`) and zenoh's lazily built state ready, shared
    copy-on-write instead of made again in each. Opens no session and no file for writing;
    a bad ``argv`` is left for the robot itself to report."""
    from agent.config import parse_args
    from agent.transport import zenoh_config
    from agent.weights import preload

    try:
        cfg = parse_args(argv)
        if cfg.estimator == "gnn":
            preload(cfg.weights)
        zenoh_config(cfg)
    except Exception:  # noqa: BLE001, S110 - never the zygote's problem: the robot reports it
        pass


def _final_on_signal(log: JsonLog) -> None:
    """From the log's opening until Robot.run takes over: a SIGINT or SIGTERM writes the final
    record of a robot that ended before it began (status ``terminated``) and exits 128+N."""

    def end(signum: int, frame: object) -> None:
        if not log.closed:
            record: dict[str, object] = {"type": "final", "status": "terminated"}
            record.update(estimate=None, rounds_completed=0, agreed=None, agreed_over=0)
            record["exit_code"] = 128 + signum
            try:
                log.write(record)
            except OSError:
                pass
        os._exit(128 + signum)

    for sig in _SIGNALS:
        signal.signal(sig, end)


def _schedule(cfg: AgentConfig, weights: Weights | None) -> LinkSchedule:
    """A moving team's links file (agent/moving.py), checked against my options; ConfigError."""
    from agent.config import ConfigError
    from agent.schedule import ScheduleError, check_windows, load

    assert cfg.links is not None
    try:
        schedule = load(cfg.links, cfg.id)
        if weights is not None and cfg.rounds is not None:  # a GNN in windows of T
            check_windows(cfg.rounds, weights.config)
    except (ScheduleError, ValueError) as exc:
        raise ConfigError(str(exc)) from None
    if not schedule.union <= set(cfg.neighbors):
        extra = sorted(schedule.union - set(cfg.neighbors))
        raise ConfigError(f"--links: {extra} are linked to me but not --neighbors")
    return schedule


def main(argv: Sequence[str] | None = None) -> int:
    """Parse flags, load and check everything, then run the robot; returns the exit status."""
    from agent.config import CLASSICAL_ROUNDS, FLOOD_ROUNDS, ConfigError, parse_args
    from agent.log import JsonLog, LogError
    from agent.weights import WeightsError, load_weights

    try:
        cfg = parse_args(argv)
        cfg.check_files()
        if cfg.estimator == "gnn":
            weights = load_weights(cfg.weights)
            cfg.check_model(weights.config)
        else:  # classical and flood: no weights file (agent/classical.py, agent/flood.py)
            weights = None
            default = CLASSICAL_ROUNDS if cfg.estimator == "classical" else FLOOD_ROUNDS
            cfg.check_steps(cfg.rounds or default)
        schedule = None if cfg.links is None else _schedule(cfg, weights)
        from agent.transport import zenoh_config

        zconf = zenoh_config(cfg, None if schedule is None else schedule.team)
        signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)  # held until the log is open
        try:
            log = JsonLog(cfg.log)
            _final_on_signal(log)
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
    except (ConfigError, WeightsError, LogError) as exc:
        print(f"gnn-agent: error: {exc}", file=sys.stderr)
        return 2
    if cfg.acts:  # a robot that acts (agent/acting.py)
        from agent.acting import ActingRobot

        return ActingRobot(cfg, weights, log, zconf).run()
    if schedule is not None:
        from agent.moving import MovingRobot

        return MovingRobot(cfg, weights, log, zconf, schedule).run()
    from agent.runtime import Robot

    return Robot(cfg, weights, log, zconf).run()


def _exit(code: int) -> None:
    """Flush and leave without the interpreter's finalization: a daemon thread blocked in
    zenoh's receive (the state reader) can be torn down there mid-call, and glibc then
    aborts the process ("FATAL: exception not rethrown", exit -6) after a clean run. The log
    is written record by record and the session is closed by now; the zygote's children
    leave the same way (orchestrator/zygote.py)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code)


if __name__ == "__main__":
    _exit(main())
