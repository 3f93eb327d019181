"""Export: round trip, validating loader errors, and torch == numpy parity robot by robot."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest
import torch

from agent.model import NumpyGNN
from agent.weights import FORMAT_VERSION, ModelConfig, WeightsError, load_weights
from trainer.data import GraphSpec, generate
from trainer.export import export_model, model_from_weights
from trainer.model import GatedGNN


def lively_model(steps: int, readout: str, seed: int = 0, pool: str = "mean") -> GatedGNN:
    """A random model with larger weights than the default init, so outputs vary."""
    torch.manual_seed(seed)
    model = GatedGNN(ModelConfig(steps=steps, readout=readout, global_pool=pool))
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(1.5)
    return model


@pytest.fixture(scope="module")
def weights_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = lively_model(4, "local")
    return export_model(model, tmp_path_factory.mktemp("w") / "m.l2w", {"note": "test"})


def test_round_trip_keeps_config_tensors_and_provenance(tmp_path: Path) -> None:
    model = lively_model(2, "global")
    path = export_model(model, tmp_path / "g.l2w", {"epochs_trained": 3, "val_mae": 0.1})
    w = load_weights(path)
    assert w.config == model.config and w.version == FORMAT_VERSION
    assert w.provenance["epochs_trained"] == 3 and "exported_at" in w.provenance
    for name, t in model.export_tensors().items():
        np.testing.assert_array_equal(w.tensors[name], t.detach().numpy().astype(np.float64))
    again = model_from_weights(path)
    for k, v in model.state_dict().items():
        torch.testing.assert_close(again.state_dict()[k], v, rtol=0, atol=0)


def _fails(path: Path, *words: str) -> str:
    with pytest.raises(WeightsError) as exc:
        load_weights(path)
    msg = str(exc.value)
    assert "\n" not in msg, "one line"
    assert str(path) in msg, "names the file"
    for w in words:
        assert w in msg.lower(), f"{w!r} not in {msg!r}"
    return msg


def test_truncated_file(weights_file: Path, tmp_path: Path) -> None:
    data = weights_file.read_bytes()
    for cut, word in ((len(data) - 100, "truncated"), (40, "truncated"), (5, "truncated")):
        bad = tmp_path / f"cut{cut}.l2w"
        bad.write_bytes(data[:cut])
        _fails(bad, word)


def test_corrupted_payload_byte(weights_file: Path, tmp_path: Path) -> None:
    data = bytearray(weights_file.read_bytes())
    data[-7] ^= 0x40
    bad = tmp_path / "flip.l2w"
    bad.write_bytes(bytes(data))
    _fails(bad, "corrupt", "checksum")


def test_foreign_file(tmp_path: Path) -> None:
    bad = tmp_path / "picture.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(200))
    _fails(bad, "not a weights file")


def test_future_version(weights_file: Path, tmp_path: Path) -> None:
    data = bytearray(weights_file.read_bytes())
    struct.pack_into("<I", data, 8, FORMAT_VERSION + 1)
    bad = tmp_path / "future.l2w"
    bad.write_bytes(bytes(data))
    _fails(bad, "version", str(FORMAT_VERSION + 1))


def test_missing_file(tmp_path: Path) -> None:
    _fails(tmp_path / "absent.l2w", "cannot read")


def parity_graphs() -> list[np.ndarray]:
    """120 connected graphs, batched by size: rgg and er, 3 to 16 robots."""
    out = []
    for family, seed in (("rgg", 11), ("er", 12)):
        gs = generate(GraphSpec(family, tuple(range(3, 17)), 60, seed=seed, p=0.35))
        out += [gs.adj[n].astype(np.float64) for n in sorted(gs.adj)]
    return out


@pytest.mark.parametrize(
    ("readout", "pool"), [("local", "mean"), ("global", "mean"), ("global", "readout_mean")]
)
@pytest.mark.parametrize("steps", [2, 4, 8])
def test_torch_and_numpy_agree_on_every_robot(
    readout: str, pool: str, steps: int, tmp_path: Path
) -> None:
    model = lively_model(steps, readout, seed=steps, pool=pool)
    numpy_model = NumpyGNN(load_weights(export_model(model, tmp_path / "p.l2w")))
    batches = parity_graphs()
    assert sum(len(b) for b in batches) >= 100
    worst, spread = 0.0, 0.0
    for adj in batches:
        with torch.no_grad():
            theirs = model(torch.from_numpy(adj).float()).numpy()
        if readout == "global":
            theirs = np.repeat(theirs[:, None], adj.shape[1], axis=1)
        ours = np.stack([numpy_model.run_graph(a) for a in adj])
        worst = max(worst, float(np.abs(ours - theirs).max()))
        spread = max(spread, float(ours.std()))
    assert worst < 1e-5, f"max |torch - numpy| = {worst:.2e}"
    assert spread > 1e-3, "outputs should vary between robots and graphs"


# -- format version 2: the checksum covers the header; version 1 still reads ---------------


def _split(data: bytes) -> tuple[int, dict, bytes]:
    """(version, header, payload) of a version-2 file."""
    import json

    _, version, hlen = struct.unpack_from("<8sII", data)
    header = json.loads(data[16 : 16 + hlen])
    return version, header, data[16 + hlen : -32]


def _join(version: int, header: dict, payload: bytes, digest: bool) -> bytes:
    import hashlib
    import json

    hb = json.dumps(header).encode()
    body = struct.pack("<8sII", b"L2GNNWTS", version, len(hb)) + hb + payload
    return body + (hashlib.sha256(body).digest() if digest else b"")


def test_version_1_files_still_load(weights_file: Path, tmp_path: Path) -> None:
    """A version-1 file (no trailer, no envelope) reads; its envelope comes from provenance."""
    _, header, payload = _split(weights_file.read_bytes())
    del header["envelope"]
    header["provenance"]["train_data"] = {"family": "rgg", "sizes": [9, 10, 11], "radius": 0.45}
    old = tmp_path / "v1.l2w"
    old.write_bytes(_join(1, header, payload, digest=False))
    w = load_weights(old)
    assert w.version == 1 and w.config == load_weights(weights_file).config
    assert w.envelope == {
        "sizes": [9, 11],
        "families": ["rgg"],
        "mean_degree": [1.7778, 9.0909],
        "degree": [1, 10],
    }


def test_the_envelope_is_written_and_read_back(tmp_path: Path) -> None:
    env = {"sizes": [4, 100], "mean_degree": [2.0, 14.5], "degree": [1, 30], "families": ["er"]}
    path = export_model(lively_model(2, "local"), tmp_path / "e.l2w", {}, env)
    assert load_weights(path).envelope == env
    with pytest.raises(WeightsError, match="envelope"):
        export_model(lively_model(2, "local"), tmp_path / "f.l2w", {}, {"sizes": [4]})


def _tamper(header: dict, path: str, value: object) -> dict:
    import copy

    out = copy.deepcopy(header)
    node = out
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    node[keys[-1] if not isinstance(node, list) else int(keys[-1])] = value
    return out


# (header field, new value, words the one-line error must hold when the header is NOT
# covered by a checksum, i.e. in a version-1 file: every field is checked by type and range)
TAMPER = [
    ("config.steps", 3, None),  # plausible: only the version-2 checksum can catch it
    ("config.readout", "global", None),
    ("config.steps", True, "steps"),
    ("config.steps", 8.5, "steps"),
    ("config.steps", 100_000, "steps"),
    ("config.steps", 0, "steps"),
    ("config.readout", "sideways", "readout"),
    ("config.features", "one", "features"),
    ("config.hidden_size", "100", "hidden_size"),
    ("tensors.0.offset", "0", "offset"),
    ("tensors.0.nbytes", 1.5, "offset"),
    ("tensors.0.shape", "100x100", "shape"),
    ("tensors.0.name", 7, "unexpected tensor"),
    ("payload_nbytes", "many", "payload_nbytes"),
    ("envelope", {"sizes": [9]}, "envelope"),
]


@pytest.mark.parametrize(
    ("field", "value", "words"), TAMPER, ids=[f"{t[0]}={t[1]!r}" for t in TAMPER]
)
def test_a_changed_header_is_refused_in_one_line(
    weights_file: Path, tmp_path: Path, field: str, value: object, words: str | None
) -> None:
    version, header, payload = _split(weights_file.read_bytes())
    bad = _tamper(header, field, value)
    # version 2: the trailing checksum no longer matches, whatever the change
    v2 = tmp_path / "v2.l2w"
    v2.write_bytes(_join(version, bad, payload, digest=False) + _digest_of(weights_file))
    _fails(v2, "checksum")
    # version 1 (no checksum over the header): the field checks catch all but the plausible
    v1 = tmp_path / "v1.l2w"
    v1.write_bytes(_join(1, bad, payload, digest=False))
    if words is None:
        assert load_weights(v1).version == 1
    else:
        _fails(v1, words.lower())


def _digest_of(path: Path) -> bytes:
    return path.read_bytes()[-32:]


# -- the general model's parts: the numpy agent mirrors them exactly -----------------------

GENERAL = [
    ModelConfig(steps=3, aggregation="mean", output="log", features=("one", "degree", "log_degree")),  # noqa: E501
    ModelConfig(steps=4, aggregation="mean", output="log", features=("one", "random", "random")),
    ModelConfig(steps=2, aggregation="sum", output="log", features=("one", "degree", "random")),
    ModelConfig(
        steps=3, readout="global", global_pool="readout_mean", aggregation="mean", output="log",
        features=("one", "log_degree", "random"),
    ),
    ModelConfig(steps=3, aggregation="mean", output="log", features=("one", "log_degree", "log_size")),  # noqa: E501
    ModelConfig(
        steps=4, aggregation="mean", output="log", features=("one", "degree", "log_size"),
        readout_inputs=("hops",),
    ),
    ModelConfig(
        steps=3, aggregation="mean", output="log", features=("one", "log_degree", "log_size"),
        readout_inputs=("hops",), team_readout=True,
    ),
]  # fmt: skip


@pytest.mark.parametrize(
    "cfg",
    GENERAL,
    ids=lambda c: (
        f"{c.aggregation}-{c.output}-{c.readout}-" + "+".join(c.features + c.readout_inputs)
    ),
)
def test_general_parts_torch_equals_numpy_and_fused_equals_loop(
    cfg: ModelConfig, tmp_path: Path
) -> None:
    from agent.inputs import random_inputs

    torch.manual_seed(7)
    model = GatedGNN(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(1.5)
    numpy_model = NumpyGNN(load_weights(export_model(model, tmp_path / "g.l2w")))
    k = cfg.random_inputs
    worst = spread = 0.0
    for adj in parity_graphs():
        n = adj.shape[1]
        rand = np.stack([random_inputs(g, [str(i) for i in range(n)], k) for g in range(len(adj))])
        rt = torch.from_numpy(rand).float() if k else None
        with torch.no_grad():
            a = torch.from_numpy(adj).float()
            theirs = model.estimate(a, rt)
            model.fused = False
            loop = model.estimate(a, rt)
            model.fused = True
        torch.testing.assert_close(theirs, loop, atol=1e-5, rtol=1e-5)
        theirs = theirs.numpy()
        if cfg.readout == "global":
            theirs = np.repeat(theirs[:, None], n, axis=1)
        ours = np.stack(
            [numpy_model.run_graph(a, r if k else None) for a, r in zip(adj, rand, strict=True)]
        )
        assert np.all(ours > 0), "a log-output model never estimates below 0"
        worst = max(worst, float(np.max(np.abs(ours - theirs) / np.maximum(1.0, np.abs(ours)))))
        spread = max(spread, float(ours.std()))
    assert worst < 1e-5, f"max relative |torch - numpy| = {worst:.2e}"
    assert spread > 1e-3


def test_random_inputs_are_a_documented_hash_of_seed_and_id() -> None:
    import hashlib

    from agent.inputs import random_input

    digest = hashlib.sha256(b"l2gnn-random-input:5:robot-7:1").digest()
    want = int.from_bytes(digest[:8], "little") / 2**64
    got = random_input(5, "robot-7", 2)
    assert got[1] == want and got[0] != got[1] and 0 <= got.min() and got.max() < 1
    assert np.array_equal(random_input(5, "robot-7", 2), got)  # no state: the same again
    assert not np.array_equal(random_input(6, "robot-7", 2), got)


def test_a_model_with_the_team_size_input_needs_it_and_sees_ln_n() -> None:
    model = NumpyGNN.__new__(NumpyGNN)
    model.config = ModelConfig(hidden_size=8, features=("one", "log_size"))
    with pytest.raises(ValueError, match="team size"):
        model.initial_state(2.0)
    assert model.initial_state(2.0, size=20)[:3].tolist() == [1.0, float(np.log(20)), 0.0]


def test_a_model_with_random_inputs_needs_them() -> None:
    model = NumpyGNN.__new__(NumpyGNN)
    model.config = ModelConfig(hidden_size=8, features=("one", "random"))
    with pytest.raises(ValueError, match="random inputs"):
        model.initial_state(2.0)
    with pytest.raises(ValueError, match="shape"):
        model.initial_state(2.0, np.zeros(3))
    assert model.initial_state(2.0, np.array([0.25]))[:3].tolist() == [1.0, 0.25, 0.0]
    with pytest.raises(ValueError, match="twice"):
        ModelConfig(features=("one", "degree", "degree"))


def test_a_hop_readout_is_recorded_only_where_used_and_validated(tmp_path: Path) -> None:
    plain = ModelConfig(steps=3)
    assert "readout_inputs" not in plain.to_dict()  # older files keep their bytes
    hops = ModelConfig(steps=3, readout_inputs=("hops",))
    assert hops.to_dict()["readout_inputs"] == ["hops"]
    assert ModelConfig.from_dict(hops.to_dict()) == hops
    assert hops.tensor_shapes()["readout.hidden.weight"] == (100, 100 + 3 + 4)
    with pytest.raises(ValueError, match="readout_inputs"):
        ModelConfig(readout_inputs=("hops", "hops"))
    with pytest.raises(ValueError, match="readout_inputs"):
        ModelConfig(readout_inputs=("eyes",))
    with pytest.raises(ValueError, match="local readout"):
        ModelConfig(readout="global", readout_inputs=("hops",))
    torch.manual_seed(0)
    path = export_model(GatedGNN(hops), tmp_path / "h.l2w")
    model = NumpyGNN(load_weights(path))
    h = np.zeros(100)
    with pytest.raises(ValueError, match="hop profile"):
        model.readout_local(h)
    with pytest.raises(ValueError, match="shape"):
        model.readout_local(h, np.zeros(6))
    assert np.isfinite(model.readout_local(h, np.zeros(7)))


def test_a_team_readout_is_a_second_mlp_the_agreement_pools(tmp_path: Path) -> None:
    cfg = ModelConfig(steps=2, team_readout=True, output="log", aggregation="mean")
    assert cfg.to_dict()["team_readout"] is True and "team_readout" not in ModelConfig().to_dict()
    assert cfg.tensor_shapes()["team.hidden.weight"] == (100, 100)
    with pytest.raises(ValueError, match="team_readout"):
        ModelConfig(readout="global", team_readout=True)
    torch.manual_seed(1)
    model = GatedGNN(cfg)
    numpy_model = NumpyGNN(load_weights(export_model(model, tmp_path / "t.l2w")))
    for adj in parity_graphs()[:3]:
        with torch.no_grad():
            want = model.agree_values(torch.from_numpy(adj).float()).numpy()
            local = model(torch.from_numpy(adj).float()).numpy()
        got = np.stack([numpy_model.agree_value(numpy_model.final_states(a)) for a in adj])
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        assert not np.allclose(got, local)


def test_preloaded_weights_are_reused_only_while_the_file_is_unchanged(
    weights_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The zygote preloads the run's weights for the robots it forks (agent.__main__.warm);
    a file changed since is read and checked again, never answered from the old load."""
    from agent import weights as w

    monkeypatch.setattr(w, "_PRELOADED", {})
    path = tmp_path / "kept.l2w"
    path.write_bytes(weights_file.read_bytes())
    w.preload(path)
    assert load_weights(path) is load_weights(str(path))  # the kept object, by either spelling
    data = bytearray(path.read_bytes())
    data[-7] ^= 0x40  # same size and inode, new contents
    before = path.stat().st_mtime_ns
    path.write_bytes(bytes(data))
    # file times move in clock ticks: make sure this write is seen as one
    os.utime(path, ns=(before + 10**6, before + 10**6))
    _fails(path, "corrupt", "checksum")
    path.unlink()
    _fails(path, "cannot read")


