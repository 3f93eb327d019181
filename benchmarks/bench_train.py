"""Time one training epoch (T=8, hidden 100) against the GEMM rate and PyG's GatedGraphConv.

    .venv/bin/python benchmarks/bench_train.py                        # full epoch, fp32
    .venv/bin/python benchmarks/bench_train.py --epoch-fraction 0.1 --bf16
    .venv/bin/python benchmarks/bench_train.py --variants fused reference --batch-sizes 128 256
    .venv/bin/python benchmarks/bench_train.py --epoch-fraction 0.05 --variants fused --profile

Every variant runs the training step of trainer/train.py (autocast, L2 loss, backward, clip,
Adam) over the first ``--epoch-fraction`` of the batches of epoch 0 of the default data set,
and the time is extrapolated to the whole epoch. Variants:

  fused      trainer.model.GatedGNN as shipped (forward through trainer/propagate.py)
  fused-bf16gemm  the same with bfloat16 GEMM operands inside the fused path (float32 state,
             gates and sums; `trainer train --bf16-gemm`)
  reference  the same model through its step-function loop (GatedGNN.fused = False)
  compile    the reference loop under torch.compile (slow to start; needs a C++ compiler)
  pyg        trainer/pyg_model.py: PyG GatedGraphConv, tied weight, no message bias
  pyg-spmm   the same with a sparse CSR adjacency instead of an edge list (fp32 only)

FLOPs are counted analytically for the model as defined (message, sum, GRU, readout; the
straightforward formulation, whatever a variant computes): forward F = sum over graphs of
T (14 n H^2 + 2 n^2 H) + readout, and a training step is 3 F. The machine rate is a
2048^3 GEMM measured in the same run, in the same dtype, with the same threads.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from agent.weights import ModelConfig
from trainer.cli import add_dataclass_args, arg, dataclass_from_args
from trainer.data import CACHE_HELP, load_or_generate
from trainer.model import GatedGNN, l2_loss
from trainer.train import TorchGraphs, TrainConfig

VARIANTS = ("fused", "fused-bf16gemm", "reference", "compile", "pyg", "pyg-spmm")


@dataclass
class BenchConfig:
    """Options of the benchmark (each is a --flag)."""

    epoch_fraction: float = arg(1.0, "time this fraction of the epoch's batches, extrapolate")
    variants: tuple[str, ...] = arg(("fused", "reference", "pyg"), "implementations to time")
    batch_sizes: tuple[int, ...] = arg((128,), "graphs per step (128 is the trainer default)")
    bf16: bool = arg(False, "also time each variant under bfloat16 autocast")
    repeats: int = arg(1, "time each variant this often, round robin; report the fastest")
    warmup: int = arg(3, "untimed batches before each timing")
    steps: int = arg(8, "T")
    hidden_size: int = arg(100, "GRU state size")
    readout: str = arg("local", "local or global")
    threads: int = arg(0, "torch threads (0 = torch default)")
    train_count: int = arg(100_000, "size of the default training set")
    cache_dir: str = arg("", CACHE_HELP)
    gemm_size: int = arg(2048, "side of the square GEMM that measures the machine rate")
    profile: bool = arg(False, "also profile the first variant, fp32: where the step's time goes")


def gemm_rate(size: int, dtype: torch.dtype, reps: int = 5) -> float:
    """Best-of GFLOP/s of a size^3 matrix product in ``dtype``."""
    a = torch.randn(size, size).to(dtype)
    b = torch.randn(size, size).to(dtype)
    a @ b
    best = math.inf
    for _ in range(reps):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * size**3 / best / 1e9


def model_flops(n: int, cfg: ModelConfig) -> float:
    """Forward FLOPs of one graph of n nodes (multiply-adds count 2)."""
    h, r, t = cfg.hidden_size, cfg.readout_hidden, cfg.steps
    per_step = 2 * n * h * h + 2 * n * n * h + 2 * 2 * n * h * 3 * h
    rows = n if cfg.readout == "local" else 1
    return t * per_step + rows * (2 * h * r + 2 * r)


def build(variant: str, cfg: ModelConfig) -> tuple[torch.nn.Module, Callable]:
    """(module whose parameters train, forward callable) for a variant; same init seed."""
    torch.manual_seed(0)
    model = GatedGNN(cfg)
    if variant in ("fused", "fused-bf16gemm"):
        model.bf16_gemm = variant == "fused-bf16gemm"
        return model, model
    if variant in ("reference", "compile"):
        model.fused = False
        if variant == "reference":
            return model, model
        return model, torch.compile(model, dynamic=True)
    from trainer.pyg_model import PygGNN

    pyg = PygGNN.from_model(model, spmm=variant == "pyg-spmm")
    return pyg, pyg


def time_variant(
    fwd: Callable,
    module: torch.nn.Module,
    batches: list[tuple[torch.Tensor, torch.Tensor]],
    bf16: bool,
    warmup: int,
) -> float:
    """Seconds for the training steps over ``batches`` (after ``warmup`` untimed ones)."""
    opt = torch.optim.Adam(module.parameters(), lr=1e-3)

    def step(adj: torch.Tensor, y: torch.Tensor) -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            pred = fwd(adj)
        loss = l2_loss(pred.float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(module.parameters(), 1.0)
        opt.step()
        loss.item()

    module.train()
    for adj, y in batches[:warmup]:
        step(adj, y)
    t = time.perf_counter()
    for adj, y in batches:
        step(adj, y)
    return time.perf_counter() - t


# op classes of the profile: the GEMMs, the neighbour sums, the elementwise arithmetic
OP_CLASSES = {
    "GEMM (mm, addmm)": ("aten::mm", "aten::addmm", "aten::addmm_"),
    "neighbour sums (bmm)": ("aten::bmm",),
    "elementwise": (
        "aten::addcmul",
        "aten::mul",
        "aten::mul_",
        "aten::sub",
        "aten::add",
        "aten::add_",
        "aten::sigmoid_",
        "aten::sigmoid",
        "aten::tanh_",
        "aten::tanh",
    ),
    "copies": ("aten::copy_", "aten::cat", "aten::index_select", "aten::index_add_"),
}


def profile_variant(
    label: str,
    fwd: Callable,
    module: torch.nn.Module,
    batches: list[tuple[torch.Tensor, torch.Tensor]],
    epoch_batches: int,
) -> None:
    """Print the training step's self CPU time by op class, and as seconds per epoch."""
    from torch.profiler import ProfilerActivity, profile

    time_variant(fwd, module, batches[:3], False, 0)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        time_variant(fwd, module, batches, False, 0)
    ops = {e.key: e.self_cpu_time_total for e in prof.key_averages()}
    total = sum(ops.values())
    scale = epoch_batches / len(batches) / 1e6  # profiler microseconds -> s per epoch
    print(f"profile of {label}, {len(batches)} batches (self CPU time, with profiler overhead):")
    rest = total
    for name, keys in OP_CLASSES.items():
        t = sum(ops.get(k, 0.0) for k in keys)
        rest -= t
        print(f"  {name:24s} {t / total:6.1%}  {t * scale:6.1f} s/epoch")
    print(f"  {'other (Python, Adam, ...)':24s} {rest / total:6.1%}  {rest * scale:6.1f} s/epoch")


