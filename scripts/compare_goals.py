"""Compare two outputs of benchmarks/general_goal.py cell by cell (trying a new general.l2w).

    .venv/bin/python benchmarks/general_goal.py --count 100 --auto > old.txt   # shipped file
    cp candidate.l2w weights/general.l2w
    .venv/bin/python benchmarks/general_goal.py --count 100 --auto > new.txt
    .venv/bin/python scripts/compare_goals.py old.txt new.txt [--margin 0.005]

Prints every cell (estimate, family, robots) whose median relative error got worse by more
than the margin, then how many got better and worse, then both files' random geometric
cells from 30 robots up side by side (median, 90th percentile, MAE).
"""

from __future__ import annotations

import argparse
import re

CELL = re.compile(r"\s+(rgg|er|ws)\s+(\d+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)")


def cells(path: str) -> dict[tuple[str, str, int], tuple[float, float, float]]:
    """(estimate, family, robots) -> (median, p90, MAE) from one general_goal.py output."""
    out: dict[tuple[str, str, int], tuple[float, float, float]] = {}
    section = ""
    with open(path) as fh:
        for line in fh:
            if line.startswith(("local estimate", "agreed estimate")):
                section = line.split()[0]
            m = CELL.match(line)
            if m and section:
                key = (section, m.group(1), int(m.group(2)))
                out[key] = (float(m.group(3)), float(m.group(4)), float(m.group(5)))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old")
    p.add_argument("new")
    p.add_argument("--margin", type=float, default=0.005, help="a change smaller is noise")
    args = p.parse_args()
    old, new = cells(args.old), cells(args.new)
    if not old or set(old) != set(new):
        raise SystemExit("the two files do not have the same cells (same --count and --sizes?)")
    better = worse = 0
    for key in sorted(old):
        change = new[key][0] - old[key][0]
        if change < -args.margin:
            better += 1
        elif change > args.margin:
            worse += 1
            print(f"worse: {' '.join(map(str, key))}: median {old[key][0]} -> {new[key][0]}")
    print(f"{len(old)} cells: {better} better, {worse} worse by more than {args.margin}")
    for key in sorted(k for k in old if k[1] == "rgg" and k[2] >= 30):
        print(f"  {' '.join(map(str, key)):>14}: {old[key]} -> {new[key]}")


if __name__ == "__main__":
    main()
