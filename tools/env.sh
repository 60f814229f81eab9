#!/usr/bin/env bash
# Creates .venv and installs the project with its test extras when pyproject.toml changed
# since the last install. Sourced by run.sh and test.sh so both commands work on a fresh clone.
set -euo pipefail
AUGV_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${AUGV_VENV:-$AUGV_ROOT/.venv}"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
  if ! "$PY" -m venv "$VENV"; then
    echo "error: '$PY -m venv' failed; on Debian install it with: apt-get install python3-venv" >&2
    exit 1
  fi
fi
stamp="$VENV/.augv-installed"
want="$(cat "$AUGV_ROOT/pyproject.toml" | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  "$VENV/bin/python" -m pip install --quiet -e "$AUGV_ROOT[test]"
  echo "$want" > "$stamp"
fi
export PATH="$VENV/bin:$PATH"
# Numba's on-disk cache of compiled kernels, kept inside the checkout.
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$AUGV_ROOT/.numba_cache}"
