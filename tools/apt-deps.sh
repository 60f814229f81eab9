#!/usr/bin/env bash
# The Debian packages some tests run as a user would: gpsd's own clients (gpspipe and cgps from
# gpsd-clients, the gps module of python3-gps) and socat against the status socket, tmux for
# the terminal programs, libseccomp's Python module (python3-seccomp) to run the process under
# the unit's system call filter. Installed when one is missing and apt-get can be used (as root);
# otherwise a note, never a failure: the tests that need a missing tool skip and name it.
# Sourced by test.sh; a person may run it alone (bash tools/apt-deps.sh).
_augv_apt_deps() {
  local want=() pkg
  command -v gpspipe >/dev/null 2>&1 || want+=(gpsd-clients)
  command -v socat >/dev/null 2>&1 || want+=(socat)
  command -v tmux >/dev/null 2>&1 || want+=(tmux)
  if [ -x /usr/bin/python3 ]; then
    /usr/bin/python3 -c "import gps" >/dev/null 2>&1 || want+=(python3-gps)
    /usr/bin/python3 -c "import seccomp" >/dev/null 2>&1 || want+=(python3-seccomp)
  fi
  [ "${#want[@]}" -eq 0 ] && return 0
  if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "note: not installed: ${want[*]} (apt-get install ${want[*]} as root); the tests" \
         "that use them skip" >&2
    return 0
  fi
  local logfile
  logfile="$(mktemp)"
  echo "== apt-get install ${want[*]} (for the tests that use them)"
  # the package lists of a fresh machine may be missing or old: update once if install fails
  if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
         "${want[@]}" >"$logfile" 2>&1; then
    if ! { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q \
             --no-install-recommends "${want[@]}"; } >>"$logfile" 2>&1; then
      echo "note: apt-get could not install ${want[*]} (log: $logfile); the tests that use" \
           "them skip" >&2
      return 0
    fi
  fi
  rm -f "$logfile"
  for pkg in "${want[@]}"; do echo "   installed $pkg"; done
}
_augv_apt_deps
