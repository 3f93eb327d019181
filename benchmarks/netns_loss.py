"""A 10-robot team under real packet loss and delay (--netns, root): what the runtime does.

    python benchmarks/netns_loss.py [--topology topologies/rgg10.json] [--csv F] [--plot F]

Every link of the team goes through the relay (orchestrator/netns/relay.py), which loses each IP
packet with probability p and holds each for d ms; the robots' TCP (TLS, zenoh) retransmits
what is lost. For each condition, one run with the default round timeout (2,000 ms) and no
period: team MAE of the local estimates and of the agreed estimate, rounds completed,
states missing and late, run time, and the longest round wait it had (the longest round
among the robots: the round timeout below which it would have lost states). The lease is
the default of a run with network faults (4,000 ms, orchestrator/plan.py, chosen from this
benchmark); then the heavy losses again with 1,000 ms, the default of every other run.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from orchestrator.faults import parse_flag
from orchestrator.netns import network as netns
from orchestrator.results.report import read_log
from orchestrator.team import Team

REPO = Path(__file__).resolve().parents[1]

LOSSES = (0.0, 0.01, 0.05, 0.10, 0.20, 0.30)
DELAYS = (10.0, 50.0, 100.0)


def one(
    topology: Path, runs: Path, loss: float | None, delay: float, **options: Any
) -> dict[str, Any]:
    """One run; ``loss`` None: no relay at all (veth links, no network fault)."""
    team = Team.from_file(topology, runs_dir=runs, netns=True, picture=False, **options)
    if loss:
        team.add(parse_flag("link-loss", f"link=*,p={loss}"))
    if delay:
        team.add(parse_flag("link-delay", f"link=*,ms={delay}"))
    if loss == 0 and not delay:  # the relay on every link, impairing nothing: its own cost
        team.add(parse_flag("link-loss", "link=*,p=0"))
    t0 = time.monotonic()
    s = team.run()
    wall = time.monotonic() - t0
    robots = s["robots"].values()
    waits = []
    for r in robots:
        for rec in read_log(Path(r["log"])):
            if rec.get("type") in ("round", "agree") and not rec.get("missing"):
                waits.append(float(rec.get("duration_ms", 0.0)))
    agreed = s["agreement"] or {}
    carried = [d for link in (s["network"]["relay"] or {}).values() for d in link.values()]
    lost, frames = sum(d["lost"] for d in carried), sum(d["frames"] for d in carried)
    return {
        "relay": loss is not None,
        "loss": loss or 0.0,
        "delay_ms": delay,
        "lease_ms": s["options"]["lease_ms"],
        "reliability": "best_effort"
        if "best_effort" in options.get("agent_args", ())
        else "reliable",
        "status": s["status"],
        "mae": s["mae"],
        "agreed_mae": agreed.get("mae"),
        "rounds": min(r["rounds_completed"] for r in robots),
        "missing": sum(r["missing"] for r in robots),
        "late": sum(r.get("late", 0) or 0 for r in robots),
        "run_s": round(wall, 2),
        "rounds_s": s["timings"]["rounds_s"],
        "max_wait_ms": round(max(waits), 1) if waits else None,
        "frames": frames,
        "frames_lost": lost,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--topology", type=Path, default=REPO / "topologies/rgg10.json")
    ap.add_argument("--csv", type=Path, help="write the rows here")
    ap.add_argument("--plot", type=Path, help="write the figure here (matplotlib)")
    ap.add_argument("--no-lease", action="store_true", help="skip the lease comparison")
    ap.add_argument(
        "--lease-runs", type=int, default=0, metavar="N",
        help="only compare the lease: N runs each at 20%% loss with 1,000 and 4,000 ms",
    )  # fmt: skip
    ap.add_argument(
        "--round-timeout-ms", type=float, default=None,
        help="--lease-runs: the robots' round timeout (default 2,000)",
    )  # fmt: skip
    args = ap.parse_args(argv)
    why = netns.unavailable() or netns.relay_unavailable()
    if why is not None:
        print(f"netns_loss: {why}", file=sys.stderr)
        return 2
    if args.lease_runs:
        return lease_runs(args.topology, args.lease_runs, args.round_timeout_ms)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        plan: list[tuple[float | None, float, dict[str, Any]]] = [(None, 0.0, {})]
        plan += [(p, 0.0, {}) for p in LOSSES]
        plan += [(0.0, d, {}) for d in DELAYS]
        if not args.no_lease:  # the lease a team without network faults gets
            plan += [(p, 0.0, {"lease_ms": 1000}) for p in (0.10, 0.20, 0.30)]
        best_effort = {"agent_args": ("--reliability", "best_effort")}
        plan += [(p, 0.0, best_effort) for p in (0.10, 0.20)]
        for loss, delay, extra in plan:
            row = one(args.topology, runs, loss, delay, **extra)
            rows.append(row)
            print(
                f"{'relay' if row['relay'] else 'veth '} loss {row['loss']:>4.0%} delay "
                f"{delay:>5g} ms lease {row['lease_ms']:>5} ms "
                f"{row['reliability']}: "
                f"{row['status']}, MAE {row['mae']:.4f}, agreed MAE "
                f"{row['agreed_mae'] if row['agreed_mae'] is None else round(row['agreed_mae'], 4)}"
                f", rounds {row['rounds']}, missing {row['missing']} (late {row['late']}), "
                f"run {row['run_s']} s, longest wait {row['max_wait_ms']} ms, relay lost "
                f"{row['frames_lost']}/{row['frames']} frames",
                flush=True,
            )
    print()
    head = "links | loss | delay ms | lease ms | reliability | status | MAE | agreed MAE | rounds"
    print(f"| {head} | missing (late) | run s | longest wait ms | frames lost / carried |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        am = "-" if r["agreed_mae"] is None else f"{r['agreed_mae']:.4f}"
        print(
            f"| {'relay' if r['relay'] else 'veth'} | {r['loss']:.0%} | {r['delay_ms']:g} | "
            f"{r['lease_ms']} | {r['reliability']} | "
            f"{r['status']} | {r['mae']:.4f} | {am} | "
            f"{r['rounds']} | {r['missing']} ({r['late']}) | {r['run_s']} | {r['max_wait_ms']} | "
            f"{r['frames_lost']} / {r['frames']} |"
        )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if args.plot:
        plot(rows, args.plot)
    return 0


def lease_runs(topology: Path, n: int, round_timeout_ms: float | None) -> int:
    """N runs each at 20 % loss with a 1,000 and a 4,000 ms lease: how often states go."""
    extra = {} if round_timeout_ms is None else {"round_timeout_ms": round_timeout_ms}
    with tempfile.TemporaryDirectory() as tmp:
        for lease in (1000, 4000):
            got = [one(topology, Path(tmp), 0.20, 0.0, lease_ms=lease, **extra) for _ in range(n)]
            bad = [r for r in got if r["missing"]]
            print(
                f"lease {lease} ms, round timeout {round_timeout_ms or 2000:g} ms, 20 % loss, "
                f"{n} runs: {len(bad)} with missing states "
                f"(missing {[r['missing'] for r in got]}, statuses "
                f"{[r['status'] for r in got]}, run s {[r['run_s'] for r in got]}, MAE "
                f"{[round(r['mae'], 4) for r in got]})",
                flush=True,
            )
    return 0


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("no matplotlib: no figure", file=sys.stderr)
        return
    base = [
        r
        for r in rows
        if r["relay"] and r["lease_ms"] == rows[1]["lease_ms"] and r["reliability"] == "reliable"
    ]
    by_loss = [r for r in base if r["delay_ms"] == 0]
    by_delay = [r for r in base if r["loss"] == 0]
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    x = [100 * r["loss"] for r in by_loss]
    ax[0].plot(x, [r["run_s"] for r in by_loss], "o-", label="run time (s)")
    ax[0].plot(x, [r["max_wait_ms"] / 1000 for r in by_loss], "s--", label="longest round wait (s)")
    ax[0].plot(x, [r["missing"] / 10 for r in by_loss], "^:", label="missing states / 10")
    ax[0].set_xlabel("packet loss on every link (%)")
    ax[0].set_title("10 robots, real packet loss (TCP retransmits)")
    ax[0].legend()
    d = [r["delay_ms"] for r in by_delay]
    ax[1].plot(d, [r["run_s"] for r in by_delay], "o-", label="run time (s)")
    ax[1].plot(
        d, [r["max_wait_ms"] / 1000 for r in by_delay], "s--", label="longest round wait (s)"
    )
    ax[1].set_xlabel("delay on every link (ms)")
    ax[1].set_title("10 robots, link delay")
    ax[1].legend()
    ax[2].plot(x, [r["mae"] for r in by_loss], "o-", label="local estimates")
    ax[2].plot(x, [r["agreed_mae"] for r in by_loss], "s--", label="agreed estimate")
    ax[2].set_xlabel("packet loss on every link (%)")
    ax[2].set_ylabel("team MAE against the true lambda_2")
    ax[2].set_title("accuracy under loss")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
