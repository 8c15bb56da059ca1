#!/bin/bash
# Make every MuJoCo v5 dataset level seqrl can make and the local Minari store lacks, one after
# another, in the background at niceness 19 in its own scheduler autogroup (DEVELOPMENT.md,
# "Sharing the two cores"); each level takes a few minutes of a core. Log: $LOG.
#   scripts/make_datasets.sh            (LOG=/work/campaign/datasets.log by default)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
LOG=${LOG:-/work/campaign/datasets.log}
mkdir -p "$(dirname "$LOG")"
cd "$REPO"
setsid nohup bash -c 'echo 19 > /proc/self/autogroup 2>/dev/null
  export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
  for family in hopper halfcheetah walker2d ant; do
    for level in random medium medium-replay medium-expert expert; do
      name=$family-$level-v5
      echo "$(date -u +%H:%M) make $name"; nice -n 19 seqrl data make "$name" --if-missing --no-progress || echo "FAILED $name"
    done
  done
  echo "$(date -u +%H:%M) every level made"' >> "$LOG" 2>&1 < /dev/null &
echo "making the missing dataset levels in the background (pid $!), log $LOG"
