#!/usr/bin/env bash
# Creates .venv and installs the project with its test extras when pyproject.toml changed
# since the last install; puts .venv/bin on the PATH and keeps Numba's cache in the checkout.
# Sourced by run.sh and test.sh so both commands work on a fresh clone, and by a person's own
# shell (`source tools/env.sh`): so it sets no shell options, and a failure returns non-zero
# instead of ending that shell.
_augv_env() {
  local root venv py stamp want
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || return 1
  venv="${AUGV_VENV:-$root/.venv}"
  py="${PYTHON:-python3}"
  if [ ! -x "$venv/bin/python" ]; then
    if ! "$py" -m venv "$venv"; then
      echo "error: '$py -m venv' failed; on Debian install it with: apt-get install python3-venv" >&2
      return 1
    fi
  fi
  stamp="$venv/.augv-installed"
  want="$(sha256sum < "$root/pyproject.toml" | cut -d' ' -f1)" || return 1
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    "$venv/bin/python" -m pip install --quiet --upgrade pip || return 1
    # setuptools warns on every editable install that a folder named like a package may shadow
    # it; the checkout is laid out for that (config/ is augv_config), so the warning is noise
    PYTHONWARNINGS="ignore:Editable installation:UserWarning" \
      "$venv/bin/python" -m pip install --quiet -e "$root[test]" || return 1
    echo "$want" > "$stamp"
  fi
  AUGV_ROOT="$root"
  export AUGV_ROOT
  export PATH="$venv/bin:$PATH"
  # Numba's on-disk cache of compiled kernels, kept inside the checkout.
  export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$root/.numba_cache}"
}
_augv_env
