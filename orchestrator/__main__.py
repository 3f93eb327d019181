"""The orchestrator CLI: ``python -m orchestrator {run,validate,random,make,motion,...} --help``.

    orchestrator run topologies/ring10.json                       # fault-free, local T=8
    orchestrator run topologies/rgg10.json --kill robot=3,round=2 --drop robot=*,p=20%
    orchestrator run topologies/grid3x3.json --scenario scenario.json --dry-run
    orchestrator run topologies/rgg50.json --estimator classical --rounds 1000
    orchestrator validate topologies/*.json
    orchestrator random --robots 20 --range 0.4 --seed 7 -o topologies/rgg20.json
    orchestrator make grid 3x4 -o grid3x4.json     # line N, ring N, star N, platoon 2xK, ...
    orchestrator make grid 3x4 --range 1.2 -o g.json   # positions and a range, no link list
    orchestrator motion g.json --motion rigid --velocity 0.1,0 --turn-rate 0.05 --out prev/
    orchestrator mission m.json --kind spread --robots 20 --seed 1   # split, march
    orchestrator run m.json --controller connectivity --period-ms 200 --duration-s 60

Exit status of ``run``: 0 ok, 1 a robot failed, 2 bad topology / faults / weights (nothing
spawned), 3 the team never became ready, 4 timeout, 5 degraded (robots missed states no fault
explains: a period shorter than a round), 130 interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, TextIO

from agent.cliparse import StrictParser
from orchestrator import faults
from orchestrator.faults import FaultError
from orchestrator.formats import MAX_ROBOTS
from orchestrator.generate import SHAPES
from orchestrator.options import add_motion_options, add_run_options, motion_values, run_values
from orchestrator.topology import Topology, TopologyError, TopologyWarning

if TYPE_CHECKING:
    from orchestrator.plan import Plan
    from orchestrator.results.summary import Summary


def _error(msg: str) -> int:
    print(f"orchestrator: error: {msg}", file=sys.stderr)
    return 2


def build_parser() -> argparse.ArgumentParser:
    p = StrictParser(
        prog="orchestrator",
        description="Spawn a team of gnn-agent processes from a topology file, inject faults, "
        "gather the logs and report every robot's lambda_2 estimate against the truth.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for add in (
        _add_run_parser,
        _add_validate_parser,
        _add_credentials_parser,
        _add_cleanup_parser,
        _add_make_parser,
        _add_random_parser,
        _add_motion_parser,
        _add_logs_parser,
        _add_bundle_parser,
        _add_mission_parser,
    ):
        add(sub)
    return p


def _add_max_robots(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--max-robots", type=int, default=MAX_ROBOTS,
        help=f"refuse a team of more robots (default {MAX_ROBOTS})",
    )  # fmt: skip


def _add_run_parser(sub: argparse._SubParsersAction) -> None:
    """``orchestrator run TOPOLOGY [options] [faults]``."""
    run = sub.add_parser("run", help="run a team (see docs/topology.md, docs/protocol.md)")
    run.add_argument("topology", type=Path, help="topology file (JSON, node-link or edge list)")
    add_run_options(run)  # every RunOptions field (orchestrator/options.py)
    add_motion_options(run)  # --motion: a moving team (orchestrator/moving.py)
    faults.add_arguments(run)  # --scenario and one flag per fault kind (orchestrator/faults.py)
    _add_max_robots(run)
    run.add_argument("--dry-run", action="store_true", help="print the plan; spawn nothing")
    run.add_argument("--json", action="store_true", help="print summary.json instead of the table")


def _add_validate_parser(sub: argparse._SubParsersAction) -> None:
    val = sub.add_parser(
        "validate",
        help="check topology files (or shipped names), one line each; exit 2 if any is bad",
    )
    val.add_argument("files", nargs="+", type=Path)
    _add_max_robots(val)


def _add_credentials_parser(sub: argparse._SubParsersAction) -> None:
    cred = sub.add_parser(
        "credentials",
        help="print the TLS flags a robot of a run started with --keep-credentials needs",
    )
    cred.add_argument("run_dir", type=Path, help="the run's directory (runs/<run-id>)")
    cred.add_argument("robot", help="the robot's id")


def _add_cleanup_parser(sub: argparse._SubParsersAction) -> None:
    clean = sub.add_parser(
        "cleanup",
        help="remove what runs whose orchestrator is gone left behind: their private keys "
        "(under --runs-dir) and, as root, the network namespaces of --netns runs",
    )
    clean.add_argument(
        "--runs-dir", type=Path, default=Path("runs"), help="the runs directory (default runs)"
    )
    clean.add_argument(
        "--all", action="store_true", help="also the namespaces of runs still going (stops them)"
    )


def _add_make_parser(sub: argparse._SubParsersAction) -> None:
    mk = sub.add_parser(
        "make",
        help="write a team of a shape, with positions: grid RxC, line N, ring N, star N, "
        "platoon 2xK, tree N, random N",
        description="Write a topology file (docs/topology.md) of a shape, with positions; "
        "robots, links and lambda_2 go to stderr.",
    )
    mk.add_argument("shape", choices=tuple(SHAPES), help="the formation")
    mk.add_argument("size", help="RxC for grid, 2xK for platoon, N (robots) for the others")
    mk.add_argument("--seed", type=int, default=0, help="random seed: tree, random (default 0)")
    mk.add_argument(
        "--range", type=float,
        help="radio range: the links are the pairs of robots closer than it, written as "
        "'range' with the positions instead of a link list (random: default 0.45; other "
        "shapes: default none, their own links listed)",
    )  # fmt: skip
    mk.add_argument("--side", type=float, help="random: side of the square (default 1)")
    mk.add_argument("--name", help="topology name (default: the shape and size, e.g. grid3x4)")
    mk.add_argument("-o", "--output", type=Path, help="file to write (default: stdout)")


def _add_random_parser(sub: argparse._SubParsersAction) -> None:
    rnd = sub.add_parser(
        "random",
        help="write a random geometric team: positions and a range (connected; as make random N)",
    )
    rnd.add_argument("--robots", type=int, required=True, help="number of robots")
    rnd.add_argument("--range", type=float, default=0.45, help="radio range (default 0.45)")
    rnd.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    rnd.add_argument("--side", type=float, default=1.0, help="side of the square (default 1)")
    rnd.add_argument("--name", help="topology name (default rgg<N>)")
    rnd.add_argument("-o", "--output", type=Path, help="file to write (default: stdout)")


def _add_motion_parser(sub: argparse._SubParsersAction) -> None:
    """``orchestrator motion TEAM --motion MODEL [...]`` (orchestrator/preview.py)."""
    from orchestrator.preview import add_preview_options

    mo = sub.add_parser(
        "motion",
        help="preview a motion: the team's links and true lambda_2 round by round (no robots run)",
        description="Move a team (positions and a range) as --motion says, round r at t = r "
        "x period, and print its link changes, time disconnected and true lambda_2; --out "
        "DIR writes timeline.csv, positions.csv, timeline.png and snapshots.png "
        "(docs/orchestrator.md).",
    )
    mo.add_argument(
        "topology", type=Path,
        help="a team with positions and a 'range' (orchestrator random, make SHAPE SIZE "
        "--range R)",
    )  # fmt: skip
    add_motion_options(mo)  # every MotionOptions field (agent/world.py)
    add_preview_options(mo)  # the period, rounds, seed and folder (orchestrator/preview.py)
    _add_max_robots(mo)


def cmd_motion(args: argparse.Namespace) -> int:
    """Compute the team's timeline under the motion; the report on stdout, files in --out."""
    from orchestrator.formats import load_topology
    from orchestrator.preview import preview, preview_values, report, write

    try:
        motion = motion_values(args)
        options = preview_values(args)
        topo = load_topology(args.topology, max_robots=args.max_robots)
        tl = preview(topo, motion, options)
    except (TopologyError, ValueError) as exc:
        return _error(str(exc))
    for line in report(topo, motion, tl):
        print(line, flush=True)
    if options.out is not None:
        try:
            written = write(tl, f"{topo.name}: {motion.motion}", options.out)
        except OSError as exc:
            return _error(f"{options.out}: cannot write ({exc.strerror or exc})")
        if len(written) < 4:
            print(
                "timeline.png and snapshots.png not written: matplotlib is not installed",
                file=sys.stderr,
            )
        print("wrote " + ", ".join(str(p) for p in written), flush=True)
    return 0


