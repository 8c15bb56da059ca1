#!/usr/bin/env bash
# Run a command now, in its own scheduler autogroup at niceness 19, so that it shares the cores
# with the campaign's background jobs (a share each) instead of taking them from them; a short
# foreground job at normal priority stops the campaign almost entirely (DEVELOPMENT.md,
# "Sharing the two cores"). The exit status is the command's. The command runs in a session of
# its own, so Ctrl-C in this terminal does not reach it: stop it with kill.
#   scripts/share.sh python -m pytest -q tests/test_cli.py
exec setsid --wait bash -c 'echo 19 > /proc/self/autogroup 2>/dev/null; exec nice -n 19 "$@"' _ "$@"
