"""Training loop: Adam, L2 loss, per-epoch validation to CSV, exact resume, export.

    python -m trainer train --readout local --steps 8             # the paper's setting
    python -m trainer train --readout local --steps 2 --epochs 3 --train-count 2000   # smoke

Outputs live in ``runs/<name>/``: ``metrics.csv`` (epoch, train_loss, val_l1, val_mae,
seconds), ``checkpoint.pt`` (written every epoch; rerunning the same command resumes
from it exactly) and, at the end, the exported weights file (``--out``).
"""

from __future__ import annotations

import csv
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from agent.weights import ModelConfig
from trainer.data import GraphSet, GraphSpec, load_or_generate
from trainer.model import GatedGNN, errors, l2_loss


@dataclass
class TrainConfig:
    """Every option of a training run (each is a --flag of `python -m trainer train`)."""

    readout: str = "local"  # local (one estimate per robot) or global (one per graph)
    global_pool: str = "mean"  # global readout: mean (MLP of mean state) or readout_mean
    steps: int = 8  # T, rounds of message passing
    hidden_size: int = 100  # GRU state size
    epochs: int = 100  # passes over the training set
    lr: float = 1e-3  # Adam learning rate
    decay_epochs: int = -1  # decay lr linearly to 0 over the last N epochs (-1: all; 0: constant)
    batch_size: int = 128  # graphs per step
    clip: float = 1.0  # gradient-norm clip (0 disables)
    seed: int = 0  # model init and batch order
    family: str = "rgg"  # graph family: rgg or er
    radius: float = 0.45  # rgg radio range in the unit square
    p: float = 0.3  # er link probability
    train_count: int = 100_000  # training graphs
    val_count: int = 10_000  # validation graphs
    threads: int = 0  # torch threads (0 = torch default)
    bf16: bool = False  # bfloat16 autocast for forward/backward
    name: str = ""  # run name (default: <readout>-T<steps>)
    runs_dir: str = "runs"  # where runs/<name>/ lives
    cache_dir: str = "data/cache"  # dataset cache
    out: str = ""  # weights file to export (default: runs/<name>/<name>.l2w)
    progress: bool = True  # show a progress bar

    @property
    def run_name(self) -> str:
        return self.name or f"{self.readout}-T{self.steps}"

    def model_config(self) -> ModelConfig:
        return ModelConfig(
            hidden_size=self.hidden_size,
            steps=self.steps,
            readout=self.readout,
            global_pool=self.global_pool,
        )

    def train_spec(self) -> GraphSpec:
        return GraphSpec(self.family, (9, 10, 11), self.train_count, self.seed, self.radius, self.p)

    def val_spec(self) -> GraphSpec:
        return GraphSpec(
            self.family, (9, 10, 11), self.val_count, self.seed + 1_000_003, self.radius, self.p
        )


class TorchGraphs:
    """A GraphSet as float32 tensors, grouped by size, with batch iteration."""

    def __init__(self, gs: GraphSet) -> None:
        self.adj = {n: torch.from_numpy(a.astype(np.float32)) for n, a in gs.adj.items()}
        self.lam2 = {n: torch.from_numpy(y.astype(np.float32)) for n, y in gs.lam2.items()}

    def __len__(self) -> int:
        return sum(len(y) for y in self.lam2.values())

    def batches(
        self, batch_size: int, rng: np.random.Generator | None = None
    ) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        plan = []
        for n, y in self.lam2.items():
            idx = rng.permutation(len(y)) if rng is not None else np.arange(len(y))
            plan += [(n, idx[i : i + batch_size]) for i in range(0, len(y), batch_size)]
        if rng is not None:
            plan = [plan[i] for i in rng.permutation(len(plan))]
        for n, idx in plan:
            ii = torch.from_numpy(idx)
            yield self.adj[n][ii], self.lam2[n][ii]

    def num_batches(self, batch_size: int) -> int:
        return sum(math.ceil(len(y) / batch_size) for y in self.lam2.values())


@torch.no_grad()
def evaluate(model: GatedGNN, data: TorchGraphs, batch_size: int = 1000) -> tuple[float, float]:
    """(paper L1, plain MAE) over a set; L1 = MAE / 2."""
    model.eval()
    total, count = 0.0, 0
    for adj, y in data.batches(batch_size):
        total += float(errors(model(adj), y).sum())
        count += len(y)
    mae = total / count
    return 0.5 * mae, mae


