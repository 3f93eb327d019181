"""agent/policy.py: the learned controller loads only a good policy file, keeps the speed
limit and, shipped, goes to its goal and reconnects as the teacher does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.control import ControlParams, Sense
from agent.policy import SELF_FEATURES, LearnedController, Policy, PolicyConfig, load_policy
from agent.weights import WeightsError, load_weights, write_weights

SHIPPED = Path(__file__).resolve().parents[2] / "weights" / "policy-connectivity.l2w"
ESTIMATOR = Path(__file__).resolve().parents[2] / "weights" / "local-T2.l2w"
R, V = 2.5, 0.25


def random_policy(hidden: int = 8, seed: int = 0) -> Policy:
    cfg = PolicyConfig(hidden=hidden)
    rng = np.random.default_rng(seed)
    return Policy(cfg, {k: rng.normal(0, 2.0, s) for k, s in cfg.tensor_shapes().items()})


def test_the_shipped_file_loads_and_says_what_it_is() -> None:
    p = load_policy(SHIPPED)
    assert p.config.self_features == SELF_FEATURES and p.config.hidden == 64
    assert p.config.params == ControlParams()
    assert p.provenance["training"]["seeds"] and p.provenance["history"]


def test_each_reader_refuses_the_other_kind_in_one_line() -> None:
    with pytest.raises(WeightsError, match="holds estimator weights, not policy weights") as e:
        load_policy(ESTIMATOR)
    assert "\n" not in str(e.value)
    with pytest.raises(
        WeightsError, match="holds policy weights, not estimator weights.*load_policy"
    ):
        load_weights(SHIPPED)


def test_corrupt_and_mismatched_files_are_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.l2w"
    data = bytearray(SHIPPED.read_bytes())
    data[len(data) // 2] ^= 1
    bad.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="checksum"):
        load_policy(bad)
    bad.write_bytes(SHIPPED.read_bytes()[:40])
    with pytest.raises(WeightsError, match="truncated|corrupt"):
        load_policy(bad)
    with pytest.raises(WeightsError, match="cannot read"):
        load_policy(tmp_path / "absent.l2w")
    p = random_policy()
    small = {k: v[..., :1] if k == "readout.2.weight" else v for k, v in p.tensors.items()}
    with pytest.raises(WeightsError, match="shape"):
        write_weights(bad, p.config, small)
    with pytest.raises(ValueError, match="self_features"):
        PolicyConfig.from_dict({**p.config.to_dict(), "self_features": ["goal_distance"]})
    with pytest.raises(ValueError, match="unknown config keys"):
        PolicyConfig.from_dict({**p.config.to_dict(), "extra": 1})


def test_speed_limit_holds_for_wild_weights() -> None:
    ctrl = LearnedController(random_policy(seed=1), R, V)
    rng = np.random.default_rng(2)
    for _ in range(50):
        p = rng.normal(size=2)
        nbrs = {str(j): (p + rng.uniform(-2, 2, 2), float(rng.normal())) for j in range(4)}
        s = Sense(position=p, goal=rng.normal(0, 9, 2), estimate=float(rng.uniform(0.01, 2)),
                  fiedler=float(rng.normal()), neighbors=nbrs)  # fmt: skip
        assert np.linalg.norm(ctrl.velocity(s)) <= V * (1 + 1e-12)
    assert ctrl.kind == "learned" and ctrl.params.threshold == ControlParams().threshold


def test_the_rules_outside_the_network_are_the_teachers() -> None:
    ctrl = LearnedController(random_policy(), R, V)
    p = np.zeros(2)
    still = Sense(position=p, goal=np.array([5.0, 0.0]), estimate=None, fiedler=None)
    assert np.array_equal(ctrl.velocity(still), np.zeros(2))
    split = Sense(position=p, goal=np.array([5.0, 0.0]), estimate=0.0, fiedler=0.1,
                  others=np.array([0.0, -3.0]))  # fmt: skip
    assert np.allclose(ctrl.velocity(split), [0.0, -V])


@pytest.mark.parametrize("goal", [(6.0, 0.0), (0.0, -6.0), (-4.0, 4.0)])
def test_shipped_robot_far_from_its_goal_alone_goes_toward_it(goal: tuple[float, float]) -> None:
    ctrl = LearnedController(SHIPPED, R, V)
    p = np.array([1.0, 2.0])
    g = p + np.array(goal)
    u = ctrl.velocity(Sense(position=p, goal=g, estimate=1.5, fiedler=0.3))
    heading = (g - p) / np.linalg.norm(g - p)
    assert float(u @ heading) > 0.9 * V  # toward the goal, near full speed


def test_shipped_robot_at_a_stretched_link_below_threshold_does_not_pull_away() -> None:
    """Estimate near the floor, goal straight away from the only neighbour at 0.9 R: the
    teacher ascends lambda_2 (toward the neighbour); so must the policy, not go to its goal."""
    ctrl = LearnedController(SHIPPED, R, V)
    p, q = np.zeros(2), np.array([-0.9 * R, 0.0])
    s = Sense(position=p, goal=np.array([8.0, 0.0]), estimate=0.08, fiedler=0.5,
              neighbors={"1": (q, -0.5)})  # fmt: skip
    assert float(ctrl.velocity(s)[0]) < 0.0


def test_an_unknown_kind_is_refused_by_both_readers(tmp_path: Path) -> None:
    import hashlib

    path = write_weights(tmp_path / "p.l2w", random_policy().config, random_policy().tensors)
    body = path.read_bytes()[:-32].replace(b'"kind": "policy"', b'"kind": "mystery"')
    hlen = int.from_bytes(body[12:16], "little") + 1  # "mystery" is a byte longer
    body = body[:12] + hlen.to_bytes(4, "little") + body[16:]
    path.write_bytes(body + hashlib.sha256(body).digest())  # a valid checksum again
    for reader in (load_policy, load_weights):
        with pytest.raises(WeightsError, match="unknown kind 'mystery'"):
            reader(path)
