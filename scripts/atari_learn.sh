#!/bin/bash
# Start (or resume) the logged PPO learning run of one Atari game in the background, or stop it.
#   scripts/atari_learn.sh GAME [start]     GAME: breakout, pong, qbert or seaquest
#   scripts/atari_learn.sh GAME stop
#   scripts/atari_learn.sh GAME status      running or not, and the log's last lines (a status line per checkpoint)
#   scripts/atari_learn.sh GAME stage       stop the run and write its checkpoint as a stage file into
#                                           training/atari/GAME_seed0/stages/, to be committed at the end of a day
# The run lives in ATARI_ROOT/GAME_seed0 (ATARI_ROOT default /work/atari, outside the work tree: its
# transition log grows to about 1 GB), its output goes to ATARI_ROOT/GAME_seed0.log and its pid to
# ATARI_ROOT/GAME_seed0.pid; a run folder with a checkpoint is resumed from it (`stop` kills the job:
# the run loses the steps since its last checkpoint, a few minutes, and no logged transition).
# Its small records (curve.json, curve.png) are also rewritten in training/atari/GAME_seed0/ of
# this checkout as it goes, to be committed. A run folder without a checkpoint (a machine that lost
# it) continues from the latest committed stage there (seqrl.behaviour.atari_stages), if there is one.
# ATARI_RECORDS (default training/atari of this checkout) replaces where the records and stages go. STEPS (default 10000000, rl-zoo3's budget) is the
# run's length (a resumed run must keep the one it started with); NICE (default 19) the niceness
# of the job and of its scheduler autogroup (scripts/background.sh; DEVELOPMENT.md, "Sharing the
# two cores"); PYTHON (default python) the interpreter.
set -euo pipefail
GAME=${1:?usage: scripts/atari_learn.sh GAME [start|stop|status|stage]}
REPO=$(cd "$(dirname "$0")/.." && pwd)
ATARI_ROOT=${ATARI_ROOT:-/work/atari}
CAMPAIGN_ROOT=$ATARI_ROOT   # background.sh keeps the pid file and log in it
JOB=${GAME}_seed0
RECORD=${ATARI_RECORDS:-$REPO/training/atari}/$JOB
source "$REPO/scripts/background.sh"   # ROOT, PIDFILE, LOG and the bg_ functions
case "${2:-start}" in
  start)
    if bg_running; then echo "the $GAME run is already running (pid $(cat "$PIDFILE"), log $LOG)"; exit 0; fi
    mkdir -p "$ROOT"
    export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1   # one core's share; the log shows each line as it comes
    cd "$REPO"
    CONTINUE=()
    STAGE=$(ls "$RECORD"/stages/stage_*.safetensors 2>/dev/null | tail -n 1 || true)
    if [ ! -f "$ROOT/$JOB/checkpoint/latest.json" ] && [ -n "$STAGE" ]; then
      CONTINUE=(--continue-from "$STAGE"); echo "the run continues $STAGE"
    fi
    bg_start "$LOG" "${PYTHON:-python}" -m seqrl.cli atari learn "$GAME" --run-dir "$ROOT/$JOB" --seed 0 \
      --steps "${STEPS:-10000000}" --record-dir "$RECORD" "${CONTINUE[@]}" --threads 1 --no-progress
    echo "started the $GAME run (pid $(cat "$PIDFILE")): $ROOT/$JOB, log $LOG" ;;
  stop) bg_stop "the $GAME run" ;;
  stage)
    bg_stop "the $GAME run"
    cd "$REPO" && "${PYTHON:-python}" -m seqrl.cli atari stage "$ROOT/$JOB" --out "$RECORD/stages" ;;
  status) bg_status "$LOG" ;;
  *) echo "usage: scripts/atari_learn.sh GAME [start|stop|status|stage]" >&2; exit 2 ;;
esac