def _add_bundle_parser(sub: argparse._SubParsersAction) -> None:
    """``orchestrator bundle RUN_DIR ROBOT -o DIR`` (orchestrator/bundle.py)."""
    b = sub.add_parser(
        "bundle",
        help="copy what a robot started by hand needs (credentials, weights, its config file, "
        "the command) to one folder for its host (docs/security.md)",
    )
    b.add_argument("run_dir", type=Path, help="the run's directory (runs/<run-id>)")
    b.add_argument("robot", help="the robot's id")
    b.add_argument("-o", "--output", type=Path, required=True, help="the folder to write")


def cmd_bundle(args: argparse.Namespace) -> int:
    """Copy one robot's bundle out of its run; the command to run in it on stdout."""
    from orchestrator.bundle import COMMAND, BundleError, export

    try:
        out = export(args.run_dir, args.robot, args.output)
    except BundleError as exc:
        return _error(str(exc))
    print(f"wrote {out}: copy it to robot {args.robot}'s host, then run in it:", file=sys.stderr)
    print((out / COMMAND).read_text().strip())
    return 0


def _add_mission_parser(sub: argparse._SubParsersAction) -> None:
    """``orchestrator mission OUT --kind K --robots N --seed S`` (agent/mission.py)."""
    from agent.mission import KINDS, RANGE, SPEED

    mi = sub.add_parser(
        "mission",
        help="write a mission: robots' starts and goals, a range and a speed (docs/mission.md)",
        description="Draw a mission (agent/mission.py: a start cluster and goals of a kind) "
        "and write it to OUT; one line says what it wrote and whether going straight to the "
        "goals disconnects the team.",
    )
    mi.add_argument("out", type=Path, help="the mission file to write (JSON)")
    mi.add_argument(
        "--kind", choices=KINDS, required=True,
        help="spread (goals too far apart to stay connected), split (two halves sent to "
        "opposite sides) or march (the formation moves and stays connected going straight)",
    )  # fmt: skip
    mi.add_argument("--robots", type=int, required=True, help="number of robots (>= 2)")
    mi.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    mi.add_argument("--range", type=float, default=RANGE, help=f"radio range (default {RANGE})")
    mi.add_argument(
        "--speed", type=float, default=SPEED,
        help=f"the speed limit, position units per second (default {SPEED})",
    )  # fmt: skip