def epoch_lr(cfg: TrainConfig, epoch: int) -> float:
    """Learning rate of a (0-based) epoch: constant, then a linear decay over the last
    ``decay_epochs`` epochs (all of them when -1, the default; none when 0, the paper's
    constant rate, which breaks T = 8 training here: weights/README.md)."""
    decay = cfg.epochs if cfg.decay_epochs < 0 else cfg.decay_epochs
    left = cfg.epochs - epoch
    if decay == 0 or left > decay:
        return cfg.lr
    return cfg.lr * left / (decay + 1)


def _same_run(saved: dict, cfg: TrainConfig) -> bool:
    """A checkpoint resumes a run whose options match, except the epoch budget and schedule."""
    now = asdict(cfg)
    defaults = asdict(TrainConfig())
    keys = (set(saved) | set(now)) - {"epochs", "decay_epochs", "progress", "threads"}
    return all(saved.get(k, defaults.get(k)) == now.get(k) for k in keys)


def train_epoch(
    model: GatedGNN,
    opt: torch.optim.Optimizer,
    data: TorchGraphs,
    cfg: TrainConfig,
    epoch: int,
    desc: str = "",
) -> float:
    """One pass over the training set; returns the mean training loss."""
    model.train()
    for group in opt.param_groups:
        group["lr"] = epoch_lr(cfg, epoch)
    rng = np.random.default_rng([cfg.seed, epoch])
    bar = tqdm(
        data.batches(cfg.batch_size, rng),
        total=data.num_batches(cfg.batch_size),
        desc=desc,
        disable=not cfg.progress,
        mininterval=0.5 if sys.stderr.isatty() else 10.0,
        leave=False,
    )
    total, count = 0.0, 0
    for adj, y in bar:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
            pred = model(adj)
        loss = l2_loss(pred.float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
        opt.step()
        total += loss.item() * len(y)
        count += len(y)
        bar.set_postfix(loss=f"{total / count:.4f}", refresh=False)
    return total / count


def train(cfg: TrainConfig) -> Path:
    """Run (or resume) training and export the weights; returns the weights path."""
    from trainer.export import export_model

    if cfg.decay_epochs < -1:
        raise SystemExit(
            f"--decay-epochs {cfg.decay_epochs}: use -1 (all epochs), 0 (none) or N > 0"
        )
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    run_dir = Path(cfg.runs_dir) / cfg.run_name
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path, csv_path = run_dir / "checkpoint.pt", run_dir / "metrics.csv"

    t0 = time.time()
    train_set = TorchGraphs(load_or_generate(cfg.train_spec(), cfg.cache_dir))
    val_set = TorchGraphs(load_or_generate(cfg.val_spec(), cfg.cache_dir))
    print(f"data: {len(train_set)} train, {len(val_set)} val graphs ({time.time() - t0:.1f}s)")

    torch.manual_seed(cfg.seed)
    model = GatedGNN(cfg.model_config())
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    start, history = 0, []
    if ckpt_path.exists():
        ck = torch.load(ckpt_path, weights_only=False)
        if not _same_run(ck["config"], cfg):
            raise SystemExit(f"{ckpt_path}: checkpoint is from a different configuration")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optim"])
        start, history = ck["epoch"], ck["history"]
        print(f"resuming {cfg.run_name} after epoch {start}")

    for epoch in range(start, cfg.epochs):
        t = time.time()
        loss = train_epoch(model, opt, train_set, cfg, epoch, f"{cfg.run_name} ep {epoch + 1}")
        l1, mae = evaluate(model, val_set)
        row = {
            "epoch": epoch + 1,
            "train_loss": loss,
            "val_l1": l1,
            "val_mae": mae,
            "seconds": time.time() - t,
        }
        history.append(row)
        print(
            f"{cfg.run_name} epoch {epoch + 1}/{cfg.epochs} loss {loss:.5f} "
            f"val L1 {l1:.4f} MAE {mae:.4f} ({row['seconds']:.1f}s)",
            flush=True,
        )
        with open(csv_path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            w.writeheader()
            w.writerows(history)
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "config": asdict(cfg),
                "model": model.state_dict(),
                "optim": opt.state_dict(),
                "epoch": epoch + 1,
                "history": history,
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    out = Path(cfg.out) if cfg.out else run_dir / f"{cfg.run_name}.l2w"
    provenance = {
        "train_data": asdict(cfg.train_spec()),
        "val_data": asdict(cfg.val_spec()),
        "training": {k: v for k, v in asdict(cfg).items() if k not in ("progress",)},
        "epochs_trained": len(history),
        "val_l1": history[-1]["val_l1"] if history else None,
        "val_mae": history[-1]["val_mae"] if history else None,
        "history": history,
        "torch": torch.__version__,
    }
    export_model(model, out, provenance)
    print(f"exported {out}")
    return out
