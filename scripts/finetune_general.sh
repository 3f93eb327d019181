#!/usr/bin/env bash
# Candidate B of issue 24 point 4: the general model's GRU fine-tuned on mixf (the mix and the
# robot formations, tree and clusters held out), from weights/general.l2w's GRU, then its
# readouts (trainer head) and error bars (trainer calibrate) into runs/cand/ft-cal.l2w, for
# comparison (benchmarks/trust_table.py --general runs/cand/ft-cal.l2w --no-flood;
# benchmarks/general_goal.py --weights runs/cand/ft-cal.l2w; docs/trust.md). Measured on
# 2026-12-17 at EPOCHS=2 (20,000 graphs, 9 minutes, then 20 for the head): better than the
# shipped readout refit on the formations (trust_table: 15 cells better, 9 worse, 53 goals
# unmet against 60) and worse on the mix (general_goal: 16 cells better, 47 worse); not
# shipped. Resumable (runs/ft-mixf/checkpoint.pt; commit it if a run spans sessions).
#   EPOCHS=10 COUNT=50000 scripts/finetune_general.sh
set -euo pipefail
cd "$(dirname "$0")/.."
EPOCHS=${EPOCHS:-2}
COUNT=${COUNT:-20000}
mkdir -p runs/cand
.venv/bin/python -m trainer train --name "ft-mixf-$COUNT" --init weights/general.l2w \
  --family mixf --size-range 4 100 --degree 0 14 --aspect 4 \
  --train-count "$COUNT" --val-count 1000 --batch-nodes 1280 --epochs "$EPOCHS" --lr 0.0003 \
  --output log --aggregation mean --features one degree log_degree log_size --steps 16 \
  --gate-bias 3 --no-progress --threads 1 --out runs/cand/ft-base.l2w
.venv/bin/python -m trainer head runs/cand/ft-base.l2w --out runs/cand/ft-head.l2w --family mixf \
  --train-count 30000 --epochs 40 --threads 1
.venv/bin/python -m trainer calibrate runs/cand/ft-head.l2w --out runs/cand/ft-cal.l2w
