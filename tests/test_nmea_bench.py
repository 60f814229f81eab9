"""The NMEA decode benchmark measures what it says: its counts are checked against inputs counted
apart (figures are for humans, not asserted)."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from augv.app.benchmarks import decode_gps

DATA = Path(__file__).parent / "data" / "gps"


def _line(body: str) -> bytes:
    cs = functools.reduce(lambda a, c: a ^ ord(c), body, 0)
    return f"${body}*{cs:02X}\r\n".encode()


def test_measure_counts_a_hand_counted_input() -> None:
    # two cycles (GGA + RMC each, one with a GSA), and a GSV the decoder reads and ignores:
    # 2 fixes, 6 sentences
    data = b"".join(
        _line(b)
        for b in (
            "GPGGA,000001.00,4916.45,N,12311.12,W,1,08,0.9,545.4,M,46.9,M,,",
            "GPRMC,000001.00,A,4916.45,N,12311.12,W,0.5,54.7,191194,,,A",
            "GPGSV,1,1,01,03,03,111,00",
            "GPGGA,000002.00,4916.46,N,12311.12,W,1,08,0.9,545.4,M,46.9,M,,",
            "GPRMC,000002.00,A,4916.46,N,12311.12,W,0.5,54.7,191194,,,A",
            "GPGSA,A,3,04,05,,,,,,,,,,,2.5,1.3,2.1",
        )
    )
    median_s, fixes, sentences = decode_gps._measure(data, repeats=1)
    assert (fixes, sentences) == (2, 6)
    assert median_s > 0.0


def test_decode_gps_benchmark_rows() -> None:
    rows = list(decode_gps.run(quick=True))
    assert decode_gps.TARGET == "decode"
    assert [r["name"] for r in rows] == ["nmea sim 10 Hz", "nmea gpsd logs"]
    sim, logs = rows
    for r in rows:
        t = r["median_s"]
        assert t > 0.0 and r["fixes_per_s"] > 0.0 and r["sentences_per_s"] > 0.0
        assert r["MB_per_s"] * 1e6 * t == pytest.approx(r["bytes"])
    # the quick run simulates 20 s at 10 Hz: 200 cycles of GGA, GSA, RMC and VTG
    assert sim["fixes_per_s"] * sim["median_s"] == pytest.approx(200)
    assert sim["sentences_per_s"] * sim["median_s"] == pytest.approx(800)
    # the recorded row decodes every gpsd log of tests/data/gps, whole
    assert logs["bytes"] == sum(p.stat().st_size for p in DATA.glob("*.log"))
    n_fixes = logs["fixes_per_s"] * logs["median_s"]
    n_sentences = logs["sentences_per_s"] * logs["median_s"]
    assert n_fixes == pytest.approx(round(n_fixes)) and n_sentences > n_fixes >= 1
