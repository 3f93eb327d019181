"""Trainer command line: data, train, evaluate, figures, bench.

python -m trainer --help
python -m trainer train --readout local --steps 8
python -m trainer evaluate weights/local-T8.l2w --sizes 4 20
python -m trainer figures
python -m trainer policy --out weights/policy-connectivity.l2w
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from trainer.cli import add_dataclass_args, dataclass_from_args
from trainer.data import CACHE_HELP


def _cmd_data(ns: argparse.Namespace) -> int:
    import time

    from trainer.data import GraphSpec, load_or_generate

    spec = dataclass_from_args(GraphSpec, ns)
    t = time.time()
    gs = load_or_generate(spec, ns.cache_dir)
    y = gs.all_labels()
    print(
        f"{len(gs)} {spec.family} graphs, sizes {sorted(gs.adj)}, lambda_2 mean {y.mean():.4f} "
        f"min {y.min():.4f} max {y.max():.4f} ({time.time() - t:.2f}s)"
    )
    return 0


def _cmd_train(ns: argparse.Namespace) -> int:
    from trainer.train import TrainConfig, train

    train(dataclass_from_args(TrainConfig, ns))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from agent.cliparse import StrictParser  # no abbreviated flags, a did-you-mean
    from trainer.data import GraphSpec
    from trainer.train import TrainConfig

    parser = StrictParser(
        prog="python -m trainer", description="Train and evaluate the lambda_2 gated GNN."
    )
    sub = parser.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("data", help="generate (or reuse) a cached graph set and print stats")
    add_dataclass_args(p, GraphSpec)
    p.add_argument("--cache-dir", default="", help=CACHE_HELP)
    p.set_defaults(fn=_cmd_data)

    p = sub.add_parser("train", help="train one model and export its weights")
    add_dataclass_args(p, TrainConfig)
    p.set_defaults(fn=_cmd_train)

    import importlib

    for mod in (
        "trainer.calibrate",
        "trainer.evaluate",
        "trainer.figures",
        "trainer.head",
        "trainer.policy",
        "trainer.sizes",
        "trainer.sweep",
    ):
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
            continue
        module.add_parser(sub)

    ns = parser.parse_args(argv)
    try:
        return int(ns.fn(ns))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
