#!/usr/bin/env bash
# The sweeps behind docs/classical.md (issue 13): learned against classical along each axis,
# 100 fresh graphs per cell, CSV and PNG under docs/sweeps/. Resumable (rerun to continue).
#   scripts/sweeps.sh [--count N]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
COUNT=${COUNT:-100}
$PY -m trainer sweep --axis rounds --size 10 --count "$COUNT" --out docs/sweeps/rgg10 "$@"
$PY -m trainer sweep --axis rounds --size 50 --count "$COUNT" --out docs/sweeps/rgg50 \
  --rounds-grid 16 32 64 128 256 512 1024 2048 4096 "$@"
$PY -m trainer sweep --axis size --count "$COUNT" --out docs/sweeps/sizes "$@"
$PY -m trainer sweep --axis size --count "$COUNT" --out docs/sweeps/sizes-r1000 \
  --classical-rounds 1000 "$@"
for axis in drop kill stall; do
  $PY -m trainer sweep --axis "$axis" --size 10 --count "$COUNT" --out docs/sweeps/rgg10 "$@"
done
$PY -m trainer sweep --axis drop --size 50 --count "$COUNT" --out docs/sweeps/rgg50 \
  --classical-rounds 1000 "$@"
# tracking a moving team (random waypoint, 10 robots, range 0.45, 64 rounds of 500 ms):
# error against the robots' speed, the batch form of a moving run
$PY -m trainer sweep --axis speed --count "$COUNT" --out docs/sweeps/speed "$@"
# bytes per robot beside the errors (the rounds axis, the fault axes), and who wins where per
# graph on the formations at 10, 50 and 100 robots (bytes_rounds and who_wins keep what they
# have measured; bytes_faults measures again, the rgg50 drops about 20 min)
$PY benchmarks/bytes_rounds.py docs/sweeps/rgg10 docs/sweeps/rgg50
$PY benchmarks/bytes_faults.py docs/sweeps/rgg10
$PY benchmarks/bytes_faults.py docs/sweeps/rgg50 --axes drop
$PY benchmarks/who_wins.py --count 20
