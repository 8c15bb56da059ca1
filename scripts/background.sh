# Sourced by research/campaign.sh and research/odt_chain.sh: one background job per PIDFILE, in
# its own session (setsid), hence its own scheduler autogroup, whose niceness is set to NICE
# (default 19) as well as the job's own (DEVELOPMENT.md, "Sharing the two cores").
# JOB names the job: its pid file and log are ROOT/JOB.pid and ROOT/JOB.log, ROOT being
# CAMPAIGN_ROOT (default /work/campaign, outside the work tree).

ROOT=${CAMPAIGN_ROOT:-/work/campaign}
PIDFILE="$ROOT/$JOB.pid"
LOG="$ROOT/$JOB.log"

bg_running() { [ -f "$PIDFILE" ] && kill -0 "$(cat "$PIDFILE")" 2>/dev/null; }

bg_start() {  # LOG COMMAND...: run COMMAND in the background, appending its output to LOG
  local log=$1; shift
  setsid nohup bash -c 'echo "${NICE:-19}" > /proc/self/autogroup 2>/dev/null; exec nice -n "${NICE:-19}" "$@"' _ "$@" \
    >> "$log" 2>&1 < /dev/null &
  echo $! > "$PIDFILE"
}

bg_stop() {  # NAME: stop the job's whole process group (its runs resume from their checkpoints on the next start)
  if ! bg_running; then echo "$1 is not running"; return 0; fi
  local pid; pid=$(cat "$PIDFILE")
  kill -TERM -- "-$pid"
  # wait for it to end, so that a `start` right after does not find it still running
  for _ in $(seq 300); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$pid" 2>/dev/null; then echo "$1 (pid $pid) is still running 30 s after SIGTERM" >&2; return 1; fi
  echo "stopped $1 (pid $pid)"
}

bg_status() {  # LOG
  if bg_running; then echo "running (pid $(cat "$PIDFILE"))"; else echo "not running"; fi
  tail -n 5 "$1" 2>/dev/null || true
}
