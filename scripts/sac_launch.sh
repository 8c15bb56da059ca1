#!/bin/bash
# Start (or resume) one behaviour-policy SAC run in the background, pinned to one core.
#   scripts/sac_launch.sh ENV_ID CORE [RUN_ROOT]
# NICE=19 scripts/sac_launch.sh ... runs it at that niceness (it then only soaks up idle time).
# The run lives in RUN_ROOT/<ENV_ID>_seed0 (default /work/sac_runs, outside the work tree so it
# survives a fresh checkout). If that folder is missing but the repo has an old committed pack
# with a learner checkpoint in training/sac/<ENV_ID>_seed0, the pack is copied there first and the
# run resumes from it (refilling the replay buffer). Packs made now hold no checkpoint.
set -euo pipefail
ENV=$1; CORE=$2; ROOT=${3:-/work/sac_runs}
REPO=$(cd "$(dirname "$0")/.." && pwd)
RUN="$ROOT/${ENV}_seed0"
mkdir -p "$ROOT"
if [ ! -d "$RUN" ] && [ -d "$REPO/training/sac/${ENV}_seed0/checkpoint" ]; then
  cp -r "$REPO/training/sac/${ENV}_seed0" "$RUN"
fi
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" OMP_NUM_THREADS=1
cd "$REPO"
# setsid starts a new session, hence a new scheduler autogroup: the niceness that counts against
# other sessions is the autogroup's (/proc/PID/autogroup), so it is set there as well
setsid nohup bash -c 'echo "${NICE:-0}" > /proc/self/autogroup 2>/dev/null; exec "$@"' _ nice -n "${NICE:-0}" taskset -c "$CORE" python -m seqrl.cli sac train "$ENV" --run-dir "$RUN" --no-progress \
  >> "$ROOT/${ENV}_seed0.log" 2>&1 < /dev/null &
echo "started SAC $ENV on core $CORE: $RUN (log $ROOT/${ENV}_seed0.log)"
