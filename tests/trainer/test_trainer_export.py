"""Export: round trip, validating loader errors, and torch == numpy parity robot by robot."""

from __future__ import annotations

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
