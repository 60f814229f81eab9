"""The UTC time of a raw NMEA line: one parser for the decoder and for cutting logs into cycles."""

from __future__ import annotations

from pathlib import Path

import pytest

from augv.core.protocols import nmea
from drivers import recording

DATA = Path(__file__).parent / "data" / "gps"

# (line, microseconds since midnight worked out by hand, or None)
LINES = [
    (b"$GPGGA,030131.00,4916.45,N,12311.12,W,1,08,0.9,545.4,M,46.9,M,,*47\r\n", 10_891_000_000),
    (b"$GPGGA,030131.000,,,,,0,00,,,,,,,*66", 10_891_000_000),
    (b"$GNRMC,235959.5,A,,,,,,,,,,*00", 86_399_500_000),
    (b"$GPGLL,4916.45,N,12311.12,W,225444.125,A*00", 82_484_125_000),
    (b"$GPGST,000000.00,,,,,,,*00", 0),
    (b"$GPZDA,120000.1234567,01,02,2020,00,00*00", 43_200_123_456),  # beyond microseconds: cut
    (b"\x00\x00garbage$GPGGA,010203,,*00", 3_723_000_000),  # bytes before the '$'
    (b"$GPGGA,030130$GPGLL,2638.1728,N,08011.3893,W,030131.000,A,A*41\n", 10_890_000_000),
    (b"$GPGGA,,,,,,0,00,,,,,,,*66", None),  # empty time (no fix yet)
    (b"$GPGGA,25xx00,,*00", None),  # not a time
    (b"$GPGGA,246000,,*00", None),  # hour 24
    (b"$GPGSA,A,3,04,05,,,,,,,,,,,2.5,1.3,2.1*39", None),  # GSA carries no time
    (b"$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48", None),
    (b"$GPGSV,3,1,11,03,03,111,00*74", None),
    (b"$PGRMC,030131.00*00", None),  # proprietary
    (b"$GPGLL,4916.45,N,12311.12,W*00", None),  # GLL of NMEA before 2.0: no time field
    (b"# 030131.00 a comment", None),
    (b"", None),
]


@pytest.mark.parametrize(("line", "us"), LINES)
def test_line_time(line: bytes, us: int | None) -> None:
    assert nmea.line_time_us(line) == us
    assert nmea.line_time_us(line.decode("latin-1")) == us


def _sentence(body: str) -> str:
    checksum = 0
    for c in body.encode("ascii"):
        checksum ^= c
    return f"${body}*{checksum:02X}"


def test_sentence_parser_reads_the_same_time_field() -> None:
    for body in (
        "GPGGA,030131.00,4916.45,N,12311.12,W,1,08,0.9,545.4,M,46.9,M,,",
        "GPGLL,4916.45,N,12311.12,W,225444.125,A,A",
        "GPZDA,120000.25,01,02,2020,00,00",
    ):
        line = _sentence(body)
        s = nmea.parse_sentence(line)
        assert s is not None and s.time_us is not None
        assert s.time_us == nmea.line_time_us(line)


def test_recording_cuts_cycles_by_the_same_time() -> None:
    # 030131.00 and 030131.000 are one time; the fraction keeps no trailing zeros
    assert recording._line_time(b"$GPGGA,030131.00,,*00") == b"030131"
    assert recording._line_time(b"$GPRMC,030131.000,V*00") == b"030131"
    assert recording._line_time(b"$GPRMC,030131.50,V*00") == b"030131.5"
    assert recording._line_time(b"$GPGSA,A,1*00") is None
    assert recording._seconds(b"030131.5") == 3 * 3600 + 60 + 31.5
    assert recording._seconds(b"235960") == 86_400.0  # a leap second
    assert recording._seconds(b"nonsense") is None
    # a whole log: the gp-320fw cold boot's 23 cycles at 1 Hz (counted apart, with awk: the time
    # field changes 23 times down the log, from 000343.03 to 000435, comment lines left out)
    cycles, times = recording.split_epochs((DATA / "gp-320fw-2019-04-07-coldboot.log").read_bytes())
    assert len(cycles) == len(times) == 23
    assert recording.infer_epoch_hz(times) == 1.0
