"""Print the shipped models' results as a markdown table (pasted into weights/README.md).

    .venv/bin/python scripts/results_table.py [--weights-dir weights]

For each ``<readout>-T<steps>.l2w``: the epochs trained and the validation paper-L1 and MAE
recorded in its provenance, re-measured on the same validation set (which is regenerated
from the spec in the provenance), and beside them two constant predictors fitted on the
training labels (their mean and their median).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agent.weights import load_weights
from trainer.data import GraphSpec, load_or_generate
from trainer.export import model_from_weights
from trainer.train import TorchGraphs, evaluate

NAMES = [f"{r}-T{t}" for t in (2, 4, 8) for r in ("local", "global")]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights-dir", default="weights")
    p.add_argument(
        "--cache-dir", default="", help="dataset cache ('': data/cache/ in the checkout)"
    )
    ns = p.parse_args()
    rows, spec_seen = [], None
    for name in NAMES:
        path = Path(ns.weights_dir) / f"{name}.l2w"
        if not path.exists():
            print(f"warning: {path} missing, skipped")
            continue
        prov = load_weights(path).provenance
        spec_seen = prov["train_data"], prov["val_data"]
        val_gs = load_or_generate(GraphSpec(**_spec(prov["val_data"])), ns.cache_dir)
        model = model_from_weights(path)
        mae = evaluate(model, TorchGraphs(val_gs))[1]
        pool = model.config.global_pool if model.config.readout == "global" else "-"
        rows.append((name, pool, prov["epochs_trained"], prov["val_l1"], prov["val_mae"], mae))
    if spec_seen is None:
        raise SystemExit("no weights files found")
    train_y = load_or_generate(GraphSpec(**_spec(spec_seen[0])), ns.cache_dir).all_labels()
    val_y = load_or_generate(GraphSpec(**_spec(spec_seen[1])), ns.cache_dir).all_labels()
    print(
        "| model | global pool | epochs | val L1 (paper, 1/2 MAE) | val MAE | val MAE re-measured |"
    )
    print("|---|---|---|---|---|---|")
    for name, pool, epochs, l1, mae, mae2 in rows:
        print(f"| {name} | {pool} | {epochs} | {l1:.4f} | {mae:.4f} | {mae2:.4f} |")
    for what, c in (("mean", train_y.mean()), ("median", np.median(train_y))):
        mae = float(np.abs(val_y - c).mean())
        print(f"| constant = training {what} ({c:.4f}) | - | - | {mae / 2:.4f} | {mae:.4f} | - |")


def _spec(d: dict) -> dict:
    return {**d, "sizes": tuple(d["sizes"])}


if __name__ == "__main__":
    main()
