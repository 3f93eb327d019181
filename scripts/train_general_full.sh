#!/usr/bin/env bash
# The general model at the paper's budget (issue 10, next step): the shipped recipe
# (scripts/train_general.sh) on 100,000 graphs for 100 epochs, about 10 hours on both cores.
# Run it once per session; it resumes from runs/general-full/checkpoint.pt. When it ends,
# compare runs/general-full/general-full.l2w with weights/general.l2w
# (scripts/general_table.py --weights ..., benchmarks/general_goal.py --auto --weights ...)
# before shipping it.
#   scripts/train_general_full.sh [--threads N]
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m trainer train --name general-full \
  --family mix --size-range 4 100 --degree 0 14 --aspect 4 \
  --train-count 100000 --val-count 2000 --batch-nodes 1280 --epochs 100 \
  --output log --aggregation mean --features one degree log_degree log_size --steps 16 \
  --gate-bias 3 --no-progress "$@"
