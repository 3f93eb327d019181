"""A new readout that also reads each robot's hop profile, on a trained model (issue 10).

    python -m trainer head runs/general-full/general-full.l2w --out weights/general.l2w
    python -m trainer head BASE.l2w --out OUT.l2w --train-count 30000 --epochs 8 --threads 1

The base model's message function and GRU stay as they are (frozen); two fresh readout MLPs
(hidden size ``--hidden``) read [h(T), hop profile] (agent/hops.py): the *local* readout,
trained on every robot's squared error of ln lambda_2 (the base's loss; a log-output base is
required), and the *team* readout, trained on the squared error of the mean of its outputs
over the team's robots against ln lambda_2: that mean is what the robots' agreement
computes, so the team estimate is trained for directly (a "readout_mean" global readout).
Inputs are standardised while they train and the scaling is folded into the first layers,
so the exported file is an ordinary model with ``readout_inputs: ["hops"]`` and
``team_readout: true`` (weights format version 2, agent/weights.py) that agent/model.py
runs as it runs any other.

Data: the base's training distribution (its provenance) with ``--train-count`` graphs (the
same seed, so with the base's own count these are its training graphs) and the base's
validation set, whose median relative error is printed per epoch; ``--family`` draws both
from another family instead (``mixf``: the mix and the robot formations, trainer/data.py),
and the exported file then records that set's envelope. A base that already has a hop
readout (weights/general.l2w) keeps its message function and GRU; its readouts are
replaced. ``--steps T'`` (below the base's T) fits the readouts on h(T'), the state after T'
rounds of the same GRU, and the hop profile after T' rounds; the file runs T' rounds
(weights/general-T2.l2w, -T4, -T8: the shipped GRU read after 2, 4 and 8 rounds). Cost on
this 2-core machine, one thread: about 2.5 min to compute h(T) and the profiles of 30,000
graphs, then 6-15 s an epoch of each readout (docs/general-model.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from trainer.cli import add_dataclass_args, arg, dataclass_from_args
from trainer.data import CACHE_HELP


@dataclass
class HeadConfig:
    """Options of `python -m trainer head` (each is a --flag)."""

    out: str = arg("", "the weights file to write (required)")
    train_count: int = arg(30_000, "training graphs drawn from the base's distribution")
    epochs: int = arg(40, "passes over the training teams (each readout)")
    batch: int = arg(1024, "robots per step (whole teams)")
    lr: float = arg(1e-3, "Adam, decayed linearly to 0")
    hidden: int = arg(200, "the new readouts' hidden size")
    seed: int = arg(0, "initialisation and shuffling")
    threads: int = arg(0, "torch threads (0: torch's default)")
    cache_dir: str = arg("", CACHE_HELP)
    family: str = arg("", 'training and validation family ("": the base\'s; mixf adds formations)')
    steps: int = arg(0, "read h(T') after this many rounds of the base's GRU (0: the base's T)")


def inputs(model, gs, chunk: int = 256):  # noqa: ANN001, ANN201 - torch types, late import
    """(x [robots, H + T + 4], ln lambda_2 per robot, graph index per robot) of a graph set,
    robots of one graph next to each other."""
    import torch

    from agent.hops import graph_features

    xs, ys, gs_ = [], [], []
    g0 = 0
    with torch.no_grad():
        for n in sorted(gs.adj):
            adj, lam = gs.adj[n], gs.lam2[n]
            for s in range(0, len(lam), chunk):
                a = adj[s : s + chunk]
                h = model.propagate(torch.from_numpy(a.astype(np.float32))).double()
                hop = torch.from_numpy(graph_features(a, model.config.steps))
                xs.append(torch.cat([h, hop], dim=-1).reshape(-1, h.shape[-1] + hop.shape[-1]))
                ys.append(torch.from_numpy(np.repeat(np.log(lam[s : s + chunk]), n)))
                gs_.append(torch.repeat_interleave(torch.arange(g0, g0 + len(a)), n))
                g0 += len(a)
    return torch.cat(xs).float(), torch.cat(ys).float(), torch.cat(gs_)


def _team_mean(r: Any, gi: Any, count: int) -> Any:
    """The mean of the robots' values ``r`` per team (``gi``: each robot's team index)."""
    import torch

    sums = torch.zeros(count, dtype=r.dtype).index_add_(0, gi, r)
    return sums / torch.bincount(gi, minlength=count).to(r.dtype)


def _fit(x, y, g, xv, yv, gv, cfg: HeadConfig, team: bool):  # noqa: ANN001, ANN202
    """One readout MLP on standardised inputs: per robot (the local readout: squared error of
    each robot's ln lambda_2) or per team (the team readout: squared error of the mean over
    the team's robots). Returns (hidden, out, mean, scale, history)."""
    import torch

    torch.manual_seed(cfg.seed + team)
    mu, sd = x.mean(0), x.std(0).clamp(min=1e-6)
    hidden = torch.nn.Linear(x.shape[1], cfg.hidden)
    out = torch.nn.Linear(cfg.hidden, 1)
    opt = torch.optim.Adam(list(hidden.parameters()) + list(out.parameters()), lr=cfg.lr)
    graphs = int(g.max()) + 1
    size = torch.bincount(g, minlength=graphs)
    starts = torch.cumsum(size, 0) - size
    first, count_of = starts.tolist(), size.tolist()
    target = y[starts]  # ln lambda_2 of each team (every robot of a team has the same)
    val_target = yv[torch.cumsum(torch.bincount(gv), 0) - torch.bincount(gv)]
    # a step takes whole teams, about cfg.batch robots
    per = max(1, round(cfg.batch / float(size.float().mean())))
    steps = max(1, cfg.epochs * (graphs // per))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: max(0.0, 1.0 - k / steps))
    gen = torch.Generator().manual_seed(cfg.seed + team)

    def net(z: torch.Tensor) -> torch.Tensor:
        return out(torch.relu(hidden((z - mu) / sd))).squeeze(-1)

    history = []
    name = "team" if team else "local"
    for epoch in range(cfg.epochs):
        t = time.time()
        order = torch.randperm(graphs, generator=gen)
        total, batches = 0.0, 0
        for k in range(0, graphs - per + 1, per):
            pick = order[k : k + per]
            idx = torch.cat([torch.arange(first[i], first[i] + count_of[i]) for i in pick.tolist()])
            r = net(x[idx])
            if team:
                gi = torch.repeat_interleave(torch.arange(len(pick)), size[pick])
                loss = ((_team_mean(r, gi, len(pick)) - target[pick]) ** 2).mean()
            else:
                loss = ((r - y[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total, batches = total + float(loss.detach()), batches + 1
        with torch.no_grad():
            rv, tv = net(xv), yv
            if team:
                rv, tv = _team_mean(rv, gv, len(val_target)), val_target
            rel = float(((rv - tv).exp() - 1.0).abs().median())
        history.append({"epoch": epoch + 1, "train_loss": total / max(batches, 1),
                        "val_median_rel": rel, "seconds": time.time() - t})  # fmt: skip
        print(
            f"{name} readout epoch {epoch + 1}/{cfg.epochs} loss {history[-1]['train_loss']:.5f} "
            f"val median rel {rel:.3f} ({history[-1]['seconds']:.0f}s)",
            flush=True,
        )
    return hidden, out, mu, sd, history


def train_head(base_path: str | Path, cfg: HeadConfig) -> Path:
    """Fit both readouts, export the file; returns its path."""
    import torch

    from agent.weights import load_weights
    from trainer.data import GraphSpec, load_or_generate
    from trainer.export import export_model

    if not cfg.out:
        raise SystemExit("error: --out is required (the weights file to write)")
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    base_w = load_weights(base_path)
    base, steps = _base_model(base_path, base_w, cfg)
    prov = base_w.provenance
    t0 = time.time()
    family = {"family": cfg.family} if cfg.family else {}
    train_spec = GraphSpec.from_record(prov["train_data"], count=cfg.train_count, **family)
    train_set = load_or_generate(train_spec, cfg.cache_dir)
    val_set = load_or_generate(GraphSpec.from_record(prov["val_data"], **family), cfg.cache_dir)
    envelope = train_set.envelope() if cfg.family else base_w.envelope
    x, y, g = inputs(base, train_set)
    xv, yv, gv = inputs(base, val_set)
    print(f"inputs: {len(y)} training robots, {len(yv)} validation ({time.time() - t0:.0f}s)")
    fitted = {team: _fit(x, y, g, xv, yv, gv, cfg, team) for team in (False, True)}
    model = _with_readouts(base, steps, cfg, fitted)
    provenance = dict(prov)
    provenance["head"] = {
        "base": str(base_path),
        "base_val_median_rel": (prov.get("history") or [{}])[-1].get("val_median_rel"),
        "train_data": asdict(train_spec),
        "config": asdict(cfg),
        "history": fitted[False][4],
        "team_history": fitted[True][4],
        "torch": torch.__version__,
    }
    path = export_model(model, cfg.out, provenance, envelope)
    print(f"exported {path}")
    return path


def _base_model(base_path: str | Path, base_w: Any, cfg: HeadConfig) -> tuple[Any, int]:
    """The base GRU as a torch model read after ``cfg.steps`` rounds (default: its own T),
    and that step count; a base the head cannot use is refused (SystemExit, one line)."""
    from trainer.export import model_from_weights

    bc = base_w.config
    if bc.output != "log" or bc.readout != "local" or bc.random_inputs:
        raise SystemExit(
            f"error: {base_path}: the head needs a local, log-output base without random "
            "inputs (a base with a hop readout keeps its GRU; its readouts are replaced)"
        )
    base = model_from_weights(base_path)
    steps = cfg.steps or bc.steps
    if not 1 <= steps <= bc.steps:
        raise SystemExit(f"error: --steps must be 1..{bc.steps} (the base's T), not {cfg.steps}")
    base.config = replace(bc, steps=steps)  # propagate and the hop profile read config.steps
    return base, steps


def _with_readouts(base: Any, steps: int, cfg: HeadConfig, fitted: dict[bool, Any]) -> Any:
    """A model of the base's message function and GRU, run ``steps`` rounds, with the two
    fitted readouts (the standardisation folded into each first layer)."""
    import torch

    from trainer.model import GatedGNN

    config = replace(
        base.config, steps=steps, readout_hidden=cfg.hidden, readout_inputs=("hops",),
        team_readout=True,
    )  # fmt: skip
    model = GatedGNN(config)
    with torch.no_grad():
        model.message_fn.load_state_dict(base.message_fn.state_dict())
        model.gru.load_state_dict(base.gru.state_dict())
        for team, (lin1, lin2) in (
            (False, (model.readout_hidden, model.readout_out)),
            (True, (model.team_hidden, model.team_out)),
        ):
            hidden, out, mu, sd, _ = fitted[team]
            w = hidden.weight / sd  # fold the standardisation into the first layer
            lin1.weight.copy_(w)
            lin1.bias.copy_(hidden.bias - w @ mu)
            lin2.load_state_dict(out.state_dict())
    return model


def _cmd(ns: argparse.Namespace) -> int:
    from agent.weights import WeightsError

    try:
        train_head(ns.base, dataclass_from_args(HeadConfig, ns))
    except WeightsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "head", help="a readout that also reads the hop profile, on a trained model"
    )
    p.add_argument("base", help="the trained model (.l2w): local readout, log output")
    add_dataclass_args(p, HeadConfig)
    p.set_defaults(fn=_cmd)
