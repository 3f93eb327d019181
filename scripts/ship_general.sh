#!/usr/bin/env bash
# Ship the general model: a GRU (the general-full run's checkpoint, scripts/train_general_full.sh,
# or with --base FILE any weights file whose GRU to keep, such as weights/general.l2w itself),
# then the hop-profile local readout and the team readout fitted on it (python -m trainer head)
# on the mix and the robot formations (--family mixf: tree and clusters held out), then its
# error bars (python -m trainer calibrate), into weights/general.l2w. About 5 minutes for the
# inputs, 10 for the readouts and 1 for the calibration on one thread. Then refresh the tables:
# scripts/general_table.py (weights/README.md) and benchmarks/trust_table.py (docs/trust.md).
#   scripts/ship_general.sh [--threads N] [--base FILE]
set -euo pipefail
cd "$(dirname "$0")/.."
threads=1
base=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --threads) threads="$2"; shift 2 ;;
    --base) base="$2"; shift 2 ;;
    *) echo "ship_general.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
if [[ -z "$base" ]]; then
  base=runs/general-full/general-full-base.l2w
  # the run's own options (a checkpoint exports only under them), training nothing
  scripts/train_general_full.sh --threads "$threads" --export-only --out "$base"
fi
tmp=$(mktemp --suffix .l2w)
.venv/bin/python -m trainer head "$base" --out "$tmp" --family mixf --train-count 30000 \
  --epochs 40 --threads "$threads"
.venv/bin/python -m trainer calibrate "$tmp" --out weights/general.l2w
rm -f "$tmp"
