"""The general model's tables and figure for weights/README.md (issue 10, point 5).

    .venv/bin/python scripts/general_table.py [--weights weights/general.l2w] [--count 100]

Fresh graphs (trainer/sizes.py: the general training distribution, never a training seed):
per graph (each graph's agreed error, and the median of its robots' own errors), the median
and 90th percentile over graphs of the relative error |est - lambda_2| / lambda_2, and the
MAE over robots, at sizes 4 .. 100 and per family, for the default model (its local and its
agreed estimate), the paper's local-T8 (local and agreed) and the constant predictor (one
value for every team: the median lambda_2 of the general model's training set). Then one
row per shipped topology (run seed 0, as `orchestrator run` uses), the error bars' coverage
per family and size for `--weights auto` (how often the agreed 90 % interval, cut at the
proven bound as summary.json's, holds lambda_2, over graphs; how often a robot's own does,
over robots; agent/interval.py), and the figure
docs/figures/rel_vs_size.png (median relative error against team size, rgg, with the 90th
percentile as a band). Prints markdown; ``--csv`` also writes the rows.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agent.inputs import random_inputs
from agent.model import NumpyGNN
from agent.weights import load_weights
from orchestrator.formats import load_topology
from trainer.sizes import (
    SIZES,
    Estimate,
    Row,
    SizeConfig,
    auto_estimator,
    constant_estimator,
    evaluate,
    fresh_sets,
    gnn_estimator,
    training_median,
    write_csv,
)

REPO = Path(__file__).resolve().parents[1]
TOPOLOGIES = ("ring10", "line10", "grid3x3", "rgg10", "rgg50")


def topology_rows(paths: dict[str, Path], constant: float) -> list[str]:
    lines = [
        "| topology | robots | lambda_2 | "
        + " | ".join(f"{n} local MAE | {n} agreed abs error" for n in paths)
        + " | constant |",
        "|---|---:|---:|" + "---:|---:|" * len(paths) + "---:|",
    ]
    models = {n: NumpyGNN(load_weights(p)) for n, p in paths.items()}
    for name in TOPOLOGIES:
        topo = load_topology(REPO / "topologies" / f"{name}.json")
        adj, lam = topo.adjacency(), topo.lambda2()
        cells = []
        for model in models.values():
            k = model.config.random_inputs
            rand = random_inputs(0, topo.ids, k) if k else None
            h = model.final_states(adj, rand)
            if model.config.readout != "global":
                hops = model.hop_inputs(adj)
                local = np.asarray(model.to_estimate(model.readout_local(h, hops)))
                pooled = model.agree_value(h, hops)
                agreed = float(model.to_estimate(float(np.mean(pooled))))
            else:
                local = np.full(len(topo), model.readout_global(h))
                agreed = float(local[0])
            cells.append(f"{np.abs(local - lam).mean():.4f} | {abs(agreed - lam):.4f}")
        lines.append(
            f"| {name} | {len(topo)} | {lam:.4f} | "
            + " | ".join(cells)
            + f" | {abs(constant - lam):.4f} |"
        )
    return lines


def once(fn: Estimate) -> Estimate:
    """``fn`` run once per batch of graphs: the auto estimator, the model's own columns and
    the coverage table read the same outputs."""
    seen: dict[int, tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]] = {}

    def run(adj: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if id(adj) not in seen:  # the batch is kept with its outputs: its id stays its own
            seen[id(adj)] = (adj, fn(adj, seeds))
        return seen[id(adj)][1]

    return run


def coverage_markdown(
    sets: dict, paper: Path, general: Path, runs: dict[str, Estimate]
) -> list[str]:
    """The coverage table: per family a row, per size a cell "agreed % / own %" for what
    ``--weights auto`` runs (agent/weights.py `choose_auto`), fault-free; ``runs``: the
    "paper" and "general" estimators (`once`: their outputs are the size tables')."""
    from agent.bounds import cut, team_bound
    from agent.weights import choose_auto
    from trainer.calibrate import eccentricities

    files = {"paper": load_weights(paper), "general": load_weights(general)}
    sizes = sorted({n for _, n in sets})
    out = ["| family | " + " | ".join(str(n) for n in sizes) + " |",
           "|---|" + "---:|" * len(sizes)]  # fmt: skip
    for family in dict.fromkeys(f for f, _ in sets):
        cells = []
        for n in sizes:
            adj, lam = sets[(family, n)].adj[n], sets[(family, n)].lam2[n]
            seeds = np.arange(len(lam))
            est = {k: fn(adj, seeds) for k, fn in runs.items()}
            ecc = eccentricities(adj)
            agreed_cover, own_cover = [], []
            for g in range(len(lam)):
                which = choose_auto(files["paper"], files["general"], adj[g])[0]
                w, (local, agreed) = files[which], est[which]
                if w.interval is None:
                    continue
                deg = adj[g].sum(axis=1).astype(int).tolist()
                lo, hi = cut(w.interval.agreed(agreed[g], n, deg), team_bound(adj[g]))
                agreed_cover.append(lo <= lam[g] <= hi)
                wide = ecc[g] > w.config.steps if w.config.uses_hops else np.zeros(n, bool)
                for i in range(n):
                    a, b = w.interval.local(local[g, i], n, deg, bool(wide[i]))
                    own_cover.append(a <= lam[g] <= b)
            cells.append(f"{100 * np.mean(agreed_cover):.0f} / {100 * np.mean(own_cover):.0f}"
                         if agreed_cover else "-")  # fmt: skip
        out.append(f"| {family} | " + " | ".join(cells) + " |")
    return out


def markdown(rows: list[Row]) -> list[str]:
    names = list(dict.fromkeys(r.estimator for r in rows))
    out = []
    for family in dict.fromkeys(r.family for r in rows):
        cell = {(r.size, r.estimator): r for r in rows if r.family == family}
        out.append(f"\n**{family}** (median / 90th percentile relative error; MAE)\n")
        out.append("| robots | " + " | ".join(names) + " |")
        out.append("|---:|" + "---:|" * len(names))
        for s in sorted({r.size for r in rows if r.family == family}):
            vals = [cell[(s, n)] for n in names]
            out.append(
                f"| {s} | "
                + " | ".join(f"{v.median_rel:.3f} / {v.p90_rel:.3f}; {v.mae:.3f}" for v in vals)
                + " |"
            )
    return out


def figure(rows: list[Row], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in dict.fromkeys(r.estimator for r in rows):
        rs = sorted(
            (r for r in rows if r.family == "rgg" and r.estimator == name), key=lambda r: r.size
        )
        sizes = [r.size for r in rs]
        (line,) = ax.plot(sizes, [r.median_rel for r in rs], marker="o", label=name)
        ax.fill_between(sizes, [r.median_rel for r in rs], [r.p90_rel for r in rs],
                        color=line.get_color(), alpha=0.12)  # fmt: skip
    ax.axhline(0.10, color="k", lw=0.8, ls="--", label="goal: median 10 %")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("robots")
    ax.set_ylabel("relative error |est - lambda_2| / lambda_2")
    ax.set_title("Random geometric teams (general distribution): median, band to p90")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=REPO / "weights" / "general.l2w")
    p.add_argument("--paper", type=Path, default=REPO / "weights" / "local-T8.l2w")
    p.add_argument("--count", type=int, default=100, help="graphs per family and size")
    p.add_argument(
        "--families", nargs="+", default=["rgg", "er", "ws"],
        help="graph families (trainer/data.py; the formations too, held-out ones included)",
    )  # fmt: skip
    p.add_argument(
        "--cache-dir", default="", help="dataset cache ('': data/cache/ in the checkout)"
    )
    p.add_argument("--csv", default="", help="also write the rows here")
    p.add_argument("--figure", type=Path, default=REPO / "docs" / "figures" / "rel_vs_size.png")
    ns = p.parse_args()
    constant = training_median(ns.weights, ns.cache_dir)
    cfg = SizeConfig(sizes=SIZES, count_per_size=ns.count, family=tuple(ns.families))
    sets = fresh_sets(cfg)
    models = {
        ns.weights.stem: once(gnn_estimator(ns.weights)),
        ns.paper.stem: once(gnn_estimator(ns.paper)),
    }
    estimators = {
        "auto": auto_estimator(
            [(ns.paper, models[ns.paper.stem])], models[ns.weights.stem], ns.weights
        ),
        **models,
        "constant": constant_estimator(constant),
    }
    rows = evaluate(estimators, sets)
    print(
        f"constant predictor: {constant:.4f} (median lambda_2 of {ns.weights.name}'s training set)"
    )
    print("\n".join(markdown(rows)))
    print()
    print(
        "\n".join(
            topology_rows(
                {ns.weights.stem: ns.weights, ns.paper.stem: ns.paper},
                constant,
            )
        )
    )
    print(
        "\n90 % error bars of --weights auto: % of graphs whose agreed interval holds lambda_2 "
        "/ % of robots whose own does\n"
    )
    runs = {"paper": models[ns.paper.stem], "general": models[ns.weights.stem]}
    print("\n".join(coverage_markdown(sets, ns.paper, ns.weights, runs)))
    if ns.csv:
        write_csv(rows, ns.csv)
    figure(rows, ns.figure)


if __name__ == "__main__":
    main()