def cmd_mission(args: argparse.Namespace) -> int:
    """Generate, write, and say what was written."""
    from agent.mission import MissionError, generate, write

    try:
        mission = generate(args.kind, args.robots, args.seed, args.range, args.speed)
        write(args.out, mission)
    except MissionError as exc:
        return _error(str(exc))
    except OSError as exc:
        return _error(f"{args.out}: cannot write ({exc.strerror or exc})")
    cut = "disconnects the team" if mission.meta["straight_disconnects"] else "keeps it connected"
    print(f"wrote {args.out}: {mission.name}, {len(mission)} robots, range {mission.radius:g}, "
          f"speed {mission.speed:g}; going straight {cut}")  # fmt: skip
    return 0


def _add_logs_parser(sub: argparse._SubParsersAction) -> None:
    """``orchestrator logs RUN_DIR --csv [-o FILE]`` (orchestrator/results/logs.py)."""
    logs = sub.add_parser(
        "logs",
        help="export a run's per-robot logs: one row per robot per round (docs/orchestrator.md)",
    )
    logs.add_argument("run_dir", type=Path, help="the run's directory (runs/<run-id>)")
    logs.add_argument(
        "--csv", action="store_true", required=True,
        help="CSV: robot, round, estimate, agreed, truth, partial, estimator",
    )  # fmt: skip
    logs.add_argument("-o", "--output", type=Path, help="file to write (default: stdout)")


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _interrupt(signum: int, frame: FrameType | None) -> None:
    """The first Ctrl-C stops the run; the ones after it are ignored, so the bounded ending
    (stop the team, draw the picture, write summary.json) is never cut short."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def cmd_run(args: argparse.Namespace) -> int:
    plan = _plan(args)
    if isinstance(plan, str):
        return _error(plan)
    _warn(plan)
    if args.dry_run:
        print(plan.dry_run_text())
        return 0
    from orchestrator.netns.network import NetnsError
    from orchestrator.runner import TeamRun

    try:
        run = TeamRun(plan)
    except OSError as exc:  # a run directory that cannot be made
        return _error(str(exc))
    signal.signal(signal.SIGTERM, _terminate)
    # Ctrl-C and `kill -INT` stop the run even where the orchestrator inherited SIGINT
    # ignored (a shell script's background job: `orchestrator run ... &`)
    signal.signal(signal.SIGINT, _interrupt)
    try:
        summary = run.run()
    except KeyboardInterrupt:
        summary = run.finish()
    except NetnsError as exc:  # the network could not be made: nothing ran, nothing is left
        run.finish()
        return _error(f"--netns: {exc}")
    return _print_summary(summary, args.json, plan.options.quiet)


def _plan(args: argparse.Namespace) -> Plan | str:
    """The run's plan from the command line, every input checked; or the one-line error."""
    from agent.weights import WeightsError
    from orchestrator.team import Team

    try:  # every input is checked here, in one plan, before anything starts
        fault_list, scenario_period = faults.from_args(args)
        # what applies when a flag is not given: the Python API's defaults but these two
        given = {"progress": sys.stderr.isatty(), "period_ms": scenario_period or 0.0}
        options = run_values(args, **given)
        team = Team.from_file(args.topology, max_robots=args.max_robots, **options).add(*fault_list)
        return team.move(motion_values(args)).plan()
    except (TopologyError, FaultError, WeightsError, ValueError) as exc:
        return str(exc)


