"""Run a program under the system call filter of a systemd unit, as systemd would install it:
``/usr/bin/python3 tests/unit_filter.py UNIT -- PROGRAM ARGS...``.

The machines the tests run on do not run systemd as their init, so ``systemd-run`` cannot start
the process under systemd/augv.service. What can be had is the seccomp filter the unit asks
for: this reads the unit's ``SystemCallFilter=``, ``SystemCallErrorNumber=`` and
``RestrictAddressFamilies=`` lines, expands the groups with systemd's own lists
(``systemd-analyze syscall-filter``, so the groups are this systemd's), applies them in systemd's
order (the first line an allow list with ``@default`` added, a ``~`` line removing, a later plain
line adding again), loads the filter with libseccomp (Debian's python3-seccomp, for the system
/usr/bin/python3: this file uses nothing else) and executes the program under it. A system call
outside the set fails with the unit's errno; a socket of a family not allowed fails with
EAFNOSUPPORT, as under systemd. The rest of the unit (the file system, devices, IP address
filters) is not reproduced.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import subprocess
import sys


def groups() -> dict[str, list[str]]:
    """systemd's system call groups: name -> members (system calls and other groups)."""
    text = subprocess.run(["systemd-analyze", "syscall-filter", "--no-pager"],
                          capture_output=True, text=True, check=True).stdout
    out: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in text.splitlines():
        if line.startswith("@"):
            current = out.setdefault(line.strip(), [])
        elif line.startswith("    ") and current is not None:
            name = line.strip()
            if name and not name.startswith("#"):
                current.append(name)
        else:
            current = None
    return out


def expand(names: list[str], table: dict[str, list[str]]) -> set[str]:
    calls: set[str] = set()
    for name in names:
        if name.startswith("@"):
            calls |= expand(table[name], table)
        else:
            calls.add(name)
    return calls


def unit_settings(path: str) -> dict[str, list[str]]:
    values: dict[str, list[str]] = {}
    section = None
    with open(path) as f:
        for raw in f:
            line = raw.strip()
            if line.startswith("["):
                section = line
            elif line and not line.startswith("#") and section == "[Service]":
                key, _, value = line.partition("=")
                values.setdefault(key, []).append(value)
    return values


def allowed_calls(settings: dict[str, list[str]], table: dict[str, list[str]]) -> set[str]:
    lines = settings.get("SystemCallFilter", [])
    if not lines or lines[0].startswith("~"):
        raise SystemExit("unit_filter: only a unit whose first SystemCallFilter= line is an "
                         "allow list is handled")
    allowed = expand(["@default"], table)  # systemd adds it to every allow list
    for line in lines:
        if line.startswith("~"):
            allowed -= expand(line[1:].split(), table)
        else:
            allowed |= expand(line.split(), table)
    return allowed


def install(unit: str) -> None:
    import seccomp  # python3-seccomp

    settings = unit_settings(unit)
    calls = allowed_calls(settings, groups())
    code = getattr(errno, settings.get("SystemCallErrorNumber", ["EPERM"])[-1])
    families = [getattr(socket, name)
                for name in settings.get("RestrictAddressFamilies", [""])[-1].split()]
    calls_filter = seccomp.SyscallFilter(defaction=seccomp.ERRNO(code))
    for call in sorted(calls):
        # a name that is no system call of this architecture is skipped, as systemd does
        with contextlib.suppress(RuntimeError, ValueError):
            calls_filter.add_rule(seccomp.ALLOW, call)
    if families:
        # a second filter, as systemd installs one: socket() of a family not listed fails with
        # EAFNOSUPPORT (the kernel takes the strictest answer of all filters)
        families_filter = seccomp.SyscallFilter(defaction=seccomp.ALLOW)
        top = max(families)
        families_filter.add_rule(seccomp.ERRNO(errno.EAFNOSUPPORT), "socket",
                                 seccomp.Arg(0, seccomp.GT, top))
        for family in range(top):
            if family not in families:
                families_filter.add_rule(seccomp.ERRNO(errno.EAFNOSUPPORT), "socket",
                                         seccomp.Arg(0, seccomp.EQ, family))
        families_filter.load()  # first: the other filter forbids loading filters
    calls_filter.load()  # sets no_new_privs first, as NoNewPrivileges=yes does


def main(argv: list[str]) -> None:
    if len(argv) < 3 or argv[1] != "--":
        raise SystemExit("usage: unit_filter.py UNIT -- PROGRAM ARGS...")
    install(argv[0])
    os.execv(argv[2], argv[2:])


if __name__ == "__main__":
    main(sys.argv[1:])
