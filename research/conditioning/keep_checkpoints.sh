#!/bin/bash
# Keep every checkpoint of the running CORL runs for research/conditioning/probe.py: CORL's runs
# keep only their newest (DIR/checkpoint/, replaced every 1000 steps), so this copies each new one
# into CONDITIONING_ROOT/kept/<dataset>/seed=N/step_XXXXXX/ (default root /work/conditioning),
# checking every 30 seconds until it is killed. Start it beside the queue:
#   setsid nohup research/conditioning/keep_checkpoints.sh > /work/conditioning/keep.log 2>&1 < /dev/null &
ROOT=${CONDITIONING_ROOT:-/work/conditioning}
while true; do
  for ck in "$ROOT"/corl/*/seed=*/checkpoint; do
    [ -f "$ck/state.json" ] || continue
    step=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1]))['step'])" "$ck/state.json" 2>/dev/null) || continue
    run=$(dirname "$ck")
    dest="$ROOT/kept/$(basename "$(dirname "$run")")/$(basename "$run")/step_$(printf %06d "$step")"
    if [ ! -d "$dest" ]; then
      mkdir -p "$dest.tmp" && cp "$ck"/* "$dest.tmp"/ && mv "$dest.tmp" "$dest"
    fi
  done
  sleep "${EVERY:-30}"
done
