"""Who wins where: learned and classical estimators along one axis at a time (issue 13).

    python -m trainer sweep --axis rounds              # error against communication rounds
    python -m trainer sweep --axis size                # against team size (4 .. 100)
    python -m trainer sweep --axis drop                # against the drop probability
    python -m trainer sweep --axis kill                # against the fraction of robots killed
    python -m trainer sweep --axis stall               # against rounds a stalled robot misses
    python -m trainer sweep --axis speed               # tracking error against robot speed

Each cell (one axis value, one estimator) runs every estimator on ``--count`` fresh graphs
(trainer/sizes.py `fresh_sets`: the general model's distribution, seeds no training set uses)
in the batch form of a run with the cell's faults (agent/simulate.py: the agents' own step
functions in numpy; drop coins and random inputs from the run seed, so a real team with the
same seed gives the same numbers, which ``python benchmarks/sweep_real.py`` shows on a
sample: trainer imports no orchestrator). Errors are
relative, |estimate - lambda_2| / lambda_2 over robots and graphs (median, 90th percentile)
and the MAE, as in the size tables (`trainer.sizes.rel_stats`), each for the local estimate
and the agreed one. The estimators:

* ``learned``: the default of `orchestrator run` (``--weights auto``: the paper's local-T8
  inside its envelope, weights/general.l2w elsewhere; T = 8 or 16 rounds);
* ``local-T8``: the paper's model alone; on the rounds axis ``local-T2``, ``local-T4``,
  ``local-T8``, ``general-T2``, ``general-T4``, ``general-T8`` (weights/general.l2w's GRU
  read after 2, 4 and 8 rounds: readouts refitted on h(T'), `python -m trainer head
  --steps`) and ``general`` (weights/general.l2w alone, T = 16) each at its own T;
* ``classical``: the power iteration (agent/classical.py), ``--classical-rounds`` (default 200)
  rounds, and on the rounds axis each of ``--rounds-grid``;
* ``flood``: the exact estimator (agent/flood.py), at most 128 rounds (it stops by itself
  at its eccentricity + 2), and on the rounds axis capped at 1, 2, 4, ... 32 rounds (before
  closure its estimate is the part of the team it knows);
* ``constant``: one value for every team (the general training set's median lambda_2,
  stored: trainer/sizes.py `TRAINING_MEDIANS`; no training set is drawn or cached for it).

Defaults of the other axes: rgg teams of ``--size`` 10 robots, no faults. A kill removes
``round(fraction * n)`` robots (never a set that disconnects the rest: drawn again from the
seed) at the middle round of each estimator's own rounds; its error is against the surviving
team's lambda_2, over the survivors. A stall makes ``--stall-fraction`` of the robots miss
``value`` rounds from the middle round on (their neighbours do not hear them: what a SIGSTOP
of that many round timeouts does; a real stall is timed in ms, so only drops and kills are
bit-reproducible).

The speed axis is a moving team's tracking (agent/world.py, agent/motion.py): graph g's
``--size`` robots start uniform in the unit square (drawn again until connected under
``--radius``; the same starts at every speed) and move by random waypoint in the unit square
at the cell's speed (``--pause-s`` at each waypoint; speed 0: they stay put), round r at t = r
x ``--period-ms``, ``--moving-rounds`` rounds, the waypoints from run seed run_seed + g. The
estimators run on the changing graph in the batch form of a moving run (agent/simulate.py
`Heard.moving`: only round r's links deliver; checked against real processes by
tests/orchestrator/test_orch_moving_batch.py): ``flood`` (relinked every round, never
stopping), ``classical`` (``--moving-rounds`` rounds of power iteration), and the learned
``general`` (weights/general.l2w, T = 16), ``general-T4`` and ``local-T8`` in windows of their
T (h restarts from the window's first round, each window's last round is its answer). A robot
holds its latest answer (orchestrator/results/tracking.py `held`); per round, the robots'
median of what they hold is scored against that round's lambda_2: relatively on connected
rounds, by the absolute error (the truth is 0) on disconnected ones; rounds before
``--warmup`` are not scored (every estimator holds an answer from round 15 on). Per graph the
median over its scored connected rounds (and, apart, over its disconnected ones); the rows
give the median and 90th percentile over graphs (kind ``connected``: relative error;
``disconnected``: absolute error, over graphs with such rounds), ``mae`` the median over
graphs of the connected rounds' median absolute error, ``robots`` the rounds scored.

Rows go to ``OUT/sweep-<axis>.csv`` as each cell finishes (``--out``, default
runs/sweep); a rerun with the same options skips the cells already there (resumable), and
``OUT/sweep-<axis>.png`` plots median error (band to the 90th percentile) against the axis.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from agent.config import FLOOD_ROUNDS
from agent.graphs import lambda2
from trainer.cli import add_dataclass_args, arg, dataclass_from_args
from trainer.sizes import SizeConfig, fresh_sets, rel_stats

REPO = Path(__file__).resolve().parents[1]
AXES = ("rounds", "size", "drop", "kill", "stall", "speed")
GRIDS = {
    "size": (4, 6, 8, 10, 15, 20, 30, 50, 75, 100),
    "drop": (0.0, 0.05, 0.1, 0.2, 0.3, 0.5),
    "kill": (0.0, 0.1, 0.2, 0.3),
    "stall": (0, 1, 2, 4, 8),
    "speed": (0.0, 0.01, 0.02, 0.05, 0.1, 0.2),
}
#: the speed axis's estimators (a learned model by its file in weights/)
SPEED_ESTIMATORS = ("flood", "classical", "general", "general-T4", "local-T8")
#: options only the speed axis reads (left out of the other axes' options record, so their
#: resumable sweeps still resume)
SPEED_OPTIONS = ("period_ms", "moving_rounds", "radius", "pause_s", "warmup")
#: the shipped general GRU read after 2, 4 and 8 rounds (`python -m trainer head --steps`)
GENERAL_T = ("general-T2", "general-T4", "general-T8")
ROUNDS_GRID = (4, 8, 16, 32, 64, 128, 256, 512, 1024)
FLOOR = 1e-6  # the figures' lowest error (a converged classical estimate is ~1e-7)
FIELDS = (
    "axis", "value", "estimator", "kind", "rounds", "family", "size",
    "median_rel", "p90_rel", "mae", "graphs", "robots",
)  # fmt: skip


@dataclass
class SweepConfig:
    """Options of `python -m trainer sweep` (each is a --flag)."""

    axis: str = arg("rounds", "rounds, size, drop, kill, stall or speed")
    values: tuple[float, ...] = arg((), "the axis values (default: the axis's grid)")
    count: int = arg(50, "fresh graphs per cell")
    family: str = arg("rgg", "graph family of the teams")
    size: int = arg(10, "team size on every axis but size")
    seed: int = arg(515151, "base seed of the fresh graphs")
    run_seed: int = arg(0, "seed of graph g's run: run_seed + g (drop coins, random inputs)")
    classical_rounds: int = arg(200, "the classical estimator's rounds (not on the rounds axis)")
    rounds_grid: tuple[int, ...] = arg(ROUNDS_GRID, "the classical rounds on the rounds axis")
    stall_fraction: float = arg(0.2, "robots that stall, on the stall axis")
    period_ms: float = arg(500.0, "speed axis: the round period, ms")
    moving_rounds: int = arg(64, "speed axis: rounds per run (a multiple of 16)")
    radius: float = arg(0.45, "speed axis: the radio range in the unit square")
    pause_s: float = arg(0.0, "speed axis: the wait at each waypoint, s")
    warmup: int = arg(16, "speed axis: rounds not scored at the start")
    weights: str = arg("weights/general.l2w", "the general model")
    paper: str = arg("weights/local-T8.l2w", "the paper's local-T8")
    constant: float = arg(0.0, "the constant predictor (0: the general training set's median)")
    out: str = arg("runs/sweep", "where sweep-<axis>.csv and .png go")
    progress: bool = arg(True, "one line per cell on stderr")


#: one estimator on one graph: (adjacency, ids, run seed, faults) -> (local [n], agreed [n]),
#: NaN for robots without an estimate (killed)
Estimator = Callable[[np.ndarray, tuple[str, ...], int, dict], tuple[np.ndarray, np.ndarray]]


def _heard(adj: np.ndarray, ids: tuple[str, ...], seed: int, faults: dict, steps: int):
    from agent.simulate import Heard

    mid = steps // 2
    late = {r: (mid, mid + int(faults.get("stall", 0))) for r in faults.get("stalled", ())}
    return Heard(
        ids,
        adj,
        seed=seed,
        drop_p=float(faults.get("drop", 0.0)),
        killed={r: mid for r in faults.get("killed", ())},
        late=late,
    )


def gnn(path: str | Path) -> tuple[Estimator, int, object]:
    """A weights file as a sweep estimator (numpy, agent/simulate.py), its T, its weights."""
    from agent.inputs import random_inputs
    from agent.model import NumpyGNN
    from agent.simulate import agreed, gnn_readouts
    from agent.weights import load_weights

    weights = load_weights(path)
    model = NumpyGNN(weights)
    steps, k = weights.config.steps, weights.config.random_inputs

    def run(adj, ids, seed, faults):
        heard = _heard(adj, ids, seed, faults, steps)
        rand = random_inputs(seed, ids, k) if k else None
        readouts, pooled = gnn_readouts(model, heard, steps, rand, size=len(ids))
        local = np.asarray(model.to_estimate(readouts), dtype=np.float64)
        local[~heard.alive()] = np.nan
        return local, agreed(pooled, heard, model.to_estimate)

    return run, steps, weights


def classical(rounds: int) -> Estimator:
    from agent.classical import PowerIteration, start_value
    from agent.simulate import agreed, classical_run

    algo = PowerIteration(rounds)

    def run(adj, ids, seed, faults):
        algo.team_size = len(ids)
        heard = _heard(adj, ids, seed, faults, rounds)
        local = np.asarray(classical_run(algo, heard, [start_value(seed, r) for r in ids]))
        return local, agreed(np.nan_to_num(local), heard, algo.to_estimate)

    return run


def flood_estimator(rounds: int) -> Estimator:
    """The exact estimator (agent/flood.py, its batch form) capped at ``rounds`` rounds. Its
    faults land at the middle of its own fault-free run (hop diameter + 2 rounds), as every
    estimator's land at the middle of its rounds; it has no agreement (its estimate is
    already the team's), so its agreed estimate is its own."""
    from agent import flood
    from trainer.calibrate import eccentricities

    def run(adj, ids, seed, faults):
        own = int(eccentricities(adj[None])[0].max()) + 2
        heard = _heard(adj, ids, seed, faults, own)
        killed = {r: own // 2 for r in faults.get("killed", ())}
        out = flood.simulate(list(ids), adj, rounds, heard, killed)
        local = np.array(
            [np.nan if r not in out or out[r].estimate is None else out[r].estimate for r in ids]
        )
        return local, local.copy()

    return run


def auto(paper: tuple[Estimator, object], general: tuple[Estimator, object]) -> Estimator:
    """``--weights auto``: agent/weights.py `choose_auto` (the paper model only inside its
    envelope, then the narrower calibrated error bar)."""
    from agent.weights import choose_auto

    fn, weights = paper
    gen_fn, gen_weights = general

    def run(adj, ids, seed, faults):
        which = choose_auto(weights, gen_weights, adj)[0]  # type: ignore[arg-type]
        return (fn if which == "paper" else gen_fn)(adj, ids, seed, faults)

    return run


def constant(value: float) -> Estimator:
    def run(adj, ids, seed, faults):
        alive = np.array([r not in faults.get("killed", ()) for r in ids])
        out = np.where(alive, value, np.nan)
        return out, out.copy()

    return run


def kill_set(adj: np.ndarray, ids: tuple[str, ...], count: int, seed: int) -> tuple[str, ...]:
    """``count`` robots whose removal leaves the rest connected, drawn from ``seed``."""
    from agent.inputs import uniform

    if count <= 0:
        return ()
    n = len(ids)
    for attempt in range(200):
        order = sorted(range(n), key=lambda k: uniform("l2gnn-sweep-kill", seed, attempt, k))
        gone = set(order[:count])
        keep = [k for k in range(n) if k not in gone]
        sub = adj[np.ix_(keep, keep)]
        if len(keep) >= 2 and lambda2(sub) > 0.0:  # connected
            return tuple(ids[k] for k in sorted(gone))
    raise ValueError(f"no {count} robots of this team leave the rest connected")


def estimators(cfg: SweepConfig) -> dict[str, tuple[Estimator, int]]:
    """The cells' estimators with their rounds."""
    general, general_steps, general_w = gnn(repo_path(cfg.weights))
    paper_fn, paper_steps, paper_w = gnn(repo_path(cfg.paper))
    value = cfg.constant or training_constant(cfg)
    out = {
        "learned": (auto((paper_fn, paper_w), (general, general_w)), general_steps),
        "local-T8": (paper_fn, paper_steps),
        "classical": (classical(cfg.classical_rounds), cfg.classical_rounds),
        "flood": (flood_estimator(FLOOD_ROUNDS), FLOOD_ROUNDS),
        "constant": (constant(value), 0),
    }
    return out


def repo_path(text: str) -> Path:
    path = Path(text)
    return path if path.is_absolute() or path.exists() else REPO / path


def training_constant(cfg: SweepConfig) -> float:
    from trainer.sizes import training_median

    return training_median(repo_path(cfg.weights))


@dataclass(frozen=True)
class Cell:
    value: float
    estimator: str
    rounds: int
    size: int


def plan_cells(cfg: SweepConfig) -> list[Cell]:
    values = cfg.values or (ROUNDS_GRID if cfg.axis == "rounds" else GRIDS[cfg.axis])
    cells = []
    if cfg.axis == "rounds":
        for r in cfg.values or cfg.rounds_grid:
            cells.append(Cell(float(r), "classical", int(r), cfg.size))
        for r in (1, 2, 4, 6, 8, 12, 16, 24, 32):  # the flood is exact by the hop diameter
            cells.append(Cell(float(r), "flood", r, cfg.size))
        for name in ("local-T2", "local-T4", "local-T8", *GENERAL_T, "general"):
            cells.append(Cell(0.0, name, 0, cfg.size))  # at their own T
        return cells
    if cfg.axis == "speed":
        return [Cell(float(v), name, 0, cfg.size) for v in values for name in SPEED_ESTIMATORS]
    for v in values:
        size = int(v) if cfg.axis == "size" else cfg.size
        for name in ("learned", "local-T8", "classical", "flood", "constant"):
            cells.append(Cell(float(v), name, 0, size))
    return cells


def run_cell(cfg: SweepConfig, cell: Cell, graphs, cache: dict) -> list[dict]:
    """The rows (local and agreed) of one cell."""
    if cfg.axis == "speed":
        return speed_cell(cfg, cell, cache)
    adjs, lam2 = graphs
    if cfg.axis == "rounds" and cell.estimator == "classical":
        fn, rounds = classical(cell.rounds), cell.rounds
    elif cfg.axis == "rounds" and cell.estimator == "flood":
        fn, rounds = flood_estimator(cell.rounds), cell.rounds
    elif cfg.axis == "rounds" and cell.estimator.startswith(("local-T", "general-T")):
        fn, rounds, _ = gnn(REPO / "weights" / f"{cell.estimator}.l2w")
    elif cell.estimator == "general":
        fn, rounds, _ = gnn(repo_path(cfg.weights))
    else:
        if "estimators" not in cache:
            cache["estimators"] = estimators(cfg)
        fn, rounds = cache["estimators"][cell.estimator]
    n = adjs.shape[1]
    ids = tuple(str(i) for i in range(n))
    local_err, agreed_err, truth_rows = [], [], []
    for g in range(adjs.shape[0]):
        adj = adjs[g]
        seed = cfg.run_seed + g
        faults, truth = cell_faults(cfg, cell, adj, ids, seed, float(lam2[g]))
        local, agreed = fn(adj, ids, seed, faults)
        keep = ~np.isnan(local)
        local_err.append(local[keep])
        agreed_err.append(agreed[keep])
        truth_rows.append(np.full(int(keep.sum()), truth))
    y = np.concatenate(truth_rows)
    rows = []
    for kind, est in (("local", local_err), ("agreed", agreed_err)):
        if cell.estimator == "constant" and kind == "agreed":
            continue
        med, p90, mae = rel_stats(np.concatenate(est), y)
        rows.append(
            {
                "axis": cfg.axis, "value": cell.value, "estimator": cell.estimator,
                "kind": kind, "rounds": rounds, "family": cfg.family, "size": n,
                "median_rel": med, "p90_rel": p90, "mae": mae,
                "graphs": adjs.shape[0], "robots": int(len(y)),
            }
        )  # fmt: skip
    return rows


def cell_faults(cfg, cell, adj, ids, seed, lam2) -> tuple[dict, float]:
    """The cell's faults for graph g and the truth its errors are against."""
    v = cell.value
    if cfg.axis == "drop":
        return {"drop": v}, lam2
    if cfg.axis == "kill":
        gone = kill_set(adj, ids, int(round(v * len(ids))), seed)
        if not gone:
            return {}, lam2
        keep = [k for k, r in enumerate(ids) if r not in gone]
        return {"killed": gone}, lambda2(adj[np.ix_(keep, keep)])
    if cfg.axis == "stall":
        from agent.inputs import uniform

        count = int(round(cfg.stall_fraction * len(ids)))
        order = sorted(ids, key=lambda r: uniform("l2gnn-sweep-stall", seed, r))
        return {"stall": int(v), "stalled": tuple(order[:count])}, lam2
    return {}, lam2


def moving_starts(cfg: SweepConfig, g: int) -> np.ndarray:
    """Graph g's start positions [n, 2]: uniform in the unit square, drawn again until the
    team is connected under ``cfg.radius``."""
    from agent.graphs import geometric_links

    rng = np.random.default_rng([cfg.seed, g])
    for _ in range(10_000):
        pos = rng.uniform(0.0, 1.0, size=(cfg.size, 2))
        if lambda2(geometric_links(pos, cfg.radius)) > 0.0:
            return pos
    raise ValueError(f"no connected team of {cfg.size} robots with range {cfg.radius}")


def moving_team(cfg: SweepConfig, speed: float, g: int):
    """Graph g's timeline at ``speed`` (agent/world.py `Timeline`) and its `Heard`."""
    from agent.motion import Arena, waypoint_paths
    from agent.simulate import Heard
    from agent.world import timeline

    ids = tuple(str(i) for i in range(cfg.size))
    starts = moving_starts(cfg, g)
    period_s = cfg.period_ms / 1000.0
    if speed > 0:
        box = Arena.of((0.0, 0.0, 1.0, 1.0))
        paths = waypoint_paths(ids, starts, box, speed, cfg.pause_s, cfg.run_seed + g)
        tl = timeline(paths, ids, cfg.radius, period_s, cfg.moving_rounds)
    else:  # at rest: every round the start graph
        from agent.world import graphs_of

        pos = np.repeat(starts[None], cfg.moving_rounds, axis=0)
        tl = graphs_of(ids, pos, cfg.radius, period_s)
    per = [tl.adjacency(r) for r in range(tl.rounds)]
    return tl, Heard.moving(ids, per, seed=cfg.run_seed + g)


def moving_estimates(cfg: SweepConfig, name: str, heard, seed: int, cache: dict) -> np.ndarray:
    """[rounds, n] what each robot holds after each round (NaN: nothing yet): the batch form
    of a moving run (agent/simulate.py) of estimator ``name``."""
    from agent import simulate
    from agent.classical import PowerIteration, start_value
    from agent.inputs import random_inputs

    rounds, ids = cfg.moving_rounds, heard.ids
    if name == "flood":
        return held_values(simulate.flood_moving(heard, rounds), None)
    if name == "classical":
        algo = PowerIteration(rounds, len(ids))
        starts = [start_value(seed, r) for r in ids]
        _, rows = simulate.classical_run(algo, heard, starts, history=True)
        return held_values(np.asarray(rows), None)
    if name not in cache:
        from agent.model import NumpyGNN
        from agent.weights import load_weights

        files = {"general": repo_path(cfg.weights), "local-T8": repo_path(cfg.paper)}
        weights = load_weights(files.get(name, REPO / "weights" / f"{name}.l2w"))
        cache[name] = (NumpyGNN(weights), weights.config)
    model, config = cache[name]
    k = config.random_inputs
    rand = random_inputs(seed, ids, k) if k else None
    est = simulate.gnn_moving(model, heard, rounds, rand, size=len(ids))
    return held_values(est, config.steps)


def held_values(estimates: np.ndarray, window: int | None) -> np.ndarray:
    """[rounds, n] what each robot holds (orchestrator/results/tracking.py `held`): its latest
    estimate that is an answer (a learned model's: each window's last round), NaN before."""
    out = np.full(estimates.shape, np.nan)
    cur = np.full(estimates.shape[1], np.nan)
    for t in range(estimates.shape[0]):
        if window is None or t % window == window - 1:
            row = estimates[t]
            cur = np.where(np.isfinite(row), row, cur)
        out[t] = cur
    return out


def tracking_errors(held: np.ndarray, truth: np.ndarray, warmup: int):
    """Per scored round (from ``warmup``) the robots' median's error: (relative errors of the
    connected rounds, absolute errors of their absolute error, absolute errors of the
    disconnected rounds); a round where no robot holds anything is not scored."""
    rel, abs_on, dark = [], [], []
    for t in range(warmup, held.shape[0]):
        vals = held[t][np.isfinite(held[t])]
        if not len(vals):
            continue
        med = float(np.median(vals))
        if truth[t] > 0:
            rel.append(abs(med - truth[t]) / truth[t])
            abs_on.append(abs(med - truth[t]))
        else:
            dark.append(abs(med))
    return rel, abs_on, dark


def speed_cell(cfg: SweepConfig, cell: Cell, cache: dict) -> list[dict]:
    """The rows (connected, disconnected) of one speed cell (module docstring)."""
    if cfg.moving_rounds % 16 or cfg.moving_rounds <= cfg.warmup:
        raise ValueError("--moving-rounds must be a multiple of 16 and above --warmup")
    if cache.get("teams_of") != cell.value:  # the cells go speed by speed: one speed's teams
        cache["teams_of"], cache["teams"] = cell.value, {}
    teams = cache["teams"]
    per_graph: dict[str, list[float]] = {"rel": [], "abs": [], "dark": []}
    scored = {"on": 0, "off": 0}
    for g in range(cfg.count):
        if g not in teams:
            teams[g] = moving_team(cfg, cell.value, g)
        tl, heard = teams[g]
        held = moving_estimates(cfg, cell.estimator, heard, cfg.run_seed + g, cache)
        rel, abs_on, dark = tracking_errors(held, np.asarray(tl.lambda2), cfg.warmup)
        if rel:
            per_graph["rel"].append(float(np.median(rel)))
            per_graph["abs"].append(float(np.median(abs_on)))
        if dark:
            per_graph["dark"].append(float(np.median(dark)))
        scored["on"] += len(rel)
        scored["off"] += len(dark)

    def row(kind: str, values: list[float], mae: float, rounds_scored: int) -> dict:
        med = float(np.median(values)) if values else float("nan")
        p90 = float(np.percentile(values, 90)) if values else float("nan")
        return {
            "axis": "speed", "value": cell.value, "estimator": cell.estimator, "kind": kind,
            "rounds": cfg.moving_rounds, "family": "rgg-waypoint", "size": cfg.size,
            "median_rel": med, "p90_rel": p90, "mae": mae, "graphs": len(values),
            "robots": rounds_scored,
        }  # fmt: skip

    mae = float(np.median(per_graph["abs"])) if per_graph["abs"] else float("nan")
    dark = per_graph["dark"]
    dark_mae = float(np.median(dark)) if dark else float("nan")
    return [
        row("connected", per_graph["rel"], mae, scored["on"]),
        row("disconnected", dark, dark_mae, scored["off"]),
    ]


def fresh_graphs(cfg: SweepConfig, size: int, sets_cache: dict):
    if cfg.axis == "speed":
        return None
    if size not in sets_cache:
        spec = SizeConfig(
            sizes=(size,), family=(cfg.family,), count_per_size=cfg.count, seed=cfg.seed
        )
        gs = fresh_sets(spec)[(cfg.family, size)]
        sets_cache[size] = (gs.adj[size], gs.lam2[size])
    return sets_cache[size]


def _options(cfg: SweepConfig) -> dict:
    """The options a sweep's rows depend on (kept beside its CSV, checked on resume)."""
    skip = {"progress", "out", *(SPEED_OPTIONS if cfg.axis != "speed" else ())}
    return {k: v for k, v in asdict(cfg).items() if k not in skip}


def _done(path: Path, meta_path: Path, cfg: SweepConfig) -> list[dict]:
    """Rows already in the CSV (a resumed sweep), if it was made with these options."""
    if not path.exists():
        return []
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else None
    if meta != json.loads(json.dumps(_options(cfg))):
        raise ValueError(
            f"{path} was made with other options ({meta_path}): pick another --out or delete it"
        )
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def sweep(cfg: SweepConfig) -> list[dict]:
    """Run (or resume) the sweep; returns every row; writes the CSV and the figure."""
    if cfg.axis not in AXES:
        raise ValueError(f"--axis must be one of {AXES}, not {cfg.axis!r}")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, meta_path = out / f"sweep-{cfg.axis}.csv", out / f"sweep-{cfg.axis}.json"
    rows = _done(csv_path, meta_path, cfg)
    done = {(float(r["value"]), r["estimator"]) for r in rows}
    meta_path.write_text(json.dumps(_options(cfg), indent=1))
    new = not csv_path.exists()
    cells = plan_cells(cfg)
    sets_cache: dict = {}
    cache: dict = {}
    with open(csv_path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        for k, cell in enumerate(cells, 1):
            if (cell.value, cell.estimator) in done:
                continue
            t0 = time.monotonic()
            cell_rows = run_cell(cfg, cell, fresh_graphs(cfg, cell.size, sets_cache), cache)
            for r in cell_rows:
                writer.writerow(r)
            f.flush()
            rows += cell_rows
            if cfg.progress:
                first = cell_rows[0]
                print(
                    f"cell {k}/{len(cells)}: {cfg.axis} {cell.value:g} {cell.estimator}: "
                    f"median rel {first['median_rel']:.3f} ({time.monotonic() - t0:.1f} s)",
                    file=sys.stderr,
                    flush=True,
                )
    if cfg.axis == "speed":
        speed_figure(rows, cfg, out / "sweep-speed.png")
    else:
        figure(rows, cfg.axis, out / f"sweep-{cfg.axis}.png")
    return rows


def speed_figure(rows: list[dict], cfg: SweepConfig, path: Path) -> None:
    """The speed sweep: the tracking error against the robots' speed, per estimator (left:
    connected rounds, relative; right: disconnected rounds, absolute)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    titles = {"connected": "connected rounds: |median - lambda_2| / lambda_2",
              "disconnected": "disconnected rounds: |median| (lambda_2 = 0)"}  # fmt: skip
    for ax, kind in zip(axes, ("connected", "disconnected"), strict=True):
        for name in dict.fromkeys(r["estimator"] for r in rows):
            rs = sorted(
                (r for r in rows if r["estimator"] == name and r["kind"] == kind
                 and np.isfinite(float(r["median_rel"]))),
                key=lambda r: float(r["value"]),
            )  # fmt: skip
            if not rs:
                continue
            x = np.array([float(r["value"]) for r in rs])
            med = np.maximum([float(r["median_rel"]) for r in rs], FLOOR)
            p90 = np.maximum([float(r["p90_rel"]) for r in rs], FLOOR)
            (line,) = ax.plot(x, med, "o-", label=name)
            ax.fill_between(x, med, p90, color=line.get_color(), alpha=0.12)
        ax.set_yscale("log")
        ax.set_xscale("symlog", linthresh=0.01)
        ax.set_xlim(left=0.0)
        ax.set_xlabel("robot speed (units/s; random waypoint in the unit square)")
        ax.set_title(titles[kind], fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("error (per graph: median over rounds)\nmedian over graphs, band to p90")
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"speed sweep: {cfg.size} robots, range {cfg.radius:g}, {cfg.moving_rounds} rounds of "
        f"{cfg.period_ms:g} ms (scored from round {cfg.warmup}), {cfg.count} graphs "
        f"(values below {FLOOR:g} drawn at {FLOOR:g})",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def figure(rows: list[dict], axis: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, kind in zip(axes, ("local", "agreed"), strict=True):
        names = dict.fromkeys(r["estimator"] for r in rows)
        for name in names:
            rs = [r for r in rows if r["estimator"] == name and r["kind"] in (kind, "local")]
            rs = [r for r in rs if r["kind"] == kind or name == "constant"]
            if not rs:
                continue
            xs = [float(r["rounds"] if axis == "rounds" else r["value"]) for r in rs]
            order = np.argsort(xs)
            x = np.array(xs)[order]
            med = np.array([float(r["median_rel"]) for r in rs])[order]
            p90 = np.array([float(r["p90_rel"]) for r in rs])[order]
            if name == "constant" and axis == "rounds":
                continue
            med, p90 = np.maximum(med, FLOOR), np.maximum(p90, FLOOR)
            label = name
            if name == "classical" and axis != "rounds":
                label = f"classical ({rs[0]['rounds']} rounds)"
            elif name == "learned":
                label = "learned (--weights auto)"
            if len(x) > 1:
                (line,) = ax.plot(x, med, "o-", label=label)
                ax.fill_between(x, med, p90, color=line.get_color(), alpha=0.12)
            else:  # one point (a learned model at its own T): a bar up to the p90
                ax.errorbar(x, med, yerr=[[0.0], p90 - med], fmt="s", capsize=3, label=label)
        ax.set_yscale("log")
        if axis in ("rounds", "size"):
            ax.set_xscale("log")
        ax.set_xlabel({"rounds": "communication rounds (model rounds)", "size": "robots",
                       "drop": "drop probability", "kill": "fraction of robots killed",
                       "stall": "rounds a stalled robot misses",
                       "speed": "robot speed"}[axis])  # fmt: skip
        ax.set_title(f"{kind} estimate")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative error (median; band or bar to p90)")
    fig.suptitle(
        f"{axis} sweep: |est - lambda_2| / lambda_2 (values below {FLOOR:g} drawn at {FLOOR:g})",
        fontsize=10,
    )
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def format_rows(rows: list[dict]) -> str:
    lines = [
        f"{'value':>8} {'estimator':>10} {'kind':>12} {'rounds':>6} {'median':>8} "
        f"{'p90':>8} {'MAE':>8}"
    ]
    for r in rows:
        lines.append(
            f"{float(r['value']):8g} {r['estimator']:>10} {r['kind']:>12} {int(r['rounds']):6d} "
            f"{float(r['median_rel']):8.4f} {float(r['p90_rel']):8.4f} {float(r['mae']):8.4f}"
        )
    return "\n".join(lines)


def _cmd(ns: argparse.Namespace) -> int:
    cfg = dataclass_from_args(SweepConfig, ns)
    rows = sweep(cfg)
    print(format_rows(rows))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep", help="error of learned and classical estimators along one axis (CSV, PNG)"
    )
    add_dataclass_args(p, SweepConfig)
    p.set_defaults(fn=_cmd)
