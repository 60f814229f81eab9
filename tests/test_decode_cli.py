"""``augv decode``: JSON lines on real recordings, a summary line, clear errors."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from augv.app.cli import main
from augv.core import families

ROOT = Path(__file__).resolve().parent.parent
GPS = ROOT / "tests" / "data" / "gps"


pytestmark = pytest.mark.usefixtures("restore_logging")


def augv(*args: str, stdin: bytes | None = None) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [sys.executable, "-m", "augv", *args],
        cwd=ROOT,
        input=stdin,
        capture_output=True,
        timeout=60,
        check=False,
    )


@pytest.mark.slow
def test_decode_nmea_prints_fixes_and_a_summary() -> None:
    p = augv("decode", "nmea", str(GPS / "gp-320fw-2019-04-07-coldboot.log"))
    assert p.returncode == 0, p.stderr
    lines = [json.loads(s) for s in p.stdout.decode().splitlines()]
    *fixes, summary = lines
    assert summary["type"] == "summary" and summary["family"] == "nmea"
    assert summary["messages"] == len(fixes) > 0
    assert summary["rejects"]["bad_checksum"] > 0 and summary["rejects"]["nul_byte"] == 12
    assert all(f["type"] == "fix" for f in fixes)
    valid = [f for f in fixes if f["valid"]]
    assert valid and all(isinstance(f["lat"], float) and isinstance(f["lon"], float) for f in valid)
    assert all("lat" not in f and "lon" not in f for f in fixes if not f["valid"])


@pytest.mark.slow
def test_decode_from_stdin() -> None:
    data = (GPS / "ublox-lea-4h.log").read_bytes()
    p = augv("decode", "nmea", "-", stdin=data)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout.decode().splitlines()[-1])["bytes"] == len(data)


@pytest.mark.slow
def test_decode_missing_file_is_an_input_error(tmp_path: Path) -> None:
    p = augv("decode", "nmea", str(tmp_path / "nope.log"))
    assert p.returncode == 2
    assert b"no such file" in p.stderr and b"Traceback" not in p.stderr


def test_decode_unavailable_family_says_so(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    lms2xx = families.FAMILIES["lms2xx"]
    monkeypatch.setitem(families.FAMILIES, "lms2xx",
                        replace(lms2xx, records="drivers.no_such_module:decode_stream"))
    rc = main(["decode", "lms2xx", str(GPS / "ublox-lea-4h.log")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "lms2xx decoder is not available" in err and "drivers.no_such_module" in err
    monkeypatch.setitem(families.FAMILIES, "lms2xx",
                        replace(lms2xx, records="augv.core.protocols.nmea:no_such_function"))
    assert main(["decode", "lms2xx", str(GPS / "ublox-lea-4h.log")]) == 1
    assert "not defined" in capsys.readouterr().err


def test_decode_every_gps_recording(capsys: pytest.CaptureFixture[str]) -> None:
    for log in sorted(GPS.glob("*.log")):
        assert main(["decode", "nmea", str(log)]) == 0, log
        summary = json.loads(capsys.readouterr().out.splitlines()[-1])
        assert summary["messages"] > 0, log


@pytest.mark.slow
def test_lms2xx_mode_option_changes_how_ranges_are_read() -> None:
    path = str(Path(__file__).parent / "data" / "sick" / "lms2xx_atlas_b0_stream50.bin")

    def ranges(*extra: str) -> list[float | None]:
        r = augv("decode", "lms2xx", *extra, path)
        assert r.returncode == 0, r.stderr
        return [x for line in r.stdout.splitlines()[:-1] for x in json.loads(line)["ranges"]]

    default, mode4, mode0 = ranges(), ranges("--lms2xx-mode", "4"), ranges("--lms2xx-mode", "0")
    assert default == mode4, "the shared recording is decoded in its own 16 m mode by default"
    assert max(x for x in mode4 if x is not None) > 8.2  # 14-bit ranges beyond 8.19 m
    assert max(x for x in mode0 if x is not None) < 8.2  # 13-bit reading of the same bytes
    wrong = augv("decode", "nmea", "--lms2xx-mode", "4", path)
    assert wrong.returncode == 2 and b"lms2xx" in wrong.stderr


def test_nothing_decoded_is_the_error_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No log line of the decoder's reject counts before it, no summary on stdout: one line."""
    path = tmp_path / "noise.bin"
    path.write_bytes(bytes(range(256)) * 16)
    for family in ("nmea", "lms2xx", "cola-a", "cola-b"):
        assert main(["decode", family, str(path)]) == 2
        out, err = capsys.readouterr()
        assert out == ""
        (line,) = err.splitlines()
        assert line.startswith("augv decode: error: ") and f"no {family} messages" in line
