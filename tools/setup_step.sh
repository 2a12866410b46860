#!/usr/bin/env bash
# Run one named setup step, logging to .venv/setup-logs/NAME.log; on failure say which step failed, why, and where the log is.
set -uo pipefail
name=$1; shift
logdir=${SETUP_LOG_DIR:-.venv/setup-logs}
mkdir -p "$logdir"
log="$logdir/$name.log"
echo "==> setup: $name"
if "$@" >"$log" 2>&1; then
  exit 0
else
  rc=$?
  echo "setup step '$name' failed (exit $rc): $*" >&2
  echo "---- last lines of $log ----" >&2
  tail -n 25 "$log" >&2
  exit $rc
fi
