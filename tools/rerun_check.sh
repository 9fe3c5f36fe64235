#!/usr/bin/env bash
# Manual check that recordings open in rerun: `rerun mcap check --full` must report every channel "ok".
# rerun-sdk is ~800 MB installed, so it is not a test dependency; this script installs it into its own venv.
#   tools/rerun_check.sh recordings/out/*.mcap
set -euo pipefail
venv="${RERUN_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/headrig-rerun-venv}"
if [ ! -x "$venv/bin/rerun" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet rerun-sdk
  "$venv/bin/rerun" analytics disable >/dev/null 2>&1 || true
fi
status=0
for f in "$@"; do
  out=$("$venv/bin/rerun" mcap check --full "$f" 2>&1)
  echo "$out"
  if echo "$out" | grep -E '^(warn|error|fail)' >/dev/null; then status=1; fi
done
exit $status
