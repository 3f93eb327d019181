"""Per-graph accuracy of what `orchestrator run` gives, family by family, beside the exact
flood estimator's rounds and bytes, and how well its warnings and error bars tell a bad
answer: the figures of docs/trust.md.

    .venv/bin/python benchmarks/trust_table.py [--count 20] [--sizes 10 25 50 100]

For every family of agent/formations.py and every size, ``--count`` fresh connected graphs
(seeded: ``--seed``), and per graph:

* the default learned estimate (``--weights auto``: the paper's local-T8 inside its
  envelope, the general model elsewhere; the batch form, equal to real runs, fault-free):
  the agreed team estimate's relative error |est - lambda_2| / lambda_2, and the median over
  the graph's robots of their own estimates' relative error (``local``);
* the flood estimator's batch form (agent/flood.py `simulate`, the same code the robots run):
  whether every robot is exact to 1e-9, the rounds until every robot is exact (the hop
  diameter D), the rounds until the last robot stops, and the bytes each robot sends
  (every message encoded as on the wire);
* the run's warnings that say the answer may be off (orchestrator/results/trust.py): the
  ``envelope`` warning of the model auto runs (size, degrees, or a shape its calibration
  never saw: agent/interval.py), the ``interval`` warning (the agreed error bar is wider than
  +/- 25 %) and the ``bound`` warning (the agreed estimate is over 10 % above the upper bound
  the hop levels and degrees prove: agent/bounds.py): on how many graphs one fires (and the
  shape and bound ones alone), how many graphs missed by over 25 % without one ("silent"),
  and on how many of the graphs whose agreed estimate is within 10 % one fired; the proven
  bound over lambda_2 (median); and, for calibrated files (agent/interval.py), how often the
  agreed interval (cut at the bound, as summary.json's) holds lambda_2 (over graphs), how
  often a robot's own does (over robots), and the agreed interval's median half-width
  relative to the estimate (after the cut).

Printed per family and size: the median and 90th percentile over graphs of each error, the
median hop diameter, the learned estimate's rounds (T + the agreement's eccentricity + 1,
the median over graphs), and the flood's.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from agent import flood, formations
from agent.bounds import cut, team_bound
from agent.graphs import lambda2
from agent.interval import relative_width
from agent.weights import choose_auto, load_weights, outside_reasons
from orchestrator.results.trust import BOUND_MARGIN, INTERVAL_BOUND
from trainer.calibrate import eccentricities

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "weights" / "local-T8.l2w"
GENERAL = REPO / "weights" / "general.l2w"


class Learned:
    """One weights file as the robots run it, fault-free (the batch form): local estimates,
    the agreed estimate, and, with a calibration, both intervals (agent/interval.py)."""

    def __init__(self, path: Path) -> None:
        from trainer.export import model_from_weights

        self.weights = load_weights(path)
        self.model = model_from_weights(path)
        self.steps = self.weights.config.steps

    def __call__(self, adj: np.ndarray, ecc: np.ndarray):  # noqa: ANN204 - arrays
        import torch

        a = torch.from_numpy(adj[None].astype(np.float32))
        with torch.no_grad():
            out, pooled = (x.double() for x in self.model.readouts(a))
        local = self.model.to_estimate(out).numpy()[0]
        agreed = float(self.model.to_estimate(pooled.mean(dim=1)).numpy()[0])
        cal, n = self.weights.interval, len(adj)
        if cal is None:
            return local, agreed, None, None
        wide = ecc > self.steps if self.weights.config.uses_hops else np.zeros(n, bool)
        deg = adj.sum(axis=1).astype(int).tolist()
        ivs = np.array([cal.local(local[i], n, deg, bool(wide[i])) for i in range(n)])
        return local, agreed, ivs, cal.agreed(agreed, n, deg)


def one_graph(
    adj: np.ndarray, paper: Learned, general: Learned, no_flood: bool = False
) -> dict[str, float]:
    n = len(adj)
    lam = lambda2(adj.astype(np.float64))
    ecc = eccentricities(adj[None])[0]
    # --weights auto (agent/weights.py choose_auto)
    model = paper if choose_auto(paper.weights, general.weights, adj)[0] == "paper" else general
    local, agreed, local_iv, agreed_iv = model(adj, ecc)
    ids = [str(i) for i in range(n)]
    t0 = time.perf_counter()
    out = {} if no_flood else flood.simulate(ids, adj, 4 * n + 8, count_bytes=True)
    exact = all(o.estimate is not None and abs(o.estimate - lam) <= 1e-9 for o in out.values())
    agreed_err = abs(agreed - lam) / lam
    bound = team_bound(adj)
    # the interval warning reads the calibrated width; the summary's interval is cut at the bound
    wide_iv = agreed_iv is not None and relative_width(agreed_iv, agreed) > INTERVAL_BOUND
    if agreed_iv is not None:
        agreed_iv = cut(agreed_iv, bound)
    reasons = outside_reasons(adj, model.weights)
    shape = any("shape" in r for r in reasons)
    over = agreed > (1.0 + BOUND_MARGIN) * bound
    warned = float(wide_iv or bool(reasons) or over)
    nan = float("nan")
    return {
        "agreed": agreed_err,
        "warned": warned,
        "shape_warned": float(shape),
        "bound_warned": float(over),
        "bound_ratio": bound / lam,
        "silent_miss": float(agreed_err > 0.25 and not warned),
        "false_alarm": float(agreed_err <= 0.10 and warned),
        "good": float(agreed_err <= 0.10),
        "covered": nan if agreed_iv is None else float(agreed_iv[0] <= lam <= agreed_iv[1]),
        "local_covered": nan
        if local_iv is None
        else float(np.mean((local_iv[:, 0] <= lam) & (lam <= local_iv[:, 1]))),
        "halfwidth": nan if agreed_iv is None else relative_width(agreed_iv, agreed),
        "local": float(np.median(np.abs(local - lam) / lam)),
        "diameter": float(ecc.max()),
        "learned_rounds": float(model.steps + ecc.max() + 1),
        "flood_exact": float(exact),
        "flood_exact_rounds": float(
            max(((o.exact_round or 0) + 1 for o in out.values()), default=0)
        ),
        "flood_rounds": float(max((o.rounds for o in out.values()), default=0)),
        "flood_bytes": float(np.median([o.sent_bytes for o in out.values()])) if out else 0.0,
        "flood_msg_max": float(max((o.msg_bytes_max for o in out.values()), default=0)),
        "flood_s": time.perf_counter() - t0,
    }


def _mean(x: np.ndarray, median: bool = False) -> float:
    """The mean (or median) of the values that are not NaN; NaN when all are."""
    x = x[~np.isnan(x)]
    if not len(x):
        return float("nan")
    return float(np.median(x) if median else np.mean(x))


def _pct(x: float, width: int) -> str:
    return "-".rjust(width) if np.isnan(x) else f"{100 * x:{width - 1}.0f}%"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=20, help="graphs per family and size")
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50, 100])
    p.add_argument("--families", nargs="+", default=list(formations.FAMILIES))
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--general", type=Path, default=GENERAL, help="the general model's file")
    p.add_argument("--paper", type=Path, default=PAPER, help="the paper model's file")
    p.add_argument("--no-flood", action="store_true", help="skip the flood columns (faster)")
    ns = p.parse_args()
    paper, general = Learned(ns.paper), Learned(ns.general)
    trained = set((general.weights.envelope or {}).get("families", []))
    verdicts: list[str] = []
    print(
        f"{'family':>10} {'n':>4} {'graphs':>6}  {'agreed med':>10} {'p90':>6}  "
        f"{'local med':>9} {'p90':>6}  {'D':>4} {'learned rds':>11}  {'flood exact':>11} "
        f"{'rds exact':>9} {'rds stop':>8} {'bytes/robot':>11} {'msg max':>7}  "
        f"{'warned':>6} {'shape':>5} {'bound':>5} {'silent >25%':>11} {'warned <=10%':>12} "
        f"{'bound/lam':>9}  {'agreed cover':>12} "
        f"{'local cover':>11} {'+/- median':>10}",
        flush=True,
    )
    for fam in ns.families:
        for n in ns.sizes:
            rng = np.random.default_rng([ns.seed, n, formations.FAMILIES.index(fam)])
            rows = [one_graph(formations.draw(fam, n, rng)[0], paper, general, ns.no_flood)
                    for _ in range(ns.count)]  # fmt: skip
            col = {k: np.array([r[k] for r in rows]) for k in rows[0]}

            def q(k: str, p: float = 50) -> float:
                return float(np.percentile(col[k], p))  # noqa: B023

            print(
                f"{fam:>10} {n:>4} {len(rows):>6}  {100 * q('agreed'):9.1f}% "
                f"{100 * q('agreed', 90):5.1f}%  {100 * q('local'):8.1f}% "
                f"{100 * q('local', 90):5.1f}%  {q('diameter'):4.0f} "
                f"{q('learned_rounds'):11.0f}  {int(col['flood_exact'].sum()):>5}/{len(rows):<5} "
                f"{q('flood_exact_rounds'):9.0f} {q('flood_rounds'):8.0f} "
                f"{q('flood_bytes'):11.0f} {col['flood_msg_max'].max():7.0f}  "
                f"{int(col['warned'].sum()):>6} {int(col['shape_warned'].sum()):>5} "
                f"{int(col['bound_warned'].sum()):>5} {int(col['silent_miss'].sum()):>11} "
                f"{int(col['false_alarm'].sum()):>5}/{int(col['good'].sum()):<6} "
                f"{q('bound_ratio'):9.2f}  "
                f"{_pct(_mean(col['covered']), 12)} {_pct(_mean(col['local_covered']), 11)} "
                f"{_pct(_mean(col['halfwidth'], median=True), 10)}",
                flush=True,
            )
            verdicts += goals(fam, n, col, fam in trained, ns.no_flood)
    print(f"\ngoals (issue 24, point 7) not met: {len(verdicts)}")
    for line in verdicts:
        print(f"  {line}")


def goals(fam: str, n: int, col: dict, trained: bool, no_flood: bool) -> list[str]:
    """The cell's unmet goals: on a trained family agreed median <= 10 %, p90 <= 25 %, local
    median <= 15 %; on every family interval coverage 85-95 %, no miss over 25 % without a
    warning, warnings on at most 10 % of the graphs within 10 %; the flood exact."""
    out = []
    where = f"{fam} {n}{'' if trained else ' (held out)'}"
    if trained:
        med, p90 = np.median(col["agreed"]), np.percentile(col["agreed"], 90)
        if med > 0.10 or p90 > 0.25:
            out.append(f"{where}: agreed median {100 * med:.1f} %, p90 {100 * p90:.1f} %")
        if np.median(col["local"]) > 0.15:
            out.append(f"{where}: local median {100 * np.median(col['local']):.1f} %")
    cover = _mean(col["covered"])
    if not np.isnan(cover) and not 0.85 <= cover <= 0.95:
        out.append(f"{where}: agreed interval coverage {100 * cover:.0f} %")
    if col["silent_miss"].sum():
        out.append(f"{where}: {int(col['silent_miss'].sum())} miss(es) over 25 % with no warning")
    good = col["good"].sum()
    if good and col["false_alarm"].sum() > 0.10 * good:
        out.append(f"{where}: warned on {int(col['false_alarm'].sum())} of {int(good)} good graphs")
    if not no_flood and col["flood_exact"].sum() < len(col["flood_exact"]):
        out.append(f"{where}: flood not exact on every graph")
    return out


if __name__ == "__main__":
    main()
