#!/bin/bash
# Start (or resume) the ODT finetuning runs of issue 21 in the background, one core, and when they
# are done hand that core to a second campaign process; or stop them, or say where they are.
#   research/odt_chain.sh start    # TASKS (default "halfcheetah"), SEEDS ("0 1 2"), ARMS ("lamb_untimed")
#   research/odt_chain.sh stop
#   research/odt_chain.sh status
# Each (task, seed) goes through research/odt_finetune_ablation.sh, which skips collected arms and
# resumes interrupted ones. THEN (default "--only 04_tokenization"; empty: nothing) is what the
# freed core runs next: `python -m research.campaign run --collect --workers 1 $THEN` (beside a research/campaign.sh
# job of the same specs, the two share their runs).
# CAMPAIGN_ROOT (default /work/campaign) holds odt_chain.log and odt_chain.pid; NICE (default 19)
# is the niceness of the job and of its scheduler autogroup (DEVELOPMENT.md, "Sharing the two cores").
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
JOB=odt_chain
source "$REPO/scripts/background.sh"   # ROOT, PIDFILE, LOG and the bg_ functions
case "${1:-}" in
  start)
    if bg_running; then echo "the ODT chain is already running (pid $(cat "$PIDFILE"), log $LOG)"; exit 0; fi
    mkdir -p "$ROOT"
    cd "$REPO"
    export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1 TASKS=${TASKS:-halfcheetah} SEEDS=${SEEDS:-"0 1 2"} \
      ARMS=${ARMS:-lamb_untimed} THEN=${THEN---only 04_tokenization} CAMPAIGN_ROOT=$ROOT
    bg_start "$LOG" bash -c '
      for task in $TASKS; do for seed in $SEEDS; do
        research/odt_finetune_ablation.sh "$task" "$seed" "$ARMS"
      done; done
      echo "ODT chain done ($TASKS; seeds $SEEDS; $ARMS)"
      if [ -n "$THEN" ]; then
        echo "the freed core goes to: python -m research.campaign run $THEN"
        exec "${PYTHON:-python}" -m research.campaign run --root "$CAMPAIGN_ROOT" --collect --workers 1 $THEN
      fi'
    echo "started the ODT chain (pid $(cat "$PIDFILE")): $TASKS, seeds $SEEDS, $ARMS, then ${THEN:-nothing}; log $LOG" ;;
  stop) bg_stop "the ODT chain" ;;
  status) bg_status "$LOG" ;;
  *) echo "usage: research/odt_chain.sh start | stop | status" >&2; exit 2 ;;
esac
