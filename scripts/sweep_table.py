"""Markdown tables of sweep CSVs (python -m trainer sweep) for docs/classical.md.

    python scripts/sweep_table.py docs/sweeps/rgg10/sweep-drop.csv [--kind local|agreed]

One row per axis value, one column per estimator: median / p90 relative error (rounds)."""

from __future__ import annotations

import argparse
import csv


def table(path: str, kind: str) -> str:
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == kind or r["estimator"] == "constant"]
    axis = rows[0]["axis"]
    names = list(dict.fromkeys(r["estimator"] for r in rows))
    if axis == "rounds":  # one row per estimator and rounds
        lines = ["| estimator | rounds | median | p90 | MAE |", "|---|---:|---:|---:|---:|"]
        for r in rows:
            lines.append(
                f"| {r['estimator']} | {r['rounds']} | {float(r['median_rel']):.4f} | "
                f"{float(r['p90_rel']):.4f} | {float(r['mae']):.4f} |"
            )
        return "\n".join(lines)
    values = list(dict.fromkeys(float(r["value"]) for r in rows))
    cell = {(float(r["value"]), r["estimator"]): r for r in rows}
    lines = [
        f"| {axis} | " + " | ".join(names) + " |",
        "|---:|" + "---:|" * len(names),
    ]
    for v in values:
        cells = []
        for n in names:
            r = cell.get((v, n))
            cells.append(
                "-" if r is None else f"{float(r['median_rel']):.3f} / {float(r['p90_rel']):.3f}"
            )
        lines.append(f"| {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("csv", nargs="+")
    p.add_argument("--kind", default="local", choices=("local", "agreed"))
    ns = p.parse_args()
    for path in ns.csv:
        print(f"{path} ({ns.kind}; median / p90 relative error)\n")
        print(table(path, ns.kind))
        print()


if __name__ == "__main__":
    main()
