#!/usr/bin/env bash
# The shipped general model, weights/general.l2w (issue 10): the search's winner
# (docs/general-model.md: mean aggregation, log output, inputs [1, deg, ln deg, ln n], gate
# bias 3, T = 16), trained on 30,000 mixed graphs of 4-100 robots for 25 epochs.
# Rerunning resumes from runs/general2/checkpoint.pt; the weights are exported at the end.
#   scripts/train_general.sh [--threads N] [any other trainer flag]
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m trainer train --name general2 \
  --family mix --size-range 4 100 --degree 0 14 --aspect 4 \
  --train-count 30000 --val-count 2000 --batch-nodes 1280 --epochs 25 \
  --output log --aggregation mean --features one degree log_degree log_size --steps 16 \
  --gate-bias 3 --out runs/general2/general2.l2w --no-progress "$@"
