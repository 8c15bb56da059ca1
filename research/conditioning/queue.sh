#!/bin/bash
# CORL's DT runs of the return-conditioning comparison (issue 52; research/conditioning/README.md),
# one after another in the background, as research/campaign.sh runs the campaign (scripts/background.sh:
# its own session, scheduler autogroup and process at niceness NICE, default 19; a pid file and a log).
#   research/conditioning/queue.sh start     start the queue (nothing if it is running)
#   research/conditioning/queue.sh stop      stop it (an unfinished run resumes from its checkpoint next time)
#   research/conditioning/queue.sh status    running or not, the log's tail, and each run's state
#   research/conditioning/queue.sh run       the queue itself, in this terminal
# Runs, in order: hopper-medium-v5 seeds 0-4, walker2d-medium-v5 seeds 0-2 (CORL_QUEUE_RUNS, as
# DATASET:SEED words, replaces the list). Each writes to $CONDITIONING_ROOT/corl/DATASET/seed=N
# (CONDITIONING_ROOT default /work/conditioning, outside the work tree, which also holds the datasets'
# HDF5 exports under data/ and the queue's log and pid file, corl-queue.log and corl-queue.pid;
# CORL_QUEUE_JOB renames those); a finished run's small files (eval/*.json, metrics.jsonl, run.json,
# done.json) are copied at once into research/results/conditioning/corl/DATASET/seed=N/ of this checkout, to
# be committed (CORL_QUEUE_RESULTS replaces research/results/conditioning/corl). A run whose done.json is there
# already is skipped. An unfinished run (the queue stopped, the machine gone) is resumed, not cleared, when
# the queue starts again: corl_dt.py checkpoints every 1000 steps into the run folder (checkpoint/, removed
# when the run is done) and goes on from the newest checkpoint, computing what an uninterrupted run would;
# at most the steps since it are done again. A run that stopped before its first checkpoint starts from
# scratch; one whose checkpoint is of other settings (CORL_QUEUE_ARGS changed) fails, with the differences
# in the log (corl_dt.py --fresh, or removing the run folder, starts it again). CORL_QUEUE_ARGS: more
# arguments for every corl_dt.py run (for a smoke test of the
# queue: "--steps 30 --eval-every 15 --episodes 1", with other CONDITIONING_ROOT and CORL_QUEUE_RESULTS).
# PYTHON (default python) is the interpreter; CORL_DIR the CORL checkout (default /work/ref/CORL).
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
CONDITIONING_ROOT=${CONDITIONING_ROOT:-/work/conditioning}
export CONDITIONING_ROOT
CAMPAIGN_ROOT=$CONDITIONING_ROOT   # background.sh keeps the pid file and log in it
JOB=${CORL_QUEUE_JOB:-corl-queue}
source "$REPO/scripts/background.sh"   # ROOT, PIDFILE, LOG and the bg_ functions
RUNS=${CORL_QUEUE_RUNS:-"hopper-medium-v5:0 hopper-medium-v5:1 hopper-medium-v5:2 hopper-medium-v5:3 hopper-medium-v5:4 walker2d-medium-v5:0 walker2d-medium-v5:1 walker2d-medium-v5:2"}
RESULTS=${CORL_QUEUE_RESULTS:-$REPO/research/results/conditioning/corl}
PY=${PYTHON:-python}

stamp() { date -u +%FT%TZ; }

collect() {  # RUN_DIR DEST: the run's small files, done.json last (its presence marks a complete copy)
  local run=$1 dest=$2
  mkdir -p "$dest/eval"
  cp "$run"/eval/step_*.json "$dest/eval/"
  cp "$run/metrics.jsonl" "$run/run.json" "$dest/"
  cp "$run/done.json" "$dest/done.json"
}

check_setup() {
  local corl=${CORL_DIR:-/work/ref/CORL}
  if [ ! -f "$corl/algorithms/offline/dt.py" ]; then
    echo "no CORL checkout at $corl (research/conditioning/README.md, 'Setting up CORL')" >&2; return 1
  fi
  if ! "$PY" -c "import pyrallis" 2>/dev/null; then
    echo "pyrallis is not installed (pip install pyrallis==0.3.1): CORL's dt.py imports it" >&2; return 1
  fi
}

run_queue() {
  check_setup
  local failed=0 entry dataset seed out dest
  for entry in $RUNS; do
    dataset=${entry%%:*}; seed=${entry##*:}
    out=$CONDITIONING_ROOT/corl/$dataset/seed=$seed
    dest=$RESULTS/$dataset/seed=$seed
    if [ -f "$dest/done.json" ]; then echo "$(stamp) $dataset seed $seed: in results already, skipped"; continue; fi
    echo "$(stamp) $dataset seed $seed: training into $out"
    if "$PY" "$REPO/research/conditioning/corl_dt.py" --dataset "$dataset" --seed "$seed" --out "$out" ${CORL_QUEUE_ARGS:-}; then
      collect "$out" "$dest"
      echo "$(stamp) $dataset seed $seed: done, copied into $dest"
    else
      echo "$(stamp) $dataset seed $seed: FAILED (exit $?); going on with the next run" >&2
      failed=$((failed + 1))
    fi
  done
  echo "$(stamp) queue finished ($failed failed)"
  [ "$failed" -eq 0 ]
}

case "${1:-}" in
  start)
    if bg_running; then echo "the CORL queue ($JOB) is already running (pid $(cat "$PIDFILE"), log $LOG)"; exit 0; fi
    check_setup
    mkdir -p "$ROOT"
    export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1   # one torch thread (the main table's); the log shows each line as it comes
    cd "$REPO"
    bg_start "$LOG" bash "$REPO/research/conditioning/queue.sh" run
    echo "started the CORL queue ($JOB, pid $(cat "$PIDFILE")): runs in $CONDITIONING_ROOT/corl, log $LOG" ;;
  stop) bg_stop "the CORL queue" ;;
  status)
    bg_status "$LOG"
    for entry in $RUNS; do
      dataset=${entry%%:*}; seed=${entry##*:}
      out=$CONDITIONING_ROOT/corl/$dataset/seed=$seed
      if [ -f "$RESULTS/$dataset/seed=$seed/done.json" ]; then state="in results"
      elif [ -f "$out/done.json" ]; then state="done, not copied yet"
      elif [ -f "$out/metrics.jsonl" ]; then
        state="started: $(grep '"kind": "train"' "$out/metrics.jsonl" | tail -n 1 | cut -c1-60)"
        if [ -f "$out/checkpoint/state.json" ]; then   # top-level keys: two spaces in (atomic_write_json's indent)
          state="$state; checkpoint of step $(grep -m 1 '^  "step": ' "$out/checkpoint/state.json" | tr -dc 0-9)"
        else state="$state; no checkpoint yet"; fi
      else state="waiting"; fi
      echo "  $dataset seed $seed: $state"
    done ;;
  run)
    export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} PYTHONUNBUFFERED=1
    cd "$REPO"
    run_queue ;;
  *) echo "usage: research/conditioning/queue.sh start | stop | status | run" >&2; exit 2 ;;
esac
