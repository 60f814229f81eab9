#!/usr/bin/env bash
# Quick start, tests: installs into .venv if needed, then runs every check CI runs:
# ruff, the import-linter layers contract and the whole pytest suite (with the Debian tools
# some tests run installed first where apt-get can).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/tools/env.sh"
cd "$AUGV_ROOT"
# Debian's gpsd clients, socat, tmux for the tests that run them (never fails the run)
source tools/apt-deps.sh
echo "== ruff"
ruff check .
echo "== import-linter (layers)"
lint-imports --no-cache
echo "== pytest"
set +e
python -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "error: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
