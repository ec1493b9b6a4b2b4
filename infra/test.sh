#!/usr/bin/env bash
# Run the test suite (after infra/setup.sh). pytest's exit code 5 (no tests collected) counts as success.
# `--fast`: the developer loop, everything but the tests marked `slow` (catalog builds, large unfolds).
set -uo pipefail
cd "$(dirname "$0")/.."
export PYOPENGL_PLATFORM=egl PREFECT_SERVER_ANALYTICS_ENABLED=false DO_NOT_TRACK=1 \
       PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS=120
# One worker per core (pytest-xdist; the shipped-catalog builds dominate); `-n 0` after this runs serially.
workers=()
if .venv/bin/python -c "import xdist" >/dev/null 2>&1; then workers=(-n auto --dist loadgroup); fi
args=()
for a in "$@"; do
  if [[ $a == --fast ]]; then args+=(-m "not slow"); else args+=("$a"); fi
done
.venv/bin/python -m pytest "${workers[@]}" --durations=25 "${args[@]}"
rc=$?
if [[ $rc -eq 5 ]]; then echo "no tests collected"; rc=0; fi
exit $rc
