"""A learned controller: the GNN policy in torch, imitation data from the connectivity
controller's missions, training by regression then DAgger, export to a policy file.

    python -m trainer policy --help
    python -m trainer policy --out weights/policy-connectivity.l2w        # a few minutes
    python -m trainer policy --sizes 10 --seeds 1001 --epochs 2 --dagger 0 --out /tmp/p.l2w

**The policy** (agent/policy.py has the features, the frame and the numpy twin, step for
step): per robot, self features x_i (its goal over the range R, its estimate of the weighted
lambda_2 against the controller's threshold and floor, its Fiedler component), per
neighbour edge features e_ij ((p_j - p_i) / R, w(d_ij), w'(d_ij) R, (v_i - v_j)^2), all in
the robot's goal frame;

    m_ij = MLP_m([x_i, e_ij]),   M_i = sum_{j in N_i} m_ij,   u_i = V sat_1(MLP_r([x_i, M_i]))

(hidden size 64, ReLU). **Why one round suffices**: the teacher (agent/control.py) is
u_i = sat(s(lambda) u_goal + c(lambda) sum_j w'(d_ij) (v_i - v_j)^2 (p_i - p_j) / d_ij),
then the link guard; its gradient is a sum over neighbours of a function of (x_i, e_ij),
which is exactly what m_ij and its sum can represent, and the rest is a function of x_i and
that sum, the readout. Every input is already in the robot's round (its own state, the
team's estimate, its neighbours' messages): no message is added. **What it cannot
represent exactly**: the guard, a max over the robot's falling links of a half-plane
violation by the *aggregated* velocity, then projections (a function of the sum and of each
edge again: a second local pass over the edges that this readout does not make; the sum of
per-edge messages only approximates it); anything beyond one hop; memory across rounds
(it is as memoryless as the teacher). Reconnection (estimate 0) and the missing estimate
are the teacher's rules, applied outside the network (agent/policy.py says why).

**Data**: the teacher's closed-loop missions (agent/closed_loop.py, oracle estimator, the
flood's lag ``"diameter"``, period 0.2 s) on agent/mission.py `generate(kind, n, seed)`,
every kind of ``--kinds``, size of ``--sizes`` and seed of ``--seeds`` (training seeds:
the benchmarks hold out 1-5), for 2 (far / V + 3 s) of rounds; each live robot-round with
an estimate > 0 is a pair (features, teacher velocity in the frame / V). **Training**: Adam,
MSE on the velocity over V, ``--epochs`` on that; then ``--dagger`` DAgger iterations: roll
the current policy out on the same missions, label every state it visits with the teacher,
add them, train ``--dagger-epochs`` more on everything. 5 % of the robot-rounds, drawn by
``--seed``, are the validation split.

**Resume**: ``runs/<--name>/`` holds each phase's data (``data-<phase>.npz``) and
``checkpoint.pt`` (written every epoch: phase, epoch, model, optimizer, history);
rerunning the same command resumes from it. The policy file carries the config, the
training options, the sample counts, the per-epoch history and the date.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from agent.closed_loop import closed_loop
from agent.control import Controller, Sense
from agent.mission import generate
from agent.policy import LearnedController, Policy, PolicyConfig, features
from agent.weights import write_weights
from trainer.cli import arg

#: the arrays of a data set: self features, edge features, each sample's first edge and
#: edge count, the target (teacher velocity in the frame / V)
Data = dict[str, np.ndarray]


class PolicyGNN(nn.Module):
    """The policy of the module docstring; agent/policy.py `network` is its numpy twin."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.config = config
        h, fs, fe = config.hidden, len(config.self_features), len(config.edge_features)
        self.message0, self.message1 = nn.Linear(fs + fe, h), nn.Linear(h, h)
        self.readout0, self.readout1 = nn.Linear(fs + h, h), nn.Linear(h, h)
        self.readout2 = nn.Linear(h, 2)

    def forward(self, x: torch.Tensor, e: torch.Tensor, owner: torch.Tensor) -> torch.Tensor:
        """x [B, Fs], e [M, Fe], owner [M] (the sample each edge belongs to) -> y [B, 2] in
        the frame, |y| <= 1."""
        hid = torch.relu(self.message0(torch.cat([x[owner], e], dim=1)))
        msg = self.message1(hid)
        agg = torch.zeros(len(x), msg.shape[1], dtype=msg.dtype).index_add_(0, owner, msg)
        h = torch.relu(self.readout0(torch.cat([x, agg], dim=1)))
        y = self.readout2(torch.relu(self.readout1(h)))
        norm = y.norm(dim=1, keepdim=True)
        return y * torch.clamp(1.0 / norm.clamp_min(1e-12), max=1.0)

    def export_tensors(self) -> dict[str, torch.Tensor]:
        """The parameters under the file's names (agent/policy.py `PolicyConfig`)."""
        out = {}
        for name in ("message0", "message1", "readout0", "readout1", "readout2"):
            layer = getattr(self, name)
            out[f"{name[:-1]}.{name[-1]}.weight"] = layer.weight
            out[f"{name[:-1]}.{name[-1]}.bias"] = layer.bias
        return out

    def policy(self) -> Policy:
        """This model as agent/policy.py runs it (float64 of the float32 parameters)."""
        tensors = {k: v.detach().double().numpy() for k, v in self.export_tensors().items()}
        return Policy(self.config, tensors)


