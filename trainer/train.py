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
from trainer.cli import arg
from trainer.data import CACHE_HELP, GraphSet, GraphSpec, load_or_generate
from trainer.model import GatedGNN, errors


@dataclass
class TrainConfig:
    """Every option of a training run (each is a --flag of `python -m trainer train`); the
    data options default to `GraphSpec`'s."""

    readout: str = arg("local", "local (one estimate per robot) or global (one per graph)")
    global_pool: str = arg("mean", "global readout: mean (MLP of mean state) or readout_mean")
    steps: int = arg(8, "T, rounds of message passing")
    hidden_size: int = arg(100, "GRU state size")
    epochs: int = arg(100, "passes over the training set")
    lr: float = arg(1e-3, "Adam learning rate")
    decay_epochs: int = arg(
        -1, "decay lr linearly to 0 over the last N epochs (-1: all; 0: constant)"
    )
    batch_size: int = arg(128, "graphs per step")
    clip: float = arg(1.0, "gradient-norm clip (0 disables)")
    seed: int = arg(0, "model init and batch order")
    features: tuple[str, ...] = arg(("one", "degree"), "h(0) inputs: one degree log_degree random")
    aggregation: str = arg("sum", "neighbour messages combined by their sum or mean")
    output: str = arg("linear", "readout is lambda_2 (linear, the paper's L2 loss) or its log")
    family: str = arg(GraphSpec.family, "graph family: rgg, er, ws or mix (trainer/data.py)")
    sizes: tuple[int, ...] = arg(GraphSpec.sizes, "robots per graph (see --size-range)")
    size_range: tuple[int, ...] = arg((), "LO HI: every size from LO to HI (replaces --sizes)")
    radius: float = arg(GraphSpec.radius, "rgg radio range in the unit square (without --degree)")
    p: float = arg(GraphSpec.p, "er link probability (without --degree)")
    degree: tuple[float, ...] = arg(
        GraphSpec.degree, "LO HI: mean degree drawn per graph (LO 0: 1.2 ln n + 1)"
    )
    aspect: float = arg(GraphSpec.aspect, "rgg: largest arena width/height")
    rewire: float = arg(GraphSpec.rewire, "ws: largest rewiring probability")
    size_weight: str = arg(GraphSpec.size_weight, "training sizes uniform, or inverse (P(n) ~ 1/n)")
    batch_nodes: int = arg(
        0, "if > 0: graphs per batch = max(1, batch_nodes // n) (not batch_size)"
    )
    graph_weighted: bool = arg(False, "every graph weighs the same in the loss, whatever its size")
    gate_bias: float = arg(0.0, "added to the GRU update-gate bias at init (> 0: h(0) persists)")
    train_count: int = arg(100_000, "training graphs")
    val_count: int = arg(10_000, "validation graphs")
    threads: int = arg(0, "torch threads (0 = torch default)")
    bf16: bool = arg(False, "bfloat16 autocast for forward/backward")
    bf16_gemm: bool = arg(False, "bfloat16 GEMM operands inside the fused path (float32 state)")
    name: str = arg("", "run name (default: <readout>-T<steps>)")
    runs_dir: str = arg("runs", "where runs/<name>/ lives")
    cache_dir: str = arg("", CACHE_HELP)
    out: str = arg("", "weights file to export (default: runs/<name>/<name>.l2w)")
    progress: bool = arg(True, "show a progress bar")
    export_only: bool = arg(False, "export the run's checkpoint as it is (train nothing)")
    init: str = arg("", "start from this weights file's message and GRU tensors (a fine-tune)")

    @property
    def run_name(self) -> str:
        return self.name or f"{self.readout}-T{self.steps}"

    def model_config(self) -> ModelConfig:
        return ModelConfig(
            hidden_size=self.hidden_size,
            steps=self.steps,
            readout=self.readout,
            global_pool=self.global_pool,
            features=tuple(self.features),
            aggregation=self.aggregation,
            output=self.output,
        )

    def graph_sizes(self) -> tuple[int, ...]:
        if self.size_range:
            lo, hi = self.size_range[0], self.size_range[-1]
            return tuple(range(lo, hi + 1))
        return tuple(self.sizes)

    def _spec(self, count: int, seed: int, size_weight: str = "uniform") -> GraphSpec:
        return GraphSpec(
            self.family,
            self.graph_sizes(),
            count,
            seed,
            self.radius,
            self.p,
            tuple(self.degree),
            self.aspect,
            self.rewire,
            size_weight,
        )

    def train_spec(self) -> GraphSpec:
        return self._spec(self.train_count, self.seed, self.size_weight)

    def val_spec(self) -> GraphSpec:
        """Validation sizes are always uniform: every size counts the same in the score."""
        return self._spec(self.val_count, self.seed + 1_000_003)