def test_warm_never_raises_and_keeps_only_good_weights(
    weights_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from agent import weights as w
    from agent.__main__ import warm

    monkeypatch.setattr(w, "_PRELOADED", {})
    base = ["--id", "1", "--neighbors", "0", "--run-id", "r", "--log", str(tmp_path / "1.jsonl")]
    bad = tmp_path / "bad.l2w"
    bad.write_bytes(b"junk")
    warm([*base, "--weights", str(bad)])  # the robot itself reports it
    warm(["--no-such-flag"])
    assert w._PRELOADED == {}
    warm([*base, "--weights", str(weights_file)])
    assert list(w._PRELOADED) == [str(weights_file)]
    assert not (tmp_path / "1.jsonl").exists()  # warm opens no log


def test_tensors_that_share_bytes_are_refused_even_with_a_fresh_checksum(
    weights_file: Path, tmp_path: Path
) -> None:
    version, header, payload = _split(weights_file.read_bytes())
    bad = _tamper(header, "tensors.1.offset", header["tensors"][0]["offset"])  # both at 0
    path = tmp_path / "shared.l2w"
    path.write_bytes(_join(version, bad, payload, digest=True))
    _fails(path, "tile")
    padded = tmp_path / "padded.l2w"
    header["payload_nbytes"] = len(payload) + 4
    import hashlib

    header["payload_sha256"] = hashlib.sha256(payload + b"\0" * 4).hexdigest()
    padded.write_bytes(_join(version, header, payload + b"\0" * 4, digest=True))
    _fails(padded, "tile")


def test_a_tensor_listed_twice_is_refused_by_name_even_with_a_fresh_checksum(
    weights_file: Path, tmp_path: Path
) -> None:
    version, header, payload = _split(weights_file.read_bytes())
    first = header["tensors"][0]
    twice = _tamper(header, "tensors.1", dict(first, shape="not checked before the name"))
    path = tmp_path / "twice.l2w"
    path.write_bytes(_join(version, twice, payload, digest=True))
    assert f"tensor {first['name']} is listed twice" in _fails(path)


def _calibration():  # noqa: ANN202
    from agent.interval import Calibration

    # size bins 2 (edges [10, 50]), spread bins 2 (edge [0.3]), share bins 2 (edge [0.5])
    def table(base: float, wide: bool) -> list:
        cell = lambda i, j, k: base * (1 + i + 2 * j + 4 * k)  # noqa: E731
        if wide:
            return [[[[cell(i, j, k), 2 * cell(i, j, k)] for k in range(2)] for j in range(2)]
                    for i in range(3)]  # fmt: skip
        return [[[cell(i, j, k) for k in range(2)] for j in range(2)] for i in range(3)]

    return Calibration.from_dict(
        {
            "level": 0.9,
            "size_edges": [10, 50],
            "cv_edges": [0.3],
            "low_edges": [0.5],
            "agreed_lo": table(-0.01, False),
            "agreed_hi": table(0.01, False),
            "local_lo": table(-0.02, True),
            "local_hi": table(0.02, True),
            "calibrated_on": {"family": "mixf"},
        }
    )


def test_an_interval_is_written_read_back_and_applied(tmp_path: Path) -> None:
    import math

    from agent.interval import features
    from agent.weights import write_weights

    model = lively_model(2, "local")
    tensors = {k: v.detach().numpy() for k, v in model.export_tensors().items()}
    cal = _calibration()
    path = write_weights(tmp_path / "i.l2w", model.config, tensors, {}, None, cal)
    w = load_weights(path)
    assert w.version == 3 and w.interval == cal
    ring = [2] * 60  # spread 0 (bin 0), all of degree 2 (share 1: bin 1); size 60: bin 2
    assert features(ring) == (0.0, 1.0)
    lo, hi = w.interval.agreed(2.0, 60, ring)
    cell = 1 + 2 + 0 + 4  # i = 2, j = 0, k = 1
    assert (lo, hi) == pytest.approx((2.0 * math.exp(-0.01 * cell), 2.0 * math.exp(0.01 * cell)))
    star = [8] + [1] * 8  # spread > 0.3 (bin 1), share 8/9 (bin 1); size 9: bin 0
    cell = 1 + 0 + 2 + 4
    assert w.interval.local(1.0, 9, star, True) == pytest.approx(
        (math.exp(-0.04 * cell), math.exp(0.04 * cell))
    )
    assert load_weights(export_model(model, tmp_path / "n.l2w", {})).interval is None


# size bins 3 (edges [10, 50]), cycle-rank bins 2 (edge [0.005]: trees first), leaf bins 3
_SHAPE = {
    "cycle_edges": [0.005],
    "leaf_edges": [0.15, 0.6],
    "counts": [[[5, 0, 5], [5, 5, 5]], [[5, 1, 5], [5, 5, 5]], [[5, 2, 5], [5, 5, 5]]],
    "min_count": 2,
}


def test_a_shape_the_calibration_never_saw_is_named_and_old_files_have_no_check(
    tmp_path: Path,
) -> None:
    """Teams in a cell with fewer than min_count calibration graphs get a reason; a line
    (2 leaves) and a star (all leaves but the hub) do not, a bushy tree does; a calibration
    without ``shape`` checks nothing. The shape is written and read back."""
    import dataclasses

    from agent.interval import Calibration, shape_features
    from agent.weights import write_weights

    cal = Calibration.from_dict({**_calibration().to_dict(), "shape": _SHAPE})
    model = lively_model(2, "local")
    tensors = {k: v.detach().numpy() for k, v in model.export_tensors().items()}
    path = write_weights(tmp_path / "s.l2w", model.config, tensors, {}, None, cal)
    cal = load_weights(path).interval
    assert cal is not None and cal.shape is not None and cal.to_dict()["shape"] == _SHAPE
    line = [1] + [2] * 18 + [1]  # 20 robots, a tree, 10 % leaves
    star = [19] + [1] * 19
    bushy = [3] * 9 + [1] * 11  # 20 robots, 19 links: a tree, 55 % leaves
    assert shape_features(bushy) == (0.0, 0.55)
    assert cal.shape_reason(20, line) is None and cal.shape_reason(20, star) is None
    why = cal.shape_reason(20, bushy)
    assert why is not None and "like 1 of the 26 calibration graphs of 10-49 robots" in why
    assert "cycle rank 0.00 per robot, 55 % leaves" in why
    assert cal.shape_reason(60, bushy + bushy + bushy) is None  # 2 alike at 50 or more
    assert dataclasses.replace(cal, shape=None).shape_reason(20, bushy) is None


@pytest.mark.parametrize(
    "change, words",
    [
        ({"level": 1.5}, "level"),
        ({"size_edges": [50, 10]}, "increase"),
        ({"agreed_lo": [[[0.5, 0.5], [0.5, 0.5]]] * 3}, "above"),
        ({"local_hi": [[1, 1]]}, "shape"),
        ({"extra": 1}, "keys"),
        ({"shape": {"cycle_edges": [0.1]}}, "shape must be an object"),
        ({"shape": {**_SHAPE, "counts": [[[1, 2]]]}}, "shape counts"),
        ({"shape": {**_SHAPE, "min_count": 0}}, "min_count"),
        ({"shape": {**_SHAPE, "counts": [[[0.5, 0, 0]] * 2] * 3}}, "whole numbers"),
    ],
)
def test_a_bad_interval_is_refused_in_one_line(
    change: dict, words: str, weights_file: Path, tmp_path: Path
) -> None:
    version, header, payload = _split(weights_file.read_bytes())
    header["interval"] = {**_calibration().to_dict(), **change}
    path = tmp_path / "bad-interval.l2w"
    path.write_bytes(_join(3, header, payload, digest=True))
    _fails(path, "interval", words)