class Recorder:
    """A `VelocityLaw` for agent/closed_loop.py: acts with ``actor`` (the teacher, or the
    learner under DAgger) and records every state with an estimate > 0, labelled with the
    teacher's velocity."""

    def __init__(self, teacher: Controller, actor: Any, radius: float, speed: float) -> None:
        self.teacher, self.actor, self.radius, self.speed = teacher, actor, radius, speed
        self.x: list[np.ndarray] = []
        self.e: list[np.ndarray] = []
        self.y: list[np.ndarray] = []

    def velocity(self, sense: Sense) -> np.ndarray:
        label = self.teacher.velocity(sense)
        if sense.estimate is not None and sense.estimate > 0:
            x, e, rot = features(sense, self.radius, self.speed, self.teacher.params)
            self.x.append(x)
            self.e.append(e)
            self.y.append(rot @ label / self.speed)
        return label if self.actor is None else self.actor.velocity(sense)

    def data(self, dtype: type = np.float32) -> Data:
        """What was recorded, as a data set (float32 for training)."""
        counts = np.array([len(e) for e in self.e], dtype=np.int64)
        fe = self.e[0].shape[1] if self.e else 0
        return {
            "x": np.array(self.x, dtype=dtype).reshape(len(self.x), -1),
            "e": np.concatenate(self.e).astype(dtype) if self.e else np.zeros((0, fe), dtype),
            "start": np.cumsum(counts) - counts, "count": counts,
            "y": np.array(self.y, dtype=dtype).reshape(len(self.y), 2),
        }  # fmt: skip


def rollout(job: tuple[str, int, int, float, Policy | None]) -> Data:
    """One mission's (kind, robots, seed) recorded robot-rounds, acted by the teacher (policy
    None) or by the learned policy."""
    kind, n, seed, period_s, policy = job
    m = generate(kind, n, seed)
    far = float(np.linalg.norm(m.goals - m.starts, axis=1).max())
    rounds = math.ceil(2.0 * (far / m.speed + 3.0) / period_s)
    teacher = Controller("connectivity", m.radius, m.speed)
    actor = None if policy is None else LearnedController(policy, m.radius, m.speed)
    rec = Recorder(teacher, actor, m.radius, m.speed)
    closed_loop(m.starts, m.goals, m.radius, m.speed, rec, rounds, period_s, lag="diameter",
                seed=seed)  # fmt: skip
    return rec.data()