def _warn(plan: Plan) -> None:
    """On stderr: the weights ``--weights auto`` chose, a team outside the weights' envelope,
    a period shorter than a round."""
    from orchestrator import envelope
    from orchestrator.results.trust import period_check

    if plan.weights_choice is not None:
        print(f"weights auto: {plan.options.weights.name} ({plan.weights_choice})",
              file=sys.stderr, flush=True)  # fmt: skip
    for warning in (
        envelope.warning_line(plan.envelope),
        period_check(plan.topology, plan.options.clock_ms, plan.estimator),
    ):
        if warning is not None:
            print(warning if warning.startswith("warning:") else f"warning: {warning}",
                  file=sys.stderr, flush=True)  # fmt: skip


def _print_summary(summary: Summary, as_json: bool, quiet: bool) -> int:
    """The report (or, ``as_json``, summary.json's own bytes) on stdout; the exit status."""
    from orchestrator.results.report import format_report

    try:  # summary.json is written: a Ctrl-C now (a second one) ends in one line
        # --json: summary.json's own bytes (written once, after the picture)
        text = summary.to_json_text() if as_json else format_report(summary, quiet=quiet) + "\n"
        sys.stdout.write(text)
        sys.stdout.flush()
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a third must not cut this line short
        print(f"orchestrator: interrupted; summary in {summary.path}", file=sys.stderr)
        return 130
    return summary.exit_status


def cmd_validate(args: argparse.Namespace) -> int:
    from orchestrator import acting
    from orchestrator.formats import load_topology

    status = 0
    for path in args.files:  # every file, one line each: ok on stdout, the problem on stderr
        if acting.is_mission(path):  # a mission file (docs/mission.md): a team that acts
            line = acting.validate_line(path)
            if line.startswith("ok "):
                print(line, flush=True)
            else:
                status = _error(line)
            continue
        try:
            topo = load_topology(path, max_robots=args.max_robots)
        except TopologyError as exc:
            status = _error(str(exc))
            continue
        print(
            f"ok {path}: {topo.name}, {len(topo)} robots, {len(topo.links)} links, "
            f"lambda_2 {topo.lambda2():.4f}",
            flush=True,
        )
    return status


def cmd_credentials(args: argparse.Namespace) -> int:
    """The agent flags of one robot's credentials, checked to exist (hand-started robots)."""
    from orchestrator.credentials import RunCredentials, agent_flags

    creds = RunCredentials(args.run_dir / "credentials")
    if not creds.ca.is_file():
        return _error(f"{args.run_dir}: no credentials (a run with --insecure, or not a run dir)")
    c = creds.robot(args.robot)
    if not c.cert.is_file():
        return _error(f"{args.run_dir}: no certificate for robot {args.robot!r}")
    if not c.key.is_file():
        return _error(
            f"{c.key}: the private key is gone (deleted when the run ended): start the run "
            "with --keep-credentials to start robots by hand"
        )
    print(" ".join(agent_flags(creds, args.robot)))
    return 0


