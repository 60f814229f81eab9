"""The decode benchmark runs and reports its rows (figures are for humans, not asserted)."""

from __future__ import annotations

from augv.app.benchmarks import decode_gps


def test_decode_gps_benchmark_rows() -> None:
    rows = list(decode_gps.run(quick=True))
    assert decode_gps.TARGET == "decode"
    assert [r["name"] for r in rows] == ["nmea sim 10 Hz", "nmea gpsd logs"]
    for r in rows:
        assert r["fixes_per_s"] > 0 and r["sentences_per_s"] > r["fixes_per_s"]
        assert r["x_real_rate"] == min(r["fixes_per_s"] / 10, r["sentences_per_s"] / 50)
