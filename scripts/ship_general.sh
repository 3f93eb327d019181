#!/usr/bin/env bash
# Ship the general model (issue 10): the general-full run's checkpoint as it is now (it may
# still be training: scripts/train_general_full.sh), then the hop-profile local readout and
# the team readout fitted on its frozen GRU (python -m trainer head), into weights/general.l2w.
# About 3 minutes for the inputs and 10 for the two readouts on one thread. Then refresh the
# tables: scripts/general_table.py --count 100 and benchmarks/general_goal.py --count 100 --auto.
#   scripts/ship_general.sh [--threads N]
set -euo pipefail
cd "$(dirname "$0")/.."
threads=1
if [[ "${1:-}" == "--threads" ]]; then threads="$2"; fi
base=runs/general-full/general-full-base.l2w
# the run's own options (a checkpoint exports only under them), training nothing
scripts/train_general_full.sh --threads "$threads" --export-only --out "$base"
.venv/bin/python -m trainer head "$base" --out weights/general.l2w --threads "$threads"
