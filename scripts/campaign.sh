#!/bin/bash
# Start (or resume) the results campaign in the background, or stop it.
#   scripts/campaign.sh start [seqrl campaign run options, e.g. --only 00_calibration]
#   scripts/campaign.sh stop
#   scripts/campaign.sh status
# CAMPAIGN_ROOT (default /work/campaign, outside the work tree) holds the sweeps, campaign.log and
# campaign.pid. NICE (default 19) is the niceness of the job and of its scheduler autogroup, so
# that it only soaks up the time the foreground leaves (DEVELOPMENT.md, "Sharing the two cores").
# PYTHON (default python) is the interpreter. `seqrl campaign run` skips finished runs and resumes unfinished ones from their checkpoints;
# --collect copies each finished run's result files into results/campaign/ at once (uncommitted changes outlive a lost machine).
set -euo pipefail
ROOT=${CAMPAIGN_ROOT:-/work/campaign}
REPO=$(cd "$(dirname "$0")/.." && pwd)
PIDFILE="$ROOT/campaign.pid"
running() { [ -f "$PIDFILE" ] && kill -0 "$(cat "$PIDFILE")" 2>/dev/null; }
case "${1:-}" in
  start)
    shift
    if running; then echo "the campaign is already running (pid $(cat "$PIDFILE"), log $ROOT/campaign.log)"; exit 0; fi
    mkdir -p "$ROOT"
    export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1   # the log shows each line as it comes
    cd "$REPO"
    # setsid: a new session, hence a new autogroup, whose niceness is set too (as scripts/sac_launch.sh)
    setsid nohup bash -c 'echo "${NICE:-19}" > /proc/self/autogroup 2>/dev/null; exec "$@"' _ \
      nice -n "${NICE:-19}" "${PYTHON:-python}" -m seqrl.cli campaign run --root "$ROOT" --collect "$@" \
      >> "$ROOT/campaign.log" 2>&1 < /dev/null &
    echo $! > "$PIDFILE"
    echo "started the campaign (pid $!): sweeps in $ROOT, log $ROOT/campaign.log" ;;
  stop)
    # the job leads its own process group (setsid): stop it and its runs, which resume on the next start
    if running; then kill -TERM -- "-$(cat "$PIDFILE")"; echo "stopped the campaign (pid $(cat "$PIDFILE"))"; else echo "the campaign is not running"; fi ;;
  status)
    if running; then echo "running (pid $(cat "$PIDFILE"))"; else echo "not running"; fi
    tail -n 5 "$ROOT/campaign.log" 2>/dev/null || true
    # the runs a worker is training, at their last logged step
    (cd "$REPO" && OMP_NUM_THREADS=1 "${PYTHON:-python}" -m seqrl.cli campaign run --dry-run --root "$ROOT" | grep "^  running") || true ;;
  *) echo "usage: scripts/campaign.sh start [--only SPEC ...] | stop | status" >&2; exit 2 ;;
esac
