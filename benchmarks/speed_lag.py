"""Where a learned model's tracking error on a moving team comes from: the speed sweep's
teams (trainer/sweep.py ``--axis speed``), each model three ways.

    python benchmarks/speed_lag.py --count 50 --speeds 0.01 0.05 0.2

* ``moving``: the model in windows of its T on the changing graph (the sweep's number);
* ``lagged truth``: the exact lambda_2 of each window's first round, held as a robot holds
  its window's answer (through the next window): the error of a perfect estimator with the
  same lag;
* ``frozen``: the model re-run for T rounds on round r's graph alone, every scored round r:
  its error without the lag or graphs changing inside a window;
* ``carried``: the model never restarted: h(0) from round 0's degree, then every round's
  step on that round's links, and from round T - 1 on every round's readout an answer (the
  issue's "continuously with its state carried over"; a model that reads hop profiles has
  no such form: its ball would cover the team and never shrink, so it is not run).

Per graph the median over its connected rounds from round ``--warmup`` (the sweep's
scoring), then the median and 90th percentile over graphs.
"""

from __future__ import annotations

import argparse

import numpy as np

from agent.inputs import random_inputs
from agent.model import NumpyGNN
from agent.simulate import Heard, gnn_readouts
from agent.weights import load_weights
from trainer.sweep import REPO, SweepConfig, moving_estimates, moving_team, tracking_errors

MODELS = {
    "local-T8": "weights/local-T8.l2w",
    "local-T4": "weights/local-T4.l2w",
    "general": "weights/general.l2w",
}


def carried(model: NumpyGNN, heard: Heard, rounds: int, rand: np.ndarray | None) -> np.ndarray:
    """[rounds, n] the ``carried`` way (module docstring); NaN before round T - 1."""
    steps = int(model.config.steps)
    deg = (heard.links(0) > 0).sum(axis=1).astype(np.float64)
    h = model.initial_state(deg, rand, size=len(heard.ids))
    mean = model.config.aggregation == "mean"
    out = np.full((rounds, len(heard.ids)), np.nan)
    for t in range(rounds):
        mask = heard.mask(t)
        op = mask / np.maximum(mask.sum(axis=1, keepdims=True), 1.0) if mean else mask
        h = model.update(op @ model.message(h), h)
        if t >= steps - 1:
            out[t] = np.asarray(model.to_estimate(model.readout_local(h)), dtype=np.float64)
    return out


def lagged(truth: np.ndarray, window: int) -> np.ndarray:
    """[rounds, 1] the truth of the first round of the latest window that has ended."""
    out = np.full((len(truth), 1), np.nan)
    for t in range(window - 1, len(truth)):
        out[t] = truth[(t + 1) // window * window - window]
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--count", type=int, default=50)
    p.add_argument("--speeds", type=float, nargs="+", default=[0.01, 0.05, 0.2])
    p.add_argument("--warmup", type=int, default=16)
    args = p.parse_args()
    cfg = SweepConfig(axis="speed", count=args.count, warmup=args.warmup)
    print("speed  model     way            median     p90")
    for speed in args.speeds:
        teams = [moving_team(cfg, speed, g) for g in range(cfg.count)]
        for name, path in MODELS.items():
            weights = load_weights(REPO / path)
            model, steps, k = NumpyGNN(weights), weights.config.steps, weights.config.random_inputs
            ways: dict[str, list[float]] = {"moving": [], "lagged truth": [], "frozen": []}
            if not model.uses_hops:
                ways["carried"] = []
            for g, (tl, heard) in enumerate(teams):
                seed = cfg.run_seed + g
                truth = np.asarray(tl.lambda2)
                frozen = np.full((tl.rounds, len(tl.ids)), np.nan)
                rand = random_inputs(seed, heard.ids, k) if k else None
                for t in range(cfg.warmup, tl.rounds):
                    still = Heard(heard.ids, heard.links(t))
                    readout, _ = gnn_readouts(model, still, steps, rand, size=len(tl.ids))
                    frozen[t] = np.asarray(model.to_estimate(readout))
                held = {
                    "moving": moving_estimates(cfg, name, heard, seed, {}),
                    "lagged truth": lagged(truth, steps),
                    "frozen": frozen,
                }
                if "carried" in ways:
                    held["carried"] = carried(model, heard, tl.rounds, rand)
                for way, values in held.items():
                    rel, _, _ = tracking_errors(values, truth, cfg.warmup)
                    if rel:
                        ways[way].append(float(np.median(rel)))
            for way, errs in ways.items():
                med, p90 = np.median(errs), np.percentile(errs, 90)
                print(f"{speed:<6g} {name:<9} {way:<13} {med:8.4f} {p90:8.4f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