class TorchGraphs:
    """A GraphSet as float32 tensors, grouped by size, with batch iteration."""

    def __init__(self, gs: GraphSet) -> None:
        self.adj = {n: torch.from_numpy(a.astype(np.float32)) for n, a in gs.adj.items()}
        self.lam2 = {n: torch.from_numpy(y.astype(np.float32)) for n, y in gs.lam2.items()}

    def __len__(self) -> int:
        return sum(len(y) for y in self.lam2.values())

    @staticmethod
    def per_batch(n: int, batch_size: int, batch_nodes: int = 0) -> int:
        """Graphs of n robots per batch: batch_size, or batch_nodes // n when that is set."""
        return max(1, batch_nodes // n) if batch_nodes > 0 else batch_size

    def batches(
        self, batch_size: int, rng: np.random.Generator | None = None, batch_nodes: int = 0
    ) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        plan = []
        for n, y in self.lam2.items():
            k = self.per_batch(n, batch_size, batch_nodes)
            idx = rng.permutation(len(y)) if rng is not None else np.arange(len(y))
            plan += [(n, idx[i : i + k]) for i in range(0, len(y), k)]
        if rng is not None:
            plan = [plan[i] for i in rng.permutation(len(plan))]
        for n, idx in plan:
            ii = torch.from_numpy(idx)
            yield self.adj[n][ii], self.lam2[n][ii]

    def num_batches(self, batch_size: int, batch_nodes: int = 0) -> int:
        return sum(
            math.ceil(len(y) / self.per_batch(n, batch_size, batch_nodes))
            for n, y in self.lam2.items()
        )


def random_inputs(
    adj: torch.Tensor, gen: torch.Generator | None, count: int
) -> torch.Tensor | None:
    """Uniform [0, 1) robot inputs [B, n, count] for a model with the "random" feature."""
    if gen is None or count == 0:
        return None
    return torch.rand(adj.shape[:2] + (count,), generator=gen)


@torch.no_grad()
def evaluate(model: GatedGNN, data: TorchGraphs, batch_size: int = 1000) -> tuple[float, float]:
    """(paper L1, plain MAE) over a set; L1 = MAE / 2."""
    l1, mae, _ = evaluate_rel(model, data, batch_size)
    return l1, mae


@torch.no_grad()
def evaluate_rel(
    model: GatedGNN, data: TorchGraphs, batch_size: int = 1000, batch_nodes: int = 20_000
) -> tuple[float, float, float]:
    """(paper L1, plain MAE, median relative error over robots) over a set.

    Random inputs (if the model takes them) come from a generator seeded 0, so the
    numbers repeat.
    """
    model.eval()
    gen = torch.Generator().manual_seed(0) if model.uses_random else None
    total, count, rel = 0.0, 0, []
    for adj, y in data.batches(batch_size, batch_nodes=batch_nodes):
        est = model.estimate(adj, random_inputs(adj, gen, model.config.random_inputs))
        total += float(errors(est, y).sum())
        count += len(y)
        yy = y if est.dim() == 1 else y[:, None]
        rel.append(((est - yy).abs() / yy).reshape(-1))
    mae = total / count
    return 0.5 * mae, mae, float(torch.cat(rel).median())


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
    """A checkpoint resumes a run whose options match, except the epoch budget and schedule,
    where it exports (``--export-only --out F`` writes the checkpoint's model to F) and where
    the data is cached (the data specs are compared)."""
    now = asdict(cfg)
    defaults = asdict(TrainConfig())
    keys = (set(saved) | set(now)) - {
        "epochs", "decay_epochs", "progress", "threads", "out", "export_only", "cache_dir"
    }  # fmt: skip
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
    gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + epoch) if model.uses_random else None
    bar = tqdm(
        data.batches(cfg.batch_size, rng, cfg.batch_nodes),
        total=data.num_batches(cfg.batch_size, cfg.batch_nodes),
        desc=desc,
        disable=not cfg.progress,
        mininterval=0.5 if sys.stderr.isatty() else 10.0,
        leave=False,
    )
    total, count = 0.0, 0
    # with --graph-weighted, a batch's loss (a mean over its graphs) is scaled by its share
    # of graphs, so that over an epoch every graph counts once, a 4-robot one as much as a
    # 100-robot one (batches of big graphs hold few graphs but are many)
    per_graph = len(data) / data.num_batches(cfg.batch_size, cfg.batch_nodes)
    for adj, y in bar:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
            pred = model(adj, random_inputs(adj, gen, model.config.random_inputs))
        loss = model.loss(pred.float(), y)
        if cfg.graph_weighted:
            loss = loss * (len(y) / per_graph)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
        opt.step()
        total += loss.item() * len(y)
        count += len(y)
        bar.set_postfix(loss=f"{total / count:.4f}", refresh=False)
    return total / count