def check_equivalence(cfg: ModelConfig, batch: torch.Tensor) -> str:
    """Max |difference| of outputs: fused vs reference, and PyG vs ours with zero message bias."""
    torch.manual_seed(0)
    model = GatedGNN(cfg)
    with torch.no_grad():
        model.message_fn.bias.zero_()
        fused = model(batch)
        model.fused = False
        ref = model(batch)
        from trainer.pyg_model import PygGNN

        pyg = PygGNN.from_model(model)(batch)
    return (
        f"fused vs reference {float((fused - ref).abs().max()):.1e}, "
        f"PyG vs reference (message bias 0) {float((pyg - ref).abs().max()):.1e}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_dataclass_args(parser, BenchConfig)
    bc = dataclass_from_args(BenchConfig, parser.parse_args(argv))
    bad = sorted(set(bc.variants) - set(VARIANTS))
    if bad:
        parser.error(f"unknown variants {bad}; known: {', '.join(VARIANTS)}")
    if bc.threads:
        torch.set_num_threads(bc.threads)
    tc = dataclasses.replace(TrainConfig(), train_count=bc.train_count, cache_dir=bc.cache_dir)
    data = TorchGraphs(load_or_generate(tc.train_spec(), bc.cache_dir))
    mcfg = ModelConfig(hidden_size=bc.hidden_size, steps=bc.steps, readout=bc.readout)

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {len(data)} graphs")
    rates = {"fp32": gemm_rate(bc.gemm_size, torch.float32)}
    if bc.bf16:
        rates["bf16"] = gemm_rate(bc.gemm_size, torch.bfloat16)
    for k, v in rates.items():
        print(f"machine GEMM {bc.gemm_size}^3 {k}: {v:.0f} GFLOP/s")
    first = next(data.batches(bc.batch_sizes[0]))[0][:16]
    print("equivalence:", check_equivalence(mcfg, first))

    dtypes = ["fp32"] + (["bf16"] if bc.bf16 else [])
    print(
        f"\n{'variant':10s} {'dtype':5s} {'batch':>5s} {'s/epoch':>8s} {'graphs/s':>9s} "
        f"{'GFLOP/s':>8s} {'of GEMM':>7s} {'vs ref':>6s} {'vs pyg':>6s}"
    )
    for bs in bc.batch_sizes:
        plan = list(data.batches(bs, np.random.default_rng([0, 0])))
        k = max(1, math.ceil(bc.epoch_fraction * len(plan)))
        timed = plan[:k]
        graphs = sum(len(y) for _, y in timed)
        flops = 3 * sum(model_flops(a.shape[-1], mcfg) * len(y) for a, y in timed)
        runs = {
            (v, d): build(v, mcfg)
            for v in bc.variants
            for d in dtypes
            if (v, d) != ("pyg-spmm", "bf16")  # torch.sparse.mm has no bfloat16 kernel on CPU
        }
        times: dict[tuple[str, str], list[float]] = {key: [] for key in runs}
        for _ in range(bc.repeats):
            for (v, d), (module, fwd) in runs.items():
                times[(v, d)].append(time_variant(fwd, module, timed, d == "bf16", bc.warmup))
        best = {key: min(ts) for key, ts in times.items()}
        print(f"-- batch {bs}: {k} of {len(plan)} batches timed per variant, extrapolated")
        for (v, d), sec in best.items():
            epoch = sec * len(plan) / k
            ref, pyg = best.get(("reference", d)), best.get(("pyg", d))
            vs_ref = f"{ref / sec:6.2f}" if ref else "     -"
            vs_pyg = f"{pyg / sec:6.2f}" if pyg else "     -"
            spread = ""
            if len(times[(v, d)]) > 1:
                spread = f"  (median {statistics.median(times[(v, d)]) * len(plan) / k:.1f}s)"
            print(
                f"{v:10s} {d:5s} {bs:5d} {epoch:8.1f} {graphs / sec:9.0f} {flops / sec / 1e9:8.1f} "
                f"{flops / sec / 1e9 / rates[d]:7.1%} {vs_ref} {vs_pyg}{spread}"
            )
        if bc.profile and bs == bc.batch_sizes[0]:
            module, fwd = runs[(bc.variants[0], "fp32")]
            profile_variant(f"{bc.variants[0]}, fp32, batch {bs}", fwd, module, timed, len(plan))
    print("\n'vs ref', 'vs pyg': speed relative to that variant in the same dtype (>1 is faster)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
