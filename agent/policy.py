"""A learned controller, numpy only: the GNN policy of trainer/policy.py, read from its file
and run on one robot's `Sense` (agent/control.py), a drop-in for `Controller`.

    from agent.policy import LearnedController
    ctrl = LearnedController("weights/policy-connectivity.l2w", radius=2.5, speed_max=0.25)
    u = ctrl.velocity(sense)          # [2], |u| <= speed_max

**Frame.** Everything is written in the robot's goal frame: a = (g - p) / |g - p| (the x
axis; (1, 0) at the goal), a_perp = (-a_y, a_x). A vector x of the world is [a.x, a_perp.x]
there, and the network's output is rotated back. So the policy is equivariant to rotations
of the world by construction (it sees no absolute heading).

**Features** (`self_features`, `edge_features`: the names are in the file, `SELF_FEATURES`,
`EDGE_FEATURES`), from the fields of `Sense` and the constants the robot runs with (R, V,
`ControlParams`), nothing global:

- self: ``goal_distance`` min(|g - p| / R, 1); ``goal_speed`` |sat(k (g - p))| / V (the
  goal controller's speed, over V); ``estimate`` clip(lambda / lambda*, 0, 4); ``goal_share``
  s(lambda); ``gain`` c / (1 + c) and ``log_gain`` min(ln(1 + c) / 10, 1) of the teacher's
  gain c(lambda) (both 1 at and below the floor, where c is infinite); ``at_floor`` 1 where
  lambda <= eps; ``fiedler`` v_i (0 without one) and ``has_fiedler``;
- per neighbour j: ``dx``, ``dy`` (p_j - p_i) / R in the frame; ``distance`` d_ij / R;
  ``weight`` w(d_ij) and ``slope`` w'(d_ij) R (agent/radio.py); ``gap`` (v_i - v_j)^2 and
  ``gap_abs`` |v_i - v_j| (0 where either component is unknown).

**Network** (one round of message passing, all of it computed by the robot from its own
state and its neighbours' messages, which it already receives):

    m_ij = W_m2 relu(W_m1 [x_i, e_ij] + b_m1) + b_m2            (message MLP, per edge)
    M_i  = sum_{j in N_i} m_ij                                    (0 without neighbours)
    y_i  = W_r3 relu(W_r2 relu(W_r1 [x_i, M_i] + b_r1) + b_r2) + b_r3     (readout, [2])
    u_i  = V sat_1(y_i) rotated back to the world,    sat_1(y) = y min(1, 1 / |y|)

**Outside the network**, as the teacher (agent/control.py's connectivity controller) does:
no estimate yet (None): hold still; estimate <= 0 (disconnected): full speed toward
``others``, or hold still without them (`Controller.toward`). Those are rules the teacher
states exactly and its rollouts rarely visit (it keeps the team connected), so nothing
would be learnt there.

`load_policy` reads a policy file (agent/weights.py's container with ``"kind": "policy"``);
`PolicyConfig` is its header's ``config``. A corrupt file, an estimator's file or a config
that does not match its tensors raises a one-line `WeightsError`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.control import Controller, ControlParams, Sense, connectivity_gain, goal_share, saturate
from agent.radio import link_weight, link_weight_slope
from agent.values import is_int
from agent.weights import MAX_SIZE, read_container, read_tensors

SELF_FEATURES = ("goal_distance", "goal_speed", "estimate", "goal_share", "gain", "log_gain",
                 "at_floor", "fiedler", "has_fiedler")  # fmt: skip
EDGE_FEATURES = ("dx", "dy", "distance", "weight", "slope", "gap", "gap_abs")
#: the teacher a file imitates (its provenance says how it was trained)
TEACHERS = ("connectivity",)


@dataclass(frozen=True)
class PolicyConfig:
    """What rebuilds the policy: a policy file's header ``config`` (module docstring)."""

    hidden: int = 64
    self_features: tuple[str, ...] = SELF_FEATURES
    edge_features: tuple[str, ...] = EDGE_FEATURES
    teacher: str = "connectivity"
    #: the ControlParams the features read (threshold, floor, gains) and the file runs with
    control: dict[str, float] = field(default_factory=lambda: asdict(ControlParams()))
    kind: str = field(default="policy", init=False)

    def __post_init__(self) -> None:
        if (
            isinstance(self.hidden, bool)
            or not is_int(self.hidden)
            or not 1 <= self.hidden <= MAX_SIZE
        ):
            raise ValueError(f"hidden must be an int in 1..{MAX_SIZE}, not {self.hidden!r}")
        if tuple(self.self_features) != SELF_FEATURES:
            raise ValueError(
                f"self_features must be {list(SELF_FEATURES)}, not {self.self_features!r}"
            )
        if tuple(self.edge_features) != EDGE_FEATURES:
            raise ValueError(
                f"edge_features must be {list(EDGE_FEATURES)}, not {self.edge_features!r}"
            )
        if self.teacher not in TEACHERS:
            raise ValueError(f"teacher must be one of {TEACHERS}, not {self.teacher!r}")
        if not isinstance(self.control, dict):
            raise ValueError(f"control must be an object of ControlParams, not {self.control!r}")
        ControlParams(**self.control)  # TypeError or ValueError on a bad one

    @property
    def params(self) -> ControlParams:
        return ControlParams(**self.control)

    def to_dict(self) -> dict[str, Any]:
        return {"hidden": self.hidden, "self_features": list(self.self_features),
                "edge_features": list(self.edge_features), "teacher": self.teacher,
                "control": dict(self.control)}  # fmt: skip

    @classmethod
    def from_dict(cls, d: Any) -> PolicyConfig:
        if not isinstance(d, dict):
            raise ValueError("config must be an object")
        extra = set(d) - set(cls().to_dict())
        if extra:
            raise ValueError(f"unknown config keys {sorted(extra)}")
        kw = dict(d)
        for key in ("self_features", "edge_features"):
            if key in kw:
                if not isinstance(kw[key], list):
                    raise ValueError(f"{key} must be a list of names, not {kw[key]!r}")
                kw[key] = tuple(kw[key])
        return cls(**kw)

    def tensor_shapes(self) -> dict[str, tuple[int, ...]]:
        """Every tensor of the policy, in file order, with its shape."""
        h, fs, fe = self.hidden, len(self.self_features), len(self.edge_features)
        return {
            "message.0.weight": (h, fs + fe), "message.0.bias": (h,),
            "message.1.weight": (h, h), "message.1.bias": (h,),
            "readout.0.weight": (h, fs + h), "readout.0.bias": (h,),
            "readout.1.weight": (h, h), "readout.1.bias": (h,),
            "readout.2.weight": (2, h), "readout.2.bias": (2,),
        }  # fmt: skip