def _init_from(model: GatedGNN, path: str) -> None:
    """Copy the message function and GRU of a weights file into ``model`` (a fine-tune: the
    readout starts fresh); the shapes must match, or SystemExit names the first that does not."""
    from agent.weights import load_weights

    w = load_weights(path)
    own = model.export_tensors()
    with torch.no_grad():
        for name in (n for n in own if n.startswith(("message.", "gru."))):
            if name not in w.tensors or w.tensors[name].shape != tuple(own[name].shape):
                raise SystemExit(f"--init {path}: tensor {name} does not match this model")
            own[name].copy_(torch.from_numpy(w.tensors[name]).float())
    print(f"initialised message and GRU from {path}")


def load_data(cfg: TrainConfig) -> tuple[TorchGraphs, TorchGraphs, dict]:
    """The training and validation sets (generated once, then cached) and the training
    set's envelope (what the exported file records it was trained on)."""
    t0 = time.time()
    train_graphs = load_or_generate(cfg.train_spec(), cfg.cache_dir)
    envelope = train_graphs.envelope()
    train_set = TorchGraphs(train_graphs)
    del train_graphs  # the numpy copy: only the torch one is kept
    val_set = TorchGraphs(load_or_generate(cfg.val_spec(), cfg.cache_dir))
    print(f"data: {len(train_set)} train, {len(val_set)} val graphs ({time.time() - t0:.1f}s)")
    return train_set, val_set, envelope


def init_model(cfg: TrainConfig) -> tuple[GatedGNN, torch.optim.Optimizer]:
    """The model at its seeded init (the gate bias, ``--init``'s tensors) and its Adam."""
    torch.manual_seed(cfg.seed)
    model = GatedGNN(cfg.model_config())
    model.bf16_gemm = cfg.bf16_gemm
    if cfg.gate_bias:
        # z near 1 keeps h: at the default init z ~ 0.5 and after T = 16 steps the inputs
        # (degrees) are damped to ~0.5^16, the readout sees a constant and training stalls
        hs = cfg.hidden_size
        with torch.no_grad():
            model.gru.bias_hh[hs : 2 * hs] += cfg.gate_bias
    if cfg.init:
        _init_from(model, cfg.init)
    return model, torch.optim.Adam(model.parameters(), lr=cfg.lr)


def resume(
    cfg: TrainConfig, ckpt_path: Path, model: GatedGNN, opt: torch.optim.Optimizer
) -> tuple[int, list[dict]]:
    """Load the run's checkpoint, if any, into ``model`` and ``opt``; returns the epochs
    done and their history rows (0 and none for a fresh run)."""
    if ckpt_path.exists():
        ck = torch.load(ckpt_path, weights_only=False)
        if not _same_run(ck["config"], cfg):
            raise SystemExit(f"{ckpt_path}: checkpoint is from a different configuration")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optim"])
        print(f"resuming {cfg.run_name} after epoch {ck['epoch']}")
        return ck["epoch"], ck["history"]
    if cfg.export_only:
        raise SystemExit(f"{ckpt_path}: no checkpoint to export")
    return 0, []


