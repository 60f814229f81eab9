"""The service unit: what the vehicle needs of it, and systemd's own linter on it."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.unit_filter import unit_settings

ROOT = Path(__file__).resolve().parent.parent
UNIT = ROOT / "systemd" / "augv.service"


def _service() -> dict[str, list[str]]:
    return unit_settings(str(UNIT))


def test_the_unit_has_what_the_process_relies_on() -> None:
    s = _service()
    assert s["Type"] == ["notify"] and s["NotifyAccess"] == ["main"]
    assert s["Restart"] == ["on-failure"] and s["WatchdogSec"][0].endswith("s")
    assert s["User"] == ["augv"] and "dialout" in s["SupplementaryGroups"][0]
    assert s["RuntimeDirectory"] == ["augv"] and s["CacheDirectory"] == ["augv"]
    assert "NUMBA_CACHE_DIR=%C/augv/numba" in s["Environment"]
    assert s["LimitRTPRIO"] and s["LimitMEMLOCK"] == ["infinity"]
    # Numba runs the code it writes: W+X memory is needed, and the unit says so
    assert s["MemoryDenyWriteExecute"] == ["no"]
    text = UNIT.read_text()
    assert "writable and executable" in text
    assert s["ExecStart"][0].split()[1:3] == ["run", "--config"]


def test_the_hardening_keeps_what_the_process_needs() -> None:
    s = _service()
    # realtime and memory locking by the limits, so no capability at all
    assert s["CapabilityBoundingSet"] == [""] and "RestrictRealtime" not in s
    assert s["SystemCallFilter"] == ["@system-service", "~@privileged @resources",
                                     "sched_setscheduler"]
    assert s["SystemCallArchitectures"] == ["native"] and s["SystemCallErrorNumber"] == ["EPERM"]
    assert s["RestrictAddressFamilies"] == ["AF_UNIX AF_INET AF_CAN"]
    assert s["IPAddressDeny"] == ["any"] and s["IPAddressAllow"][0].startswith("localhost ")
    assert s["RemoveIPC"] == ["yes"] and s["ProtectProc"] == ["invisible"]
    assert s["SyslogLevelPrefix"] == ["yes"]  # the <N> priorities of the log lines


def _analyze() -> str:
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze is not installed (Debian package systemd)")
    return analyze


def _unit_here(tmp_path: Path) -> Path:
    # verify checks that ExecStart's program exists: point it at this environment's augv
    augv = Path(sys.executable).parent / "augv"
    unit = tmp_path / "augv.service"
    unit.write_text(UNIT.read_text().replace("/opt/augv/venv/bin/augv", str(augv)))
    return unit


# what systemd-analyze security rates the unit at most (0 is the best, 10 the worst)
EXPOSURE_MAX = 2.0


def test_systemd_analyze_security_rates_the_exposure_at_most_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [_analyze(), "security", "--offline=true", "--no-pager", str(_unit_here(tmp_path))],
        capture_output=True, text=True, timeout=60, check=False)
    m = re.search(r"Overall exposure level for augv\.service: (\d+\.\d)", proc.stdout)
    assert m, proc.stdout[-2000:] + proc.stderr
    assert float(m.group(1)) <= EXPOSURE_MAX, proc.stdout


def test_systemd_analyze_verify_says_nothing(tmp_path: Path) -> None:
    proc = subprocess.run(
        [_analyze(), "verify", str(_unit_here(tmp_path))], capture_output=True, text=True,
        timeout=60, check=False
    )
    # verify exits 0 on unknown keys and bad values: any output at all is a failure
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == "", proc.stderr


# What the process needs (sockets of its families, SCHED_FIFO, mlockall) and what it must not
# get, asked by a probe under the unit's own system call filter (tests/unit_filter.py).
_PROBE = r"""
import ctypes, errno, json, os, socket
out = {}
def attempt(name, fn):
    try:
        fn()
        out[name] = "ok"
    except OSError as e:
        out[name] = errno.errorcode.get(e.errno, str(e.errno))
for fam in ("AF_UNIX", "AF_INET", "AF_INET6", "AF_PACKET", "AF_NETLINK"):
    attempt(fam, lambda: socket.socket(getattr(socket, fam), socket.SOCK_DGRAM).close())
attempt("sched_setscheduler", lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1)))
libc = ctypes.CDLL(None, use_errno=True)
def lock():
    if libc.mlockall(1 | 2 | 4) != 0:
        raise OSError(ctypes.get_errno(), "mlockall")
attempt("mlockall", lock)
attempt("setgroups", lambda: os.setgroups(os.getgroups()))
attempt("setpriority", lambda: os.setpriority(os.PRIO_PROCESS, 0, 0))
attempt("sched_setaffinity", lambda: os.sched_setaffinity(0, os.sched_getaffinity(0)))
attempt("sethostname", lambda: socket.sethostname(socket.gethostname()))
print(json.dumps(out))
"""


def test_the_units_system_call_filter_allows_what_the_process_needs_and_no_more() -> None:
    python = "/usr/bin/python3"
    probe = subprocess.run([python, "-c", "import seccomp"], capture_output=True, check=False) \
        if Path(python).exists() else None
    if probe is None or probe.returncode != 0:
        pytest.skip(f"libseccomp's Python module is not installed for {python} (Debian package "
                    "python3-seccomp; tools/apt-deps.sh installs it)")
    _analyze()
    proc = subprocess.run(
        [python, str(ROOT / "tests" / "unit_filter.py"), str(UNIT), "--", python, "-c", _PROBE],
        capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    for allowed in ("AF_UNIX", "AF_INET", "sched_setscheduler", "mlockall"):
        assert got[allowed] == "ok", (allowed, got)
    for family in ("AF_INET6", "AF_PACKET", "AF_NETLINK"):  # RestrictAddressFamilies
        assert got[family] == "EAFNOSUPPORT", (family, got)
    for call in ("setgroups", "setpriority", "sched_setaffinity", "sethostname"):
        assert got[call] == "EPERM", (call, got)  # @privileged, @resources: refused
