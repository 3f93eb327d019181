"""Real teams equal the sweep's batch form: ``python benchmarks/sweep_real.py --axis drop``.

    python benchmarks/sweep_real.py --axis drop --teams 3   # 3 graphs per drop value
    python benchmarks/sweep_real.py --axis kill --values 0.2 --teams 1

Runs ``--teams`` graphs of `python -m trainer sweep` (trainer/sweep.py) per axis value as
real teams (one process per robot, orchestrator.team.Team) with the cell's faults and run
seed, for the classical estimator and the learned default, and compares every robot's local
estimate with the batch form's; exit 0 when the largest difference is at most 1e-9. Drops,
kills, sizes and rounds only: a stall is timed in ms in a real run, not in rounds. It lives
here, not in trainer/, because it needs both the trainer and the orchestrator (the
dependency rule `trainer -> agent <- orchestrator`: neither imports the other).
The sweep's other options (``--count``, ``--size``, ``--seed``, ...) are the sweep's own.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from agent.weights import load_weights, range_reasons
from orchestrator.faults import parse_flag
from orchestrator.team import Team
from orchestrator.topology import Topology
from trainer.cli import add_dataclass_args, dataclass_from_args
from trainer.sweep import (
    GRIDS,
    Cell,
    SweepConfig,
    cell_faults,
    estimators,
    fresh_graphs,
    repo_path,
)

TOLERANCE = 1e-9


def check_real(
    cfg: SweepConfig, teams: int, runs_dir: str | Path | None = None
) -> tuple[float, int]:
    """Run ``teams`` graphs of the sweep per axis value as real teams with the cell's faults;
    returns the largest |real - batch| local estimate and how many estimates were compared."""
    if cfg.axis not in ("drop", "kill", "size", "rounds"):
        raise ValueError(f"real teams compare drops and kills, not {cfg.axis}")
    values = cfg.values or (GRIDS.get(cfg.axis) or (cfg.classical_rounds,))
    worst, compared = 0.0, 0
    tmp = Path(runs_dir or tempfile.mkdtemp(prefix="sweep-check-"))
    cells = estimators(cfg)
    paper, general = load_weights(repo_path(cfg.paper)), load_weights(repo_path(cfg.weights))
    for v in values:
        size = int(v) if cfg.axis == "size" else cfg.size
        adjs, lam2 = fresh_graphs(cfg, size, {})
        ids = tuple(str(i) for i in range(size))
        for g in range(min(teams, adjs.shape[0])):
            adj, seed = adjs[g], cfg.run_seed + g
            links = [(ids[i], ids[j]) for i in range(size) for j in range(i + 1, size) if adj[i, j]]
            topo = Topology.build(ids, links, name=f"sweep{size}")
            for name in ("classical", "learned"):
                cell = Cell(float(v), name, 0, size)
                fn, rounds = cells[name]
                if name == "learned":  # --weights auto's choice, as the sweep's `auto` makes it
                    inside = not range_reasons(adj, paper.envelope)
                    rounds = (paper if inside else general).config.steps
                faults, _ = cell_faults(cfg, cell, adj, ids, seed, float(lam2[g]))
                want, _ = fn(adj, ids, seed, faults)
                opts = {"estimator": "classical", "rounds": rounds} if name == "classical" else {}
                team = Team(topo).configure(
                    seed=seed, runs_dir=tmp, picture=False, agree_rounds=0, **opts
                )
                if faults.get("drop"):
                    team.add(parse_flag("drop", f"robot=*,p={faults['drop']}"))
                for r in faults.get("killed", ()):
                    team.add(parse_flag("kill", f"robot={r},round={rounds // 2}"))
                summary = team.run()
                for k, rid in enumerate(ids):
                    got = summary.robots[rid]["estimate"]
                    if np.isnan(want[k]):
                        assert got is None, (rid, got)
                        continue
                    worst = max(worst, abs(float(got) - float(want[k])))
                    compared += 1
                if cfg.progress:
                    print(
                        f"real team: {cfg.axis} {v:g}, graph {g}, {name}: largest difference "
                        f"{worst:.2e} so far",
                        file=sys.stderr,
                        flush=True,
                    )
    return worst, compared


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    p.add_argument("--teams", type=int, default=3, help="real teams per axis value (default 3)")
    add_dataclass_args(p, SweepConfig)
    ns = p.parse_args(argv)
    if ns.teams < 1:
        p.error("--teams must be at least 1")
    worst, compared = check_real(dataclass_from_args(SweepConfig, ns), ns.teams)
    print(f"real teams against the batch form: {compared} estimates, largest difference "
          f"{worst:.2e}")  # fmt: skip
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    sys.exit(main())