def write_metrics(csv_path: Path, history: list[dict]) -> None:
    """metrics.csv: one row per epoch so far (rewritten whole after each epoch)."""
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(history[-1]))
        w.writeheader()
        w.writerows(history)


def save_checkpoint(
    ckpt_path: Path,
    cfg: TrainConfig,
    model: GatedGNN,
    opt: torch.optim.Optimizer,
    epoch: int,
    history: list[dict],
) -> None:
    """checkpoint.pt (config, model, optimiser, epochs done, history), replaced atomically."""
    tmp = ckpt_path.with_suffix(".tmp")
    torch.save(
        {
            "config": asdict(cfg),
            "model": model.state_dict(),
            "optim": opt.state_dict(),
            "epoch": epoch,
            "history": history,
        },
        tmp,
    )
    tmp.replace(ckpt_path)


def fit(
    cfg: TrainConfig,
    model: GatedGNN,
    opt: torch.optim.Optimizer,
    data: tuple[TorchGraphs, TorchGraphs],
    start: int,
    history: list[dict],
    run_dir: Path,
) -> None:
    """Epochs ``start`` .. ``cfg.epochs`` (none with ``--export-only``): train, validate,
    print a line, and after each one rewrite metrics.csv and the checkpoint."""
    train_set, val_set = data
    for epoch in range(start, start if cfg.export_only else cfg.epochs):
        t = time.time()
        loss = train_epoch(model, opt, train_set, cfg, epoch, f"{cfg.run_name} ep {epoch + 1}")
        l1, mae, rel = evaluate_rel(model, val_set)
        row = {
            "epoch": epoch + 1,
            "train_loss": loss,
            "val_l1": l1,
            "val_mae": mae,
            "val_median_rel": rel,
            "seconds": time.time() - t,
        }
        history.append(row)
        print(
            f"{cfg.run_name} epoch {epoch + 1}/{cfg.epochs} loss {loss:.5f} "
            f"val L1 {l1:.4f} MAE {mae:.4f} median rel {rel:.3f} ({row['seconds']:.1f}s)",
            flush=True,
        )
        write_metrics(run_dir / "metrics.csv", history)
        save_checkpoint(run_dir / "checkpoint.pt", cfg, model, opt, epoch + 1, history)


def export(
    cfg: TrainConfig, run_dir: Path, model: GatedGNN, history: list[dict], envelope: dict
) -> Path:
    """Write the weights file (``--out``, default runs/<name>/<name>.l2w) with its
    provenance: the data specs, the options, the history and the torch version."""
    from trainer.export import export_model

    out = Path(cfg.out) if cfg.out else run_dir / f"{cfg.run_name}.l2w"
    provenance = {
        "train_data": asdict(cfg.train_spec()),
        "val_data": asdict(cfg.val_spec()),
        "training": {k: v for k, v in asdict(cfg).items() if k not in ("progress", "export_only")},
        "epochs_trained": len(history),
        "val_l1": history[-1]["val_l1"] if history else None,
        "val_mae": history[-1]["val_mae"] if history else None,
        "history": history,
        "torch": torch.__version__,
    }
    export_model(model, out, provenance, envelope)
    print(f"exported {out}")
    return out


def train(cfg: TrainConfig) -> Path:
    """Run (or resume) training and export the weights; returns the weights path."""
    if cfg.decay_epochs < -1:
        raise SystemExit(
            f"--decay-epochs {cfg.decay_epochs}: use -1 (all epochs), 0 (none) or N > 0"
        )
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    run_dir = Path(cfg.runs_dir) / cfg.run_name
    run_dir.mkdir(parents=True, exist_ok=True)
    train_set, val_set, envelope = load_data(cfg)
    model, opt = init_model(cfg)
    start, history = resume(cfg, run_dir / "checkpoint.pt", model, opt)
    fit(cfg, model, opt, (train_set, val_set), start, history, run_dir)
    return export(cfg, run_dir, model, history, envelope)
