#!/bin/bash
# Start (or resume) the results campaign in the background, or stop it.
#   research/campaign.sh start [python -m research.campaign run options, e.g. --only 00_calibration --finish-by 12:25]
#   research/campaign.sh stop
#   research/campaign.sh status
# CAMPAIGN_ROOT (default /work/campaign, outside the work tree) holds the sweeps, campaign.log and
# campaign.pid; CAMPAIGN_JOB (default campaign) names the log and pid file, so that a second job
# works on the other core; two jobs of the same specs share their runs (each run is trained by the
# job that takes it first, and the other passes over it):
#   CAMPAIGN_JOB=campaign2 research/campaign.sh start --workers 1
# NICE (default 19) is the niceness of the job and of its scheduler autogroup, so
# that it only soaks up the time the foreground leaves (DEVELOPMENT.md, "Sharing the two cores").
# PYTHON (default python) is the interpreter. `python -m research.campaign run` skips finished runs and resumes unfinished ones from their checkpoints;
# --collect copies each finished run's result files into research/results/campaign/ at once (uncommitted changes outlive a lost machine).
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
JOB=${CAMPAIGN_JOB:-campaign}   # a prefix assignment on `source` would not outlive it
source "$REPO/scripts/background.sh"   # ROOT, PIDFILE, LOG and the bg_ functions
case "${1:-}" in
  start)
    shift
    if bg_running; then echo "the campaign ($JOB) is already running (pid $(cat "$PIDFILE"), log $LOG)"; exit 0; fi
    mkdir -p "$ROOT"
    export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1   # the log shows each line as it comes
    cd "$REPO"
    bg_start "$LOG" "${PYTHON:-python}" -m research.campaign run --root "$ROOT" --collect "$@"
    echo "started the campaign ($JOB, pid $(cat "$PIDFILE")): sweeps in $ROOT, log $LOG" ;;
  stop) bg_stop "the campaign" ;;
  status)
    bg_status "$LOG"
    # the runs a worker is training, at their last logged step
    (cd "$REPO" && OMP_NUM_THREADS=1 "${PYTHON:-python}" -m research.campaign run --dry-run --root "$ROOT" | grep "^  running") || true ;;
  *) echo "usage: research/campaign.sh start [--only SPEC[:GLOB] ...] [--finish-by HH:MM] | stop | status" >&2; exit 2 ;;
esac
