#!/usr/bin/env bash
# The shipped general model, weights/general.l2w (issue 10): the search's winner
# (docs/general-model.md), trained on 20,000 mixed graphs of 4-100 robots for 30 epochs.
# Rerunning resumes from runs/general/checkpoint.pt; the weights are exported at the end.
#   scripts/train_general.sh [--threads N] [any other trainer flag]
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m trainer train --name general \
  --family mix --size-range 4 100 --degree 0 14 --aspect 4 \
  --train-count 20000 --val-count 2000 --batch-nodes 1280 --epochs 30 \
  --output log --aggregation mean --features one degree log_degree --steps 16 \
  --gate-bias 3 --out weights/general.l2w --no-progress "$@"