def cmd_cleanup(args: argparse.Namespace) -> int:
    from orchestrator.credentials import sweep_stale_keys
    from orchestrator.netns import network as netns

    swept = sweep_stale_keys(args.runs_dir)
    print(
        f"removed {sum(swept.values())} private key(s) of {len(swept)} run(s) whose "
        f"orchestrator is gone" + (f": {' '.join(swept)}" if swept else "")
    )
    why = netns.unavailable()
    if why is not None:
        if args.all:
            return _error(why.replace("--netns", "cleanup --all"))
        print(f"namespaces not checked ({why.replace('--netns', 'their cleanup')})")
        return 0
    gone = netns.sweep(everything=args.all)
    print(f"removed {len(gone)} namespace(s)" + (f": {' '.join(gone)}" if gone else ""))
    return 0


def cmd_make(args: argparse.Namespace) -> int:
    from orchestrator.generate import make

    if args.side is not None and args.shape != "random":
        return _error(f"--side: for make random, not make {args.shape}")
    side = 1.0 if args.side is None else args.side
    try:
        topo = make(args.shape, args.size, seed=args.seed, radius=args.range, side=side)
    except TopologyError as exc:
        return _error(str(exc))
    return _write_team(topo, args)


def cmd_random(args: argparse.Namespace) -> int:
    from orchestrator.generate import make

    try:
        topo = make("random", str(args.robots), seed=args.seed, radius=args.range, side=args.side)
    except TopologyError as exc:
        return _error(str(exc))
    return _write_team(topo, args)


def _write_team(topo: Topology, args: argparse.Namespace) -> int:
    """Write ``topo`` to ``-o`` (or stdout) and its robots, links and lambda_2 to stderr."""
    if args.name:
        from dataclasses import replace

        topo = replace(topo, name=args.name)
    try:
        if args.output is None:
            sys.stdout.write(topo.to_json())
        else:
            topo.write(args.output)
    except OSError as exc:
        return _error(f"{args.output}: cannot write ({exc.strerror or exc})")
    where = f"wrote {args.output}" if args.output is not None else f"{topo.name}"
    print(
        f"{where}: {len(topo)} robots, {len(topo.links)} links, lambda_2 {topo.lambda2():.4f}",
        file=sys.stderr,
    )
    return 0


def cmd_logs(args: argparse.Namespace) -> int:
    """The long-format export (orchestrator/results/logs.py), to stdout or ``-o FILE``."""
    from orchestrator.results.logs import LogsError, write_csv
    from orchestrator.topology import TopologyError

    try:
        if args.output is None:
            try:
                write_csv(args.run_dir, sys.stdout)
                sys.stdout.flush()
            except BrokenPipeError:  # `| head`: the reader has what it wanted
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        tmp = args.output.with_name(args.output.name + ".part")
        with tmp.open("w", encoding="utf-8", newline="") as out:
            n = write_csv(args.run_dir, out)
        tmp.replace(args.output)
    except (LogsError, TopologyError) as exc:
        return _error(str(exc))
    except OSError as exc:
        return _error(f"{args.output}: {exc.strerror or exc}")
    print(f"wrote {args.output}: {n} rows", file=sys.stderr)
    return 0


_SHOW_WARNING = warnings.showwarning


def _show_warning(
    message: Warning | str, category: type[Warning], filename: str, lineno: int,
    file: TextIO | None = None, line: str | None = None,
) -> None:  # fmt: skip
    """A TopologyWarning as ``orchestrator: warning: ...`` (one line); others as Python does."""
    if issubclass(category, TopologyWarning):
        print(f"orchestrator: warning: {message}", file=sys.stderr, flush=True)
    else:
        _SHOW_WARNING(message, category, filename, lineno, file, line)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = {
        "run": cmd_run,
        "validate": cmd_validate,
        "make": cmd_make,
        "random": cmd_random,
        "motion": cmd_motion,
        "credentials": cmd_credentials,
        "cleanup": cmd_cleanup,
        "logs": cmd_logs,
        "bundle": cmd_bundle,
        "mission": cmd_mission,
    }[args.command]
    try:
        with warnings.catch_warnings():  # a TopologyWarning is one line on stderr
            warnings.simplefilter("always", TopologyWarning)
            warnings.showwarning = _show_warning
            return command(args)
    except BrokenPipeError:  # `orchestrator ... | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
