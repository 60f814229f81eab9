"""The service unit: what the vehicle needs of it, and systemd's own linter on it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
UNIT = ROOT / "systemd" / "augv.service"


def _service() -> dict[str, list[str]]:
    values: dict[str, list[str]] = {}
    section = None
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if line.startswith("["):
            section = line
        elif line and not line.startswith("#") and section == "[Service]":
            key, _, value = line.partition("=")
            values.setdefault(key, []).append(value)
    return values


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


def test_systemd_analyze_verify_says_nothing(tmp_path: Path) -> None:
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze is not installed (Debian package systemd)")
    # verify checks that ExecStart's program exists: point it at this environment's augv
    augv = Path(sys.executable).parent / "augv"
    unit = tmp_path / "augv.service"
    unit.write_text(UNIT.read_text().replace("/opt/augv/venv/bin/augv", str(augv)))
    proc = subprocess.run(
        [analyze, "verify", str(unit)], capture_output=True, text=True, timeout=60, check=False
    )
    # verify exits 0 on unknown keys and bad values: any output at all is a failure
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == "", proc.stderr