@dataclass(frozen=True)
class Policy:
    """A loaded, validated policy file."""

    config: PolicyConfig
    tensors: dict[str, np.ndarray]
    provenance: dict[str, Any] = field(default_factory=dict)


def load_policy(path: str | Path) -> Policy:
    """Read and validate a policy file, or raise a one-line `WeightsError`."""
    _, header, payload, fail = read_container(path, "policy")
    try:
        config = PolicyConfig.from_dict(header["config"])
    except (TypeError, ValueError) as exc:
        raise fail(f"bad policy config ({str(exc).splitlines()[0]})") from None
    tensors = read_tensors(header["tensors"], config.tensor_shapes(), payload, fail)
    prov = header["provenance"] if isinstance(header["provenance"], dict) else {}
    return Policy(config, tensors, prov)


def frame(sense: Sense) -> np.ndarray:
    """The goal frame's axes as rows [[a], [a_perp]] (module docstring): world -> frame is
    ``F @ x``, frame -> world ``F.T @ y``."""
    gap = np.asarray(sense.goal, dtype=np.float64) - np.asarray(sense.position, np.float64)
    norm = float(np.linalg.norm(gap))
    a = gap / norm if norm > 1e-12 else np.array([1.0, 0.0])
    return np.array([[a[0], a[1]], [-a[1], a[0]]])


