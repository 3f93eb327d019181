"""The orchestrator CLI: ``python -m orchestrator {run,validate,random} --help``.

    orchestrator run topologies/ring10.json                       # fault-free, local T=8
    orchestrator run topologies/rgg10.json --kill robot=3,round=2 --drop robot=*,p=20%
    orchestrator run topologies/grid3x3.json --scenario scenario.json --dry-run
    orchestrator run topologies/rgg50.json --estimator classical --rounds 1000
    orchestrator validate topologies/*.json
    orchestrator random --robots 20 --range 0.4 --seed 7 -o topologies/rgg20.json

Exit status of ``run``: 0 ok, 1 a robot failed, 2 bad topology / faults / weights (nothing
spawned), 3 the team never became ready, 4 timeout, 130 interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from types import FrameType

from agent.config import ESTIMATORS
from orchestrator import faults
from orchestrator.faults import FaultError
from orchestrator.formats import MAX_ROBOTS
from orchestrator.options import DEFAULT_WEIGHTS, RunOptions
from orchestrator.topology import TopologyError

_HELP = {f.name: f.metadata["help"] for f in fields(RunOptions)}


def _error(msg: str) -> int:
    print(f"orchestrator: error: {msg}", file=sys.stderr)
    return 2


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="orchestrator",
        description="Spawn a team of gnn-agent processes from a topology file, inject faults, "
        "gather the logs and report every robot's lambda_2 estimate against the truth.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a team (see docs/topology.md, docs/protocol.md)")
    run.add_argument("topology", type=Path, help="topology file (JSON, node-link or edge list)")
    run.add_argument(
        "--weights",
        type=Path,
        default=DEFAULT_WEIGHTS,
        help=_HELP["weights"] + " (default: auto)",
    )
    run.add_argument(
        "--estimator", choices=ESTIMATORS, default="gnn",
        help=_HELP["estimator"] + " (default: gnn)",
    )  # fmt: skip
    run.add_argument("--rounds", type=int, metavar="N", help=_HELP["rounds"])
    run.add_argument("--runs-dir", type=Path, default=Path("runs"), help=_HELP["runs_dir"])
    run.add_argument("--run-id", help=_HELP["run_id"])
    run.add_argument("--period-ms", type=float, help=_HELP["period_ms"] + " (default 0)")
    run.add_argument(
        "--round-timeout-ms", type=float, default=None, help=_HELP["round_timeout_ms"],
    )  # fmt: skip
    run.add_argument("--ready-timeout-s", type=float, help=_HELP["ready_timeout_s"])
    run.add_argument("--run-timeout-s", type=float, help=_HELP["run_timeout_s"])
    run.add_argument("--seed", type=int, help=_HELP["seed"])
    run.add_argument(
        "--agree-rounds", type=int, default=RunOptions.agree_rounds, metavar="K",
        help=_HELP["agree_rounds"] + f" (default {RunOptions.agree_rounds})",
    )  # fmt: skip
    run.add_argument(
        "--progress-every", type=int, default=None, metavar="K", help=_HELP["progress_every"],
    )  # fmt: skip
    run.add_argument("--router", metavar="ENDPOINT", help=_HELP["router"])
    run.add_argument(
        "--lease-ms", type=int, default=None, metavar="MS", help=_HELP["lease_ms"],
    )  # fmt: skip
    faults.add_arguments(run)
    run.add_argument(
        "--max-robots", type=int, default=MAX_ROBOTS,
        help=f"refuse a team of more robots (default {MAX_ROBOTS})",
    )  # fmt: skip
    run.add_argument(
        "--spawn",
        choices=("fork", "exec"),
        default="fork",
        help=_HELP["spawn"] + " (default: fork)",
    )
    run.add_argument("--insecure", action="store_true", help=_HELP["insecure"])
    run.add_argument("--netns", action="store_true", help=_HELP["netns"])
    run.add_argument(
        "--by-hand", default="", metavar="ID[,ID...]", help=_HELP["by_hand"],
    )  # fmt: skip
    run.add_argument("--keep-credentials", action="store_true", help=_HELP["keep_credentials"])
    run.add_argument("--dry-run", action="store_true", help="print the plan; spawn nothing")
    run.add_argument("--no-picture", action="store_true", help="do not write topology.png")
    run.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress on stderr (default: when stderr is a terminal)",
    )
    run.add_argument("--json", action="store_true", help="print summary.json instead of the table")

    val = sub.add_parser("validate", help="check topology files; exit 2 on the first bad one")
    val.add_argument("files", nargs="+", type=Path)
    val.add_argument(
        "--max-robots", type=int, default=MAX_ROBOTS,
        help=f"refuse a team of more robots (default {MAX_ROBOTS})",
    )  # fmt: skip

    cred = sub.add_parser(
        "credentials",
        help="print the TLS flags a robot of a run started with --keep-credentials needs",
    )
    cred.add_argument("run_dir", type=Path, help="the run's directory (runs/<run-id>)")
    cred.add_argument("robot", help="the robot's id")

    clean = sub.add_parser(
        "cleanup",
        help="remove the network namespaces (and their links) that --netns runs whose "
        "orchestrator is gone left behind (root)",
    )
    clean.add_argument(
        "--all", action="store_true", help="also those of runs still going (stops them)"
    )

    rnd = sub.add_parser("random", help="write a random geometric team (connected)")
    rnd.add_argument("--robots", type=int, required=True, help="number of robots")
    rnd.add_argument("--range", type=float, default=0.45, help="radio range (default 0.45)")
    rnd.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    rnd.add_argument("--side", type=float, default=1.0, help="side of the square (default 1)")
    rnd.add_argument("--name", help="topology name (default rgg<N>)")
    rnd.add_argument("-o", "--output", type=Path, help="file to write (default: stdout)")
    return p


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def cmd_run(args: argparse.Namespace) -> int:
    from agent.weights import WeightsError
    from orchestrator.team import Team

    try:  # every input is checked here, in one plan, before anything starts
        team = Team.from_file(args.topology, max_robots=args.max_robots)
        fault_list, scenario_period = faults.from_args(args)
        period = args.period_ms if args.period_ms is not None else (scenario_period or 0.0)
        team.configure(
            estimator=args.estimator,
            rounds=args.rounds,
            weights=args.weights,
            runs_dir=args.runs_dir,
            run_id=args.run_id,
            period_ms=period,
            round_timeout_ms=args.round_timeout_ms,
            ready_timeout_s=args.ready_timeout_s,
            run_timeout_s=args.run_timeout_s,
            seed=args.seed,
            agree_rounds=args.agree_rounds,
            router=args.router,
            progress_every=args.progress_every,
            lease_ms=args.lease_ms,
            picture=not args.no_picture,
            insecure=args.insecure,
            spawn=args.spawn,
            keep_credentials=args.keep_credentials,
            netns=args.netns,
            by_hand=tuple(x.strip() for x in args.by_hand.split(",") if x.strip()),
            progress=sys.stderr.isatty() if args.progress is None else args.progress,
        ).add(*fault_list)
        plan = team.plan()
    except (TopologyError, FaultError, WeightsError, ValueError) as exc:
        return _error(str(exc))
    from orchestrator import envelope

    if plan.weights_choice is not None:
        print(f"weights auto: {plan.options.weights.name} ({plan.weights_choice})",
              file=sys.stderr, flush=True)  # fmt: skip
    warning = envelope.warning_line(plan.envelope)
    if warning is not None:
        print(warning, file=sys.stderr, flush=True)
    if args.dry_run:
        print(plan.dry_run_text())
        return 0
    from orchestrator.report import format_report
    from orchestrator.runner import TeamRun

    try:
        run = TeamRun(plan)
    except OSError as exc:  # a run directory that cannot be made
        return _error(str(exc))
    signal.signal(signal.SIGTERM, _terminate)
    # Ctrl-C and `kill -INT` stop the run even where the orchestrator inherited SIGINT
    # ignored (a shell script's background job: `orchestrator run ... &`)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from orchestrator.netns import NetnsError

    try:
        summary = run.run(picture=False)
    except KeyboardInterrupt:
        summary = run.finish()
    except NetnsError as exc:  # the network could not be made: nothing ran, nothing is left
        run.finish()
        return _error(f"--netns: {exc}")

    print(json.dumps(summary, indent=2) if args.json else format_report(summary), flush=True)
    if plan.options.picture:
        run.draw_picture()
    return summary.exit_status


def cmd_validate(args: argparse.Namespace) -> int:
    from orchestrator.formats import load_topology

    for path in args.files:
        try:
            topo = load_topology(path, max_robots=args.max_robots)
        except TopologyError as exc:
            return _error(str(exc))
        print(
            f"ok {path}: {topo.name}, {len(topo)} robots, {len(topo.links)} links, "
            f"lambda_2 {topo.lambda2():.4f}"
        )
    return 0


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
    from orchestrator import netns

    why = netns.unavailable()
    if why is not None:
        return _error(why.replace("--netns", "cleanup"))
    gone = netns.sweep(everything=args.all)
    print(f"removed {len(gone)} namespace(s)" + (f": {' '.join(gone)}" if gone else ""))
    return 0


def cmd_random(args: argparse.Namespace) -> int:
    from orchestrator.generate import random_geometric

    try:
        topo = random_geometric(args.robots, args.range, seed=args.seed, side=args.side)
    except TopologyError as exc:
        return _error(str(exc))
    if args.name:
        from dataclasses import replace

        topo = replace(topo, name=args.name)
    if args.output is None:
        sys.stdout.write(topo.to_json())
    else:
        topo.write(args.output)
        print(
            f"wrote {args.output}: {len(topo)} robots, {len(topo.links)} links, "
            f"lambda_2 {topo.lambda2():.4f}",
            file=sys.stderr,
        )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = {
        "run": cmd_run,
        "validate": cmd_validate,
        "random": cmd_random,
        "credentials": cmd_credentials,
        "cleanup": cmd_cleanup,
    }[args.command]
    return command(args)


if __name__ == "__main__":
    sys.exit(main())