def concat(parts: list[Data]) -> Data:
    """One data set of several (the edge offsets shifted)."""
    shift = np.cumsum([0] + [len(p["e"]) for p in parts[:-1]])
    return {
        "x": np.concatenate([p["x"] for p in parts]),
        "e": np.concatenate([p["e"] for p in parts]).astype(np.float32),
        "start": np.concatenate([p["start"] + s for p, s in zip(parts, shift, strict=True)]),
        "count": np.concatenate([p["count"] for p in parts]),
        "y": np.concatenate([p["y"] for p in parts]),
    }


def batch(data: Data, idx: np.ndarray) -> tuple[torch.Tensor, ...]:
    """The samples ``idx`` as tensors (x, e, owner, y): their edges gathered, in order."""
    counts, starts = data["count"][idx], data["start"][idx]
    owner = np.repeat(np.arange(len(idx)), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    edges = np.repeat(starts, counts) + np.arange(int(counts.sum())) - first
    return (torch.from_numpy(data["x"][idx]), torch.from_numpy(data["e"][edges]),
            torch.from_numpy(owner), torch.from_numpy(data["y"][idx]))  # fmt: skip


@dataclass
class PolicyTrainConfig:
    """Every option of `python -m trainer policy` (module docstring)."""

    out: str = arg("weights/policy-connectivity.l2w", "the policy file written at the end")
    name: str = arg("policy-connectivity", "run directory runs/<name>/ (data, checkpoint)")
    kinds: tuple[str, ...] = arg(("spread", "split", "march"), "mission kinds (agent/mission.py)")
    sizes: tuple[int, ...] = arg((10, 20, 50), "robots per mission")
    seeds: tuple[int, ...] = arg((1001, 1002), "mission seeds (benchmarks hold out 1-5)")
    period: float = arg(0.2, "round period of the rollouts, seconds")
    hidden: int = arg(64, "hidden size of the message and readout MLPs")
    epochs: int = arg(12, "epochs on the teacher's data")
    dagger: int = arg(1, "DAgger iterations after that (0: none)")
    dagger_epochs: int = arg(8, "epochs after each DAgger iteration, on all the data")
    lr: float = arg(2e-3, "Adam learning rate (decayed by half after each phase)")
    batch_size: int = arg(512, "robot-rounds per step")
    seed: int = arg(0, "model init, batch order, validation split")
    jobs: int = arg(2, "processes for the rollouts")
    threads: int = arg(1, "torch threads (1: more only slows these small layers down)")

    def phases(self) -> list[int]:
        """Epochs of each phase: the teacher's data, then each DAgger iteration."""
        return [self.epochs] + [self.dagger_epochs] * self.dagger


def collect(cfg: PolicyTrainConfig, policy: Policy | None) -> Data:
    """Every mission's recorded robot-rounds (teacher or learner acting), in parallel."""
    jobs = [(k, n, s, cfg.period, policy) for k in cfg.kinds for n in cfg.sizes for s in cfg.seeds]
    jobs.sort(key=lambda j: -j[1])  # the big missions first
    if cfg.jobs <= 1:
        return concat([rollout(j) for j in jobs])
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small eigh calls: threads only cost
    with ProcessPoolExecutor(cfg.jobs, mp_context=get_context("spawn")) as pool:
        return concat(list(pool.map(rollout, jobs)))


def _phase_data(cfg: PolicyTrainConfig, run: Path, phase: int, model: PolicyGNN) -> Data:
    """Phase ``phase``'s data: the teacher's (0) or the current policy's rollouts (DAgger),
    from ``run`` when an earlier run collected it."""
    path = run / f"data-{phase}.npz"
    if path.exists():
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    t = time.time()
    who = "the teacher" if phase == 0 else f"the policy (DAgger {phase})"
    count = len(cfg.kinds) * len(cfg.sizes) * len(cfg.seeds)
    print(f"phase {phase}: rolling out {who} on {count} missions ...", flush=True)
    data = collect(cfg, None if phase == 0 else model.policy())
    np.savez(path, x=data["x"], e=data["e"], start=data["start"], count=data["count"], y=data["y"])
    print(f"phase {phase}: {len(data['x'])} robot-rounds, {len(data['e'])} edges "
          f"({time.time() - t:.0f} s)", flush=True)  # fmt: skip
    return data


def _val_mask(n: int, seed: int, phase: int) -> np.ndarray:
    return np.random.default_rng([seed, phase]).random(n) < 0.05


def _epoch(model: PolicyGNN, opt: torch.optim.Optimizer, data: Data, idx: np.ndarray,
           bs: int, rng: np.random.Generator) -> float:  # fmt: skip
    """One pass over the samples ``idx`` in a random order: the mean training MSE."""
    model.train()
    total, order = 0.0, rng.permutation(idx)
    for k in range(0, len(order), bs):
        x, e, owner, y = batch(data, order[k : k + bs])
        loss = ((model(x, e, owner) - y) ** 2).sum(dim=1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        total += float(loss.detach()) * len(x)
    return total / max(len(order), 1)


def evaluate_mse(model: PolicyGNN, data: Data, idx: np.ndarray, bs: int = 4096) -> float:
    """The mean squared error of the velocity over V on the samples ``idx``."""
    model.eval()
    total = 0.0
    with torch.no_grad():
        for k in range(0, len(idx), bs):
            x, e, owner, y = batch(data, idx[k : k + bs])
            total += float(((model(x, e, owner) - y) ** 2).sum())
    return total / max(len(idx), 1)


def _resume_key(cfg: PolicyTrainConfig) -> dict[str, Any]:
    """The options a checkpoint must share with the command that resumes it."""
    return {k: v for k, v in asdict(cfg).items() if k not in ("out", "jobs", "threads")}


def _restore(run: Path, cfg: PolicyTrainConfig, model: PolicyGNN,
             opt: torch.optim.Optimizer) -> dict[str, Any]:  # fmt: skip
    """The checkpoint's state (phase, epoch, history) loaded into model and optimizer, or a
    fresh state without one."""
    path = run / "checkpoint.pt"
    if not path.exists():
        return {"phase": 0, "epoch": 0, "history": [], "samples": []}
    ck = torch.load(path, weights_only=False)
    if ck["options"] != json.loads(json.dumps(_resume_key(cfg))):
        raise ValueError(f"{run} holds a run with other options: remove it or pass --name")
    model.load_state_dict(ck["model"])
    opt.load_state_dict(ck["opt"])
    print(f"resuming from {path}: phase {ck['phase']}, epoch {ck['epoch']}", flush=True)
    return {
        "phase": ck["phase"],
        "epoch": ck["epoch"],
        "history": ck["history"],
        "samples": ck.get("samples", []),
    }


def train_policy(cfg: PolicyTrainConfig) -> Path:
    """Collect, train, DAgger, export (module docstring); returns the policy file's path."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    run = Path("runs") / cfg.name
    run.mkdir(parents=True, exist_ok=True)
    model = PolicyGNN(PolicyConfig(hidden=cfg.hidden))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    state = _restore(run, cfg, model, opt)
    if (state["phase"], state["epoch"]) == (len(cfg.phases()) - 1, cfg.phases()[-1]):
        return export_policy(model, cfg, state["history"], state.get("samples"))  # done
    parts: list[Data] = []
    masks: list[np.ndarray] = []
    for phase, epochs in enumerate(cfg.phases()):
        if phase < state["phase"]:
            parts.append(_phase_data(cfg, run, phase, model))
            masks.append(_val_mask(len(parts[-1]["x"]), cfg.seed, phase))
            continue
        parts.append(_phase_data(cfg, run, phase, model))
        masks.append(_val_mask(len(parts[-1]["x"]), cfg.seed, phase))
        state["samples"] = [len(p["x"]) for p in parts]
        data, val = concat(parts), np.concatenate(masks)
        train_idx, val_idx = np.flatnonzero(~val), np.flatnonzero(val)
        start = state["epoch"] if phase == state["phase"] else 0
        for epoch in range(start, epochs):
            _step(cfg, model, opt, data, (train_idx, val_idx), phase, epoch, state, run)
    return export_policy(model, cfg, state["history"], [len(p["x"]) for p in parts])


def _step(cfg: PolicyTrainConfig, model: PolicyGNN, opt: torch.optim.Optimizer, data: Data,
          split: tuple[np.ndarray, np.ndarray], phase: int, epoch: int,
          state: dict[str, Any], run: Path) -> None:  # fmt: skip
    """One epoch of phase ``phase``: its learning rate, the pass, validation, the checkpoint."""
    epochs = cfg.phases()[phase]
    top = cfg.lr * 0.5**phase
    for group in opt.param_groups:  # linear from top to top / 10 over the phase
        group["lr"] = top * (1.0 - 0.9 * epoch / max(epochs - 1, 1))
    t = time.time()
    rng = np.random.default_rng([cfg.seed, phase, epoch])
    loss = _epoch(model, opt, data, split[0], cfg.batch_size, rng)
    val = evaluate_mse(model, data, split[1])
    row = {
        "phase": phase,
        "epoch": epoch + 1,
        "train_mse": loss,
        "val_mse": val,
        "samples": len(split[0]) + len(split[1]),
        "seconds": round(time.time() - t, 1),
    }
    state["history"].append(row)
    state["phase"], state["epoch"] = phase, epoch + 1
    print(f"phase {phase} epoch {epoch + 1}/{epochs}: train MSE {loss:.5f}, val MSE {val:.5f} "
          f"({row['seconds']} s)", flush=True)  # fmt: skip
    ck = {"options": json.loads(json.dumps(_resume_key(cfg))), "phase": phase,
          "epoch": epoch + 1, "model": model.state_dict(), "opt": opt.state_dict(),
          "history": state["history"], "samples": state["samples"]}  # fmt: skip
    torch.save(ck, run / "checkpoint.pt")


def export_policy(
    model: PolicyGNN,
    cfg: PolicyTrainConfig | None = None,
    history: list[dict[str, Any]] | None = None,
    samples: list[int] | None = None,
    path: str | Path | None = None,
) -> Path:
    """Write ``model`` as a policy file (agent/weights.py, kind "policy") with its training
    options, sample counts per phase and history; to ``path`` or ``cfg.out``."""
    tensors = {k: v.detach().float().numpy() for k, v in model.export_tensors().items()}
    prov = {
        "training": {} if cfg is None else asdict(cfg), "samples_per_phase": samples or [],
        "history": history or [], "torch": torch.__version__,
        "exported_at": datetime.datetime.now(datetime.timezone.utc).isoformat(),
    }  # fmt: skip
    target = Path(path if path is not None else (cfg.out if cfg else "policy.l2w"))
    out = write_weights(target, model.config, tensors, prov)
    print(f"wrote {out}", flush=True)
    return out


def model_from_policy(policy: Policy) -> PolicyGNN:
    """The torch model of a loaded policy file (float32, eval mode)."""
    model = PolicyGNN(policy.config)
    with torch.no_grad():
        for name, param in model.export_tensors().items():
            param.copy_(torch.from_numpy(policy.tensors[name]).float())
    return model.eval()


def add_parser(sub: Any) -> None:
    """The ``policy`` subcommand of `python -m trainer`."""
    from trainer.cli import add_dataclass_args, dataclass_from_args

    p = sub.add_parser("policy", help="train the learned controller by imitation and DAgger")
    add_dataclass_args(p, PolicyTrainConfig)

    def run(ns: Any) -> int:
        train_policy(dataclass_from_args(PolicyTrainConfig, ns))
        return 0

    p.set_defaults(fn=run)