def features(
    sense: Sense, radius: float, speed_max: float, params: ControlParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(self features [Fs], edge features [m, Fe], frame [2, 2]) of a robot with an estimate
    > 0 (module docstring, in `SELF_FEATURES` and `EDGE_FEATURES` order)."""
    assert sense.estimate is not None
    rot = frame(sense)
    p = np.asarray(sense.position, dtype=np.float64)
    dist = float(np.linalg.norm(np.asarray(sense.goal, dtype=np.float64) - p))
    lam = float(sense.estimate)
    c = connectivity_gain(lam, params)
    mine = 0.0 if sense.fiedler is None else float(sense.fiedler)
    x = np.array([
        min(dist / radius, 1.0), min(params.goal_gain * dist, speed_max) / speed_max,
        min(max(lam / params.threshold, 0.0), 4.0), goal_share(lam, params),
        1.0 if math.isinf(c) else c / (1.0 + c),
        1.0 if math.isinf(c) else min(math.log1p(c) / 10.0, 1.0),
        float(lam <= params.floor), mine, float(sense.fiedler is not None),
    ])  # fmt: skip
    rows = []
    for q, f in sense.neighbors.values():
        off = np.asarray(q, dtype=np.float64) - p
        d = float(np.linalg.norm(off))
        known = sense.fiedler is not None and f is not None and not math.isnan(f)
        gap = (mine - float(f)) ** 2 if known and f is not None else 0.0
        local = rot @ off / radius
        slope = float(link_weight_slope(d, radius)) * radius
        rows.append(
            [local[0], local[1], d / radius, float(link_weight(d, radius)), slope, gap, gap**0.5]
        )
    edges = np.array(rows, dtype=np.float64).reshape(len(rows), len(EDGE_FEATURES))
    return x, edges, rot


def _relu(z: np.ndarray) -> np.ndarray:
    return np.maximum(z, 0.0)


def network(t: dict[str, np.ndarray], x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The network of the module docstring on one robot: y [2] in the frame, |y| <= 1."""
    if len(edges):
        inp = np.concatenate([np.broadcast_to(x, (len(edges), len(x))), edges], axis=1)
        hid = _relu(inp @ t["message.0.weight"].T + t["message.0.bias"])
        agg = (hid @ t["message.1.weight"].T + t["message.1.bias"]).sum(axis=0)
    else:
        agg = np.zeros(len(t["message.1.bias"]))
    h = _relu(np.concatenate([x, agg]) @ t["readout.0.weight"].T + t["readout.0.bias"])
    h = _relu(h @ t["readout.1.weight"].T + t["readout.1.bias"])
    return saturate(h @ t["readout.2.weight"].T + t["readout.2.bias"], 1.0)


class LearnedController:
    """A robot's learned controller, a drop-in for agent/control.py `Controller`."""

    kind = "learned"

    def __init__(self, policy: str | Path | Policy, radius: float, speed_max: float) -> None:
        self.policy = policy if isinstance(policy, Policy) else load_policy(policy)
        self.params = self.policy.config.params
        # the teacher's exact rules outside the network, and its argument checks
        self.rules = Controller("connectivity", radius, speed_max, self.params)
        self.radius, self.speed_max = radius, speed_max

    def velocity(self, sense: Sense) -> np.ndarray:
        """This round's velocity [d], norm <= ``speed_max``."""
        position = np.asarray(sense.position, dtype=np.float64)
        if sense.estimate is None:
            return np.zeros_like(position)
        if sense.estimate <= 0.0:
            return self.rules.velocity(sense)  # reconnect (or hold still), as the teacher
        x, edges, rot = features(sense, self.radius, self.speed_max, self.params)
        y = network(self.policy.tensors, x, edges)
        return saturate(self.speed_max * (rot.T @ y), self.speed_max)
