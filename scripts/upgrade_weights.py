"""Rewrite weights files in the current format version (tensors, config, provenance kept).

    .venv/bin/python scripts/upgrade_weights.py weights/local-T8.l2w ...

A version-1 file gains the version-2 trailer checksum (over header and payload) and an
explicit training envelope, the one `Weights.envelope` derives from its provenance. The
tensors are float32 in both versions, so they are copied bit for bit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agent.weights import FORMAT_VERSION, load_weights, write_weights


def upgrade(path: Path) -> None:
    w = load_weights(path)
    if w.version == FORMAT_VERSION:
        print(f"{path}: already version {FORMAT_VERSION}")
        return
    tensors = {k: v.astype(np.float32) for k, v in w.tensors.items()}
    write_weights(path, w.config, tensors, w.provenance, w.envelope)
    again = load_weights(path)
    assert all(np.array_equal(again.tensors[k], w.tensors[k]) for k in w.tensors)
    print(f"{path}: version {w.version} -> {again.version}, envelope {again.envelope}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="+", type=Path)
    for path in p.parse_args().files:
        upgrade(path)


if __name__ == "__main__":
    main()
