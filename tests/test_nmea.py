"""NMEA framer, fields and epoch assembler: each trap of DESIGN.md, and fuzzing with hypothesis."""

from __future__ import annotations

import datetime as dt
import functools
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import augv.core.protocols.nmea as nmea_module
from augv.core.protocols.nmea import (
    EpochAssembler,
    NmeaDecoder,
    NmeaFramer,
    parse_sentence,
    parse_time,
)
from augv.core.protocols.records import decode_nmea

DATA = Path(__file__).parent / "data" / "gps"
KNOT = 1852.0 / 3600.0


def nmea(body: str) -> str:
    cs = functools.reduce(lambda a, c: a ^ ord(c), body, 0)
    return f"${body}*{cs:02X}"


def line(body: str) -> bytes:
    return (nmea(body) + "\r\n").encode()


GGA = "GPGGA,123519.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
RMC = "GPRMC,123519.00,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,A"
VTG = "GPVTG,084.4,T,,M,022.4,N,041.5,K,A"
GSA = "GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1"


def _good(text: str) -> bool:
    try:
        return checksum_ok(text)
    except ValueError:  # the two characters after '*' are not hex
        return False


def checksum_ok(sentence: str) -> bool:
    body, _, cs = sentence[1:].rpartition("*")
    return functools.reduce(lambda a, c: a ^ ord(c), body, 0) == int(cs, 16)


# --- framer -------------------------------------------------------------------------------------


def test_framer_passes_good_sentences_in_any_chunking() -> None:
    data = line(GGA) + line(RMC)
    whole = NmeaFramer().feed(data)
    assert whole == [nmea(GGA), nmea(RMC)]
    f = NmeaFramer()
    got = [s for b in data for s in f.feed(bytes([b]))]
    assert got == whole and not f.rejects


def test_framer_garbage_before_dollar_and_between_lines() -> None:
    f = NmeaFramer()
    assert f.feed(b"\xff\xfe junk" + line(GGA) + b"more junk\r\n" + line(RMC)) == [
        nmea(GGA),
        nmea(RMC),
    ]
    assert f.rejects == {"garbage": 2}


def test_framer_drops_nul_bytes_and_the_sentence_they_break() -> None:
    f = NmeaFramer()
    # NULs outside a sentence are dropped; inside one they break the checksum
    out = f.feed(b"\x00\x00" + line(GGA) + b"$GPRMC,000346.03,A,4808\x00\x00\x00     \r\n")
    assert out == [nmea(GGA)]
    assert f.rejects["nul_byte"] == 5
    assert f.rejects["no_checksum"] == 1


def test_framer_spliced_sentences() -> None:
    f = NmeaFramer()
    # a complete sentence missing its line end, run into the next: both kept
    out = f.feed(nmea(GSA).encode() + line(RMC))
    assert out == [nmea(GSA), nmea(RMC)]
    # a truncated sentence cut by the next '$': dropped, the next kept
    out = f.feed(b"$GPGGA,030130" + line(GGA))
    assert out == [nmea(GGA)]
    assert f.rejects == {"truncated": 1}


def test_framer_checksums() -> None:
    f = NmeaFramer()
    good = nmea(GGA)
    bad = good[:-2] + ("00" if good[-2:] != "00" else "01")
    lower = good[:-2] + good[-2:].lower()
    out = f.feed(f"{bad}\r\n${GGA}\r\n{lower}\r\n".encode())
    assert out == [lower]
    assert f.rejects == {"bad_checksum": 1, "no_checksum": 1}


def test_framer_comment_lines_anywhere_but_only_at_line_start() -> None:
    f = NmeaFramer(comments=True)
    out = f.feed(b"# header $GPGGA,not a sentence*00\n" + line(GGA) + b"# note\r\n" + line(RMC))
    assert out == [nmea(GGA), nmea(RMC)]
    assert f.comment_lines == 2 and not f.rejects
    # '#' inside a line is garbage, not a comment
    f = NmeaFramer(comments=True)
    assert f.feed(b"x# y" + line(GGA)) == [nmea(GGA)]
    assert f.rejects == {"garbage": 1}


def test_live_port_has_no_comments() -> None:
    """A stray '#' from a line glitch on a live port must not swallow the sentence after it."""
    f = NmeaFramer()
    assert f.feed(b"#" + line(GGA) + line(RMC)) == [nmea(GGA), nmea(RMC)]
    assert f.comment_lines == 0 and f.rejects == {"garbage": 1}
    dec = NmeaDecoder()
    assert len(dec.feed(b"#" + line(GGA) + line(RMC), 0.0) + dec.flush()) == 1


def test_framer_bounds_line_length() -> None:
    f = NmeaFramer(max_len=40)
    out = f.feed(b"$GP" + b"A" * 1000)
    assert out == [] and f.rejects["too_long"] == 1
    assert len(f._buf) <= 41  # the buffer does not grow with garbage
    assert f.feed(b"\r\n" + line("GPVTG,,T,,M,,N,,K,N")) == [nmea("GPVTG,,T,,M,,N,,K,N")]


def test_framer_rejects_control_characters() -> None:
    body = "GPGGA,1\x01"
    f = NmeaFramer()
    assert f.feed(line(body)) == []
    assert f.rejects == {"bad_char": 1}


# --- fields -------------------------------------------------------------------------------------


def test_parse_time_is_exact() -> None:
    # pynmea2 goes through float and makes .57 s into 569999 us
    assert parse_time("235959.57") == (86399 * 1_000_000) + 570_000
    assert parse_time("030131.000") == parse_time("030131.00") == parse_time("030131")
    assert parse_time("") is None


def test_empty_position_fields_are_none_not_zero() -> None:
    s = parse_sentence(nmea("GPGGA,030851.00,,,,,0,03,9.93,,,,,,"))
    assert s is not None and s.lat is None and s.lon is None and s.quality == 0
    s = parse_sentence(nmea("GPRMC,030851.00,V,,,,,,,100806,,,N"))
    assert s is not None and s.lat is None and s.status == "V"
    assert s.date == dt.date(2006, 8, 10)
    s = parse_sentence(nmea("GPRMC,,V,,,,,,,,,,N"))  # no time, no date: no exception
    assert s is not None and s.time_us is None and s.date is None


def test_malformed_number_with_good_checksum_is_rejected() -> None:
    dec = NmeaDecoder()
    dec.feed(line("GPRMC,123519.00,A,4807.038,N,01131.000,E,fast,084.4,230394,,,A"), 0.0)
    dec.feed(line("GPGGA,123519.00,4807,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"), 0.0)
    assert dec.rejects == {"bad_field": 2}
    assert dec.flush() == []


def test_talkers() -> None:
    for talker in ("GP", "GN", "GL", "GA", "BD", "GB"):
        s = parse_sentence(nmea(talker + GGA[2:]))
        assert s is not None and s.talker == talker and s.lat is not None
    dec = NmeaDecoder()
    dec.feed(line("XXGGA" + GGA[5:]), 0.0)
    assert dec.rejects == {"bad_field": 1}


def test_south_west_and_coordinates() -> None:
    s = parse_sentence(nmea("GPGGA,022021.00,3644.759368,S,17444.072860,W,1,08,0.9,5,M,0,M,,"))
    assert s is not None
    assert abs(s.lat - -(36 + 44.759368 / 60)) < 1e-12
    assert abs(s.lon - -(174 + 44.072860 / 60)) < 1e-12


# --- epochs -------------------------------------------------------------------------------------


def decode(*bodies: str) -> list[dict[str, object]]:
    return decode_nmea(b"".join(line(b) for b in bodies))[0]


def test_epoch_merges_gga_rmc_gsa_vtg() -> None:
    (r,) = decode(GGA, GSA, RMC, VTG)
    assert r["valid"] and r["mode"] == 3
    assert r["time"] == "1994-03-23T12:35:19.000Z"
    assert abs(r["lat"] - (48 + 7.038 / 60)) < 1e-12 and r["alt_m"] == 545.4
    assert r["satellites"] == 8 and r["hdop"] == 0.9 and r["pdop"] == 2.5
    assert abs(r["speed_mps"] - 22.4 * 1852 / 3600) < 1e-6 and r["course_deg"] == 84.4
    assert r["sentences"] == ["GGA", "GSA", "RMC", "VTG"]


def test_epoch_emitted_at_its_last_sentence_once_learnt() -> None:
    asm = EpochAssembler()
    sentences = [
        parse_sentence(nmea(b.replace("123519", t)))
        for t in ("123519", "123520", "123521", "123522")
        for b in (GGA, RMC)
    ]
    emitted_after = []
    for i, s in enumerate(sentences):
        assert s is not None
        if asm.push(s, float(i)):
            emitted_after.append(i)
    # until two cycles have ended with RMC: when the time changes; then at the RMC itself,
    # without waiting for the next cycle
    assert emitted_after == [2, 4, 5, 7]


def test_one_cycle_cut_short_does_not_teach_a_wrong_end() -> None:
    """triton400: a truncated GGA leaves a cycle ending in GLL; RMC still ends the later ones."""
    cycles = [[GGA, RMC]] * 3 + [["GPGLL,4807.038,N,01131.000,E,123522.00,A,A"]] + [[GGA, RMC]] * 2
    asm = EpochAssembler()
    n_at_rmc = 0
    for i, cycle in enumerate(cycles):
        for b in cycle:
            s = parse_sentence(nmea(b.replace("123519", f"1235{19 + i}")))
            assert s is not None
            out = asm.push(s, 0.0)
            if out and s.kind == "RMC":
                n_at_rmc += 1
            assert all(f.revision == 0 for f in out)
    assert n_at_rmc == 3  # cycles 2, 4 and 5 (0-based) left at their RMC


def test_quality_6_is_not_a_fix() -> None:
    (r,) = decode(GGA.replace(",1,08,", ",6,08,"))
    assert not r["valid"] and r["mode"] == 1 and "lat" not in r
    assert r["invalid_reason"] == "gga_quality_6"


def test_rmc_void_or_estimated_is_not_a_fix() -> None:
    (r,) = decode(RMC.replace(",A,4807", ",V,4807"))
    assert not r["valid"] and "speed_mps" not in r
    (r,) = decode(RMC[:-1] + "E")
    assert not r["valid"] and r["invalid_reason"] == "rmc_mode_E"


def test_nmea41_nav_status_v_keeps_a_good_fix() -> None:
    (r,) = decode(RMC + ",V")
    assert r["valid"], "navigational status V means 'not provided', not 'invalid'"
    (r,) = decode(RMC + ",U")
    assert not r["valid"]


def test_dateless_gga_takes_the_last_date_and_midnight_advances_it() -> None:
    late = RMC.replace("123519.00", "235959.00")
    recs = decode(
        late, GGA.replace("123519.00", "000000.00"), GGA.replace("123519.00", "000001.00")
    )
    assert [r["time"] for r in recs] == [
        "1994-03-23T23:59:59.000Z",
        "1994-03-24T00:00:00.000Z",
        "1994-03-24T00:00:01.000Z",
    ]
    (r,) = decode(GGA)  # never a date: time of day only
    assert r["time"] == "12:35:19.000"


def test_time_going_backwards_starts_a_new_epoch_and_is_counted() -> None:
    dec = NmeaDecoder()
    out = dec.feed(line(GGA) + line(GGA.replace("123519", "123000")), 0.0)
    out += dec.flush()
    assert [f.time_us for f in out] == [parse_time("123519"), parse_time("123000")]
    assert dec.assembler.stats["time_backwards"] == 1
    dec.feed(line(GGA.replace("123519", "235959")) + line(GGA.replace("123519", "000000")), 0.0)
    dec.flush()
    assert dec.assembler.stats["time_backwards"] == 1, "midnight is not a step back"


def test_week_rollover_dates_are_reported_as_sent() -> None:
    (r,) = decode(RMC.replace("230394", "220899"))
    assert str(r["time"]).startswith("1999-08-22")


def test_host_time_is_the_arrival_of_the_completing_bytes() -> None:
    dec = NmeaDecoder()
    assert dec.feed(line(GGA) + line(RMC), 10.0) == []
    (first,) = dec.feed(line(GGA.replace("123519", "123520")), 11.0)
    assert first.host_time == 10.0  # the epoch's own last byte, not the one that closed it
    dec.feed(line(RMC.replace("123519", "123520")) + line(GGA.replace("123519", "123521")), 12.0)
    (fix,) = dec.feed(line(RMC.replace("123519", "123521")), 12.5)  # RMC now known to end it
    assert fix.host_time == 12.5 and fix.valid


# --- fuzzing ------------------------------------------------------------------------------------

REAL_SENTENCES = sorted(
    {
        s
        for p in sorted(DATA.glob("*.log"))
        for s in NmeaFramer().feed(p.read_bytes())
        if s[3:6] in ("GGA", "RMC", "GSA", "VTG", "GLL", "ZDA", "GST")
    }
)
FUZZ = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_real_sentence_corpus_is_large() -> None:
    assert len(REAL_SENTENCES) > 500


@FUZZ
@given(st.binary(max_size=2000), st.lists(st.integers(1, 64), max_size=40))
def test_random_bytes_never_raise_and_only_good_checksums_pass(
    data: bytes, cuts: list[int]
) -> None:
    f = NmeaFramer()
    dec = NmeaDecoder()
    pos, out = 0, []
    for c in [*cuts, len(data)]:
        chunk = data[pos : pos + c]
        pos += c
        out += f.feed(chunk)
        dec.feed(chunk, 0.0)
    dec.flush()
    for s in out:
        assert s.startswith("$") and checksum_ok(s)
        assert all(0x20 <= ord(ch) <= 0x7E for ch in s)


@FUZZ
@given(
    st.sampled_from(REAL_SENTENCES),
    st.lists(
        st.tuples(st.sampled_from(["flip", "insert", "delete", "cut"]), st.integers(0, 200)),
        min_size=1,
        max_size=4,
    ),
    st.integers(0, 255),
)
def test_mutated_real_sentences(sentence: str, edits: list[tuple[str, int]], byte: int) -> None:
    b = bytearray(sentence.encode())
    for op, at in edits:
        i = at % max(len(b), 1)
        if op == "flip" and b:
            b[i] ^= (byte % 255) + 1
        elif op == "insert":
            b.insert(i, byte)
        elif op == "delete" and b:
            del b[i]
        elif op == "cut":
            del b[i:]
    mutated = bytes(b)
    framer = NmeaFramer()
    out = framer.feed(mutated + b"\r\n")
    dec = NmeaDecoder()
    fixes = dec.feed(mutated + b"\r\n", 0.0) + dec.flush()
    text = mutated.replace(b"\x00", b"").decode("latin-1")  # NULs are dropped by design
    # a sentence comes out only if what was left is a well-formed sentence with a good checksum
    for s in out:
        assert checksum_ok(s) and s in text
    if not out:
        assert fixes == [], "a fix came out of a sentence that did not pass the framer"
    one_sentence = (
        text.startswith("$") and text.count("$") == 1 and not any(c in text for c in "\r\n")
    )
    if one_sentence and not (len(text) > 3 and text[-3] == "*" and _good(text)):
        assert out == [] and fixes == [], "a message came out of a bad-checksum sentence"
    # and the rest of a stream after it is unaffected
    after = NmeaFramer().feed(mutated + b"\r\n" + line(GGA))
    assert after[-1] == nmea(GGA)


@pytest.mark.slow
@FUZZ
@given(st.lists(st.sampled_from(REAL_SENTENCES), min_size=1, max_size=30), st.randoms())
def test_real_sentences_in_any_order_and_chunking_never_raise(
    sentences: list[str], rnd: object
) -> None:
    data = "".join(s + "\r\n" for s in sentences).encode()
    whole = NmeaDecoder()
    a = whole.feed(data, 0.0) + whole.flush()
    parts = NmeaDecoder()
    b, i = [], 0
    while i < len(data):
        n = rnd.randint(1, 50)  # type: ignore[attr-defined]
        b += parts.feed(data[i : i + n], 0.0)
        i += n
    b += parts.flush()
    assert a == b  # chunk boundaries change nothing
    assert sum(whole.stats[k] for k in ("GGA", "RMC", "GSA", "VTG", "GLL", "ZDA", "GST")) > 0


# --- cycle boundaries: repeated times, untimed sentences leading a cycle, repeated kinds --------


def _t(body: str, t: str) -> str:
    return body.replace("123519", t)


GGA0 = "GPGGA,123519.00,,,,,0,00,99.9,,M,,M,,"
RMCV = "GPRMC,123519.00,V,,,,,,,230394,,,N"


def test_repeated_time_with_lost_fix_is_not_hidden() -> None:
    """A receiver that keeps its last time when it loses the fix: the no-fix must come out."""
    dec = NmeaDecoder()
    out = []
    cycles = [(GGA, RMC, "123519"), (GGA, RMC, "123520"), (GGA, RMC, "123521")]
    cycles += [(GGA0, RMCV, "123521"), (GGA0, RMCV, "123521")]
    for i, (a, b, t) in enumerate(cycles):
        out += dec.feed(line(_t(a, t)) + line(_t(b, t)), float(i))
    out += dec.flush()
    assert [f.valid for f in out] == [True, True, True, False, False]
    assert all(f.revision == 0 for f in out)
    assert [f.host_time for f in out] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert out[-1].lat is None and out[-1].invalid_reason == "gga_quality_0"
    assert dec.assembler.stats["repeated_time"] == 2


def test_repeated_time_with_new_positions_publishes_each() -> None:
    dec = NmeaDecoder()
    out = []
    for i in range(200):
        m = f"48{7 + i % 50:02d}.000"
        data = line(GGA.replace("4807.038", m)) + line(RMC.replace("4807.038", m))
        out += dec.feed(data, float(i))
        assert len(dec.assembler._cur.parts) <= 2  # type: ignore[union-attr]
    out += dec.flush()
    assert len(out) == 200 and all(f.valid and f.revision == 0 for f in out)
    assert [round((f.lat - 48) * 60) for f in out] == [7 + i % 50 for i in range(200)]


def test_epoch_parts_are_bounded() -> None:
    asm = EpochAssembler()
    gsa = parse_sentence(nmea(GSA))
    gga = parse_sentence(nmea(GGA))
    assert gsa is not None and gga is not None
    asm.push(gga, 0.0)
    for _ in range(1000):
        asm.push(gsa, 0.0)
    assert len(asm._cur.parts) <= 32  # type: ignore[union-attr]
    assert asm.stats["epoch_overflow"] > 900
    asm.flush()
    for _ in range(1000):  # untimed with no epoch open: held, but not without bound
        asm.push(gsa, 0.0)
    assert len(asm._pending) <= 32


def _vtg_first_cycle(i: int) -> bytes:
    t = f"1235{19 + i}"
    vtg = f"GPVTG,{10 * i:05.1f},T,,M,{i:05.1f},N,,K,A"
    rmc = _t("GPRMC,123519.00,A,4807.038,N,01131.000,E,,,230394,,,A", t)  # no speed in RMC
    return line(vtg) + line(_t(GGA, t)) + line(rmc)


def test_vtg_leading_the_cycle_belongs_to_its_own_fix() -> None:
    """Order VTG, GGA, RMC, one burst a second: each fix carries its own VTG, is emitted at its
    own RMC once that is learnt, with its own arrival time."""
    dec = NmeaDecoder()
    out: list[tuple[int, object]] = []
    for i in range(8):
        out += [(i, f) for f in dec.feed(_vtg_first_cycle(i), float(i))]
    for i, f in out:
        k = f.time_us // 1_000_000 - (12 * 3600 + 35 * 60 + 19)  # type: ignore[attr-defined]
        assert f.sentences == ("VTG", "GGA", "RMC")  # type: ignore[attr-defined]
        assert round(f.speed_mps / KNOT, 1) == k and f.course_deg == 10.0 * k  # type: ignore
        assert f.host_time == float(k)  # type: ignore[attr-defined]
        if i >= 3:
            assert i == k, "emitted at its own RMC, not one cycle late"
    assert [k for k, _ in out][-4:] == [4, 5, 6, 7]


def test_vtg_leading_cycle_once_learnt_closes_the_epoch_by_itself() -> None:
    """Once VTG is known to start the cycle, its arrival emits the open epoch at once, pause or
    not (here with no end kind known and everything at one host time)."""
    dec = NmeaDecoder()
    for i in range(4):
        dec.feed(_vtg_first_cycle(i), float(i))
    assert dec.assembler._starter == "VTG"
    dec.assembler._ender = dec.assembler._end_candidate = ""  # as if the end were unknown
    assert dec.feed(_vtg_first_cycle(4), 4.0) == []
    vtg5 = _vtg_first_cycle(5)
    (fix,) = dec.feed(vtg5[: vtg5.index(b"$GPGGA")], 4.0)
    assert fix.time_us == parse_time("123523") and fix.sentences == ("VTG", "GGA", "RMC")
    assert round(fix.speed_mps / KNOT, 1) == 4.0  # type: ignore[operator]


def test_gsa_at_the_end_stays_with_its_cycle() -> None:
    """quectel/triton order GGA, VTG, RMC, GSA: the GSA arrives right after the RMC."""
    dec = NmeaDecoder()
    out = []
    for i in range(6):
        t = f"1235{19 + i}"
        pdop = f"{1 + i}.5"
        gsa = f"GPGSA,A,3,04,05,,09,12,,,24,,,,,{pdop},1.3,2.1"
        burst = line(_t(GGA, t)) + line(VTG) + line(_t(RMC, t)) + line(gsa)
        out += dec.feed(burst, float(i))
    for f in out:
        k = f.time_us // 1_000_000 - (12 * 3600 + 35 * 60 + 19)
        assert f.pdop == 1.5 + k and f.sentences == ("GGA", "VTG", "RMC", "GSA")
    assert len(out) >= 5 and dec.assembler._ender == "GSA"


def test_gn_multi_gsa_end_is_never_learnt_as_the_end() -> None:
    """GN receiver: GGA, RMC, then one GSA per system. The first GSA must not emit the fix and
    the later ones must not become the next fix's."""
    dec = NmeaDecoder()
    out = []
    for i in range(8):
        t = f"1235{19 + i}"
        gsas = [f"GNGSA,A,3,04,05,,09,12,,,24,,,,,{i}.{s},1.3,2.1,{s}" for s in (1, 2, 3)]
        burst = line("GN" + _t(GGA, t)[2:]) + line("GN" + _t(RMC, t)[2:])
        out += dec.feed(burst + b"".join(line(g) for g in gsas), float(i))
    out += dec.flush()
    assert len(out) == 8
    for i, f in enumerate(out):
        assert f.sentences == ("GGA", "RMC", "GSA", "GSA", "GSA") and f.revision == 0
        assert f.pdop == float(f"{i}.1") and f.host_time == float(i)
    assert dec.assembler._ender == ""


def test_gsa_fix_type_1_everywhere_invalidates() -> None:
    (r,) = decode(GGA, "GPGSA,A,1,,,,,,,,,,,,,99.9,99.9,99.9", RMC)
    assert not r["valid"] and r["invalid_reason"] == "gsa_fix_type_1" and "lat" not in r
    gsa1 = "GNGSA,A,1,,,,,,,,,,,,,2.5,1.3,2.1,4"
    gsa3 = "GNGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1,1"
    (r,) = decode("GN" + GGA[2:], gsa3, gsa1, "GN" + RMC[2:])
    assert r["valid"] and r["mode"] == 3, "one system without satellites is not a lost fix"


def test_minutes_of_60_or_more_are_rejected() -> None:
    dec = NmeaDecoder()
    dec.feed(line(GGA.replace("4807.038", "4875.000")), 0.0)
    dec.feed(line(RMC.replace("01131.000", "01160.000")), 0.0)
    assert dec.rejects == {"bad_field": 2}
    assert parse_sentence(nmea(GGA.replace("4807.038", "4859.999"))) is not None


def test_reset_forgets_what_was_learnt() -> None:
    dec = NmeaDecoder()
    for i in range(4):
        dec.feed(_vtg_first_cycle(i), float(i))
    assert dec.assembler._ender == "RMC" and dec.assembler._starter == "VTG"
    dec.reset()
    assert dec.assembler._ender == "" and dec.assembler._starter == ""
    assert dec.flush() == []


def test_framer_is_linear_without_carriage_returns(monkeypatch: pytest.MonkeyPatch) -> None:
    """LF-only input fed at once: the end of a sentence is searched for within max_len, not to
    the end of the buffer. Measured in bytes scanned, not in seconds."""
    scanned = 0
    real = nmea_module._END

    class Counting:
        def search(self, buf: bytearray, pos: int, endpos: int) -> re.Match[bytes] | None:
            nonlocal scanned
            m = real.search(buf, pos, endpos)
            scanned += (m.start() + 1 if m else endpos) - pos
            return m

    monkeypatch.setattr(nmea_module, "_END", Counting())
    data = b"".join(line(GGA).replace(b"\r\n", b"\n") for _ in range(2000))
    f = NmeaFramer()
    assert len(f.feed(data)) == 2000 and not f.rejects
    assert scanned <= len(data)  # each byte looked at once, whatever the line ends


def test_a_refined_fix_keeps_the_host_time_of_its_first_publication() -> None:
    """A late sentence of a cycle already emitted (GLL after the learnt end RMC) gives a
    revision with the same time; its data is no fresher, so neither is its host_time."""
    dec = NmeaDecoder()
    for i in range(3):
        t = f"1235{19 + i}"
        dec.feed(line(_t(GGA, t)) + line(_t(RMC, t)), float(i))
    (first,) = dec.feed(line(_t(GGA, "123530")) + line(_t(RMC, "123530")), 10.0)
    assert first.revision == 0 and first.host_time == 10.0
    assert dec.feed(line("GPGLL,4807.038,N,01131.000,E,123530.00,A,A"), 11.0) == []
    revised = [f for f in dec.feed(line(_t(GGA, "123531")), 12.0) if f.time_us == first.time_us]
    assert [(f.revision, f.host_time) for f in revised] == [(1, 10.0)]
    assert revised[0].sentences == ("GGA", "RMC", "GLL")


# --- hostile fields (found by the mutation campaign, tools/fuzz.py) -----------------------------


def test_zda_with_a_ten_digit_month_is_a_counted_reject_not_an_overflow() -> None:
    # the campaign's reproducer: dt.date(2022, 9999999999, 1) raised OverflowError, which the
    # decoder did not catch, so it left the driver's and the CLI's decoder
    reproducer = b"$GPZDA,,1,9999999999,2022*7B\r\n"
    assert checksum_ok(reproducer.decode().strip())
    dec = NmeaDecoder()
    assert dec.feed(reproducer, 0.0) == [] and dec.flush() == []
    assert dec.rejects == {"bad_field": 1}
    assert decode_nmea(reproducer) == ([], {"bad_field": 1})


def test_augv_decode_nmea_survives_the_zda_reproducer() -> None:
    root = Path(__file__).resolve().parent.parent
    r = subprocess.run(
        [sys.executable, "-m", "augv", "decode", "nmea", "-"],
        input=b"$GPZDA,,1,9999999999,2022*7B\r\n",
        capture_output=True,
        timeout=60,
        cwd=root,
        env=dict(os.environ, PYTHONPATH=str(root)),
    )
    # nothing decodes, so it is an input error (exit 2) that counts the reject, not a crash
    assert r.returncode == 2, r.stderr
    assert b"Traceback" not in r.stderr
    assert b"no nmea messages in 30 bytes (rejected: bad_field 1)" in r.stderr


HUGE = "9" * 5000  # beyond float range, and beyond int()'s default digit limit


def _used_sentences(path: Path) -> list[str]:
    """The checksum-good sentences of the kinds a fix is made of, without their checksum."""
    out = []
    for raw in path.read_bytes().replace(b"\x00", b"").split(b"\n"):
        text = raw.decode("ascii", "replace").strip()
        if text[3:6] in nmea_module.USED_KINDS and _good(text):
            out.append(text.rpartition("*")[0])
    return out


def test_the_longest_real_field_is_well_within_the_bound() -> None:
    longest = max(
        (f for p in DATA.glob("*.log") for s in _used_sentences(p) for f in s.split(",")),
        key=len,
    )
    assert len(longest) == 14 < nmea_module.MAX_FIELD, longest


@pytest.mark.parametrize(
    ("body", "field"),
    [
        (GGA, 6),  # quality
        (GGA, 7),  # satellites
        (GGA, 8),  # HDOP
        (GGA, 9),  # altitude
        (GGA, 11),  # geoid separation
        (GGA, 2),  # latitude degrees and minutes
        (RMC, 7),  # speed
        (RMC, 8),  # course
        (GSA, 2),  # fix type
        (GSA, 15),  # PDOP
        (VTG, 1),  # track
        (VTG, 5),  # knots
        ("GPGST,123519.00,1.0,1.0,1.0,45.0,1.0,1.0,2.0", 6),
        ("GPZDA,123519.00,23,03,1994,00,00", 1),  # day
        ("GPZDA,123519.00,23,03,1994,00,00", 2),  # month
        ("GPZDA,123519.00,23,03,1994,00,00", 3),  # year
    ],
)
def test_absurdly_long_numbers_are_counted_rejects(body: str, field: int) -> None:
    fields = body.split(",")
    fields[field] = HUGE[: 100 - len(body)]  # the framer bounds a sentence at 120 characters
    dec = NmeaDecoder(max_len=20_000)
    for digits in (fields[field], HUGE):  # within the bound, and 5000 digits past it
        fields[field] = digits
        fixes = dec.feed(line(",".join(fields)), 0.0) + dec.flush()
        assert fixes == [] or all(f.valid is False or f.lat is not None for f in fixes)
    assert dec.rejects == {"bad_field": 2}


@pytest.mark.parametrize(
    "body",
    [
        "GPZDA,123519.00,01,01,2100,00,00",  # after DATE_MAX
        "GPZDA,123519.00,31,12,1979,00,00",  # before GPS time began
        "GPZDA,123519.00,05,01,1980,00,00",  # the day before GPS time began
        "GPZDA,123519.00,0,1,2020,00,00",  # day 0
        "GPZDA,123519.00,1,13,2020,00,00",  # month 13
        "GPZDA,123519.00,1,1,20201,00,00",  # five-digit year
        RMC.replace("230394", "010170"),  # two-digit year 70: 1970
        RMC.replace("230394", "320394"),  # day 32
    ],
)
def test_dates_that_are_not_sane_are_counted_rejects(body: str) -> None:
    dec = NmeaDecoder()
    dec.feed(line(body), 0.0)
    assert dec.rejects == {"bad_field": 1}


def test_sane_dates_at_the_bounds_are_kept() -> None:
    for body, date in (
        ("GPZDA,123519.00,06,01,1980,00,00", dt.date(1980, 1, 6)),
        ("GPZDA,123519.00,31,12,2099,00,00", dt.date(2099, 12, 31)),
        ("GPZDA,123519.00,1,2,2024,00,00", dt.date(2024, 2, 1)),  # one-digit day and month
        (RMC.replace("230394", "060180"), dt.date(1980, 1, 6)),
        (RMC.replace("230394", "311268"), dt.date(2068, 12, 31)),
    ):
        s = parse_sentence(nmea(body))
        assert s is not None and s.date == date, body


def test_a_leap_second_is_printed_as_second_60() -> None:
    (r,) = decode(GGA.replace("123519.00", "235960.50"), RMC.replace("123519.00", "235960.50"))
    assert r["time"] == "1994-03-23T23:59:60.500Z"


def test_a_parser_bug_costs_one_sentence(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(talker: str, m: object, d: list[str]) -> object:
        raise KeyError("a bug")

    monkeypatch.setitem(nmea_module._EXTRACT, "GST", broken)
    dec = NmeaDecoder()
    fixes = dec.feed(line(GGA) + line("GPGST,123519.00,1.0,1.0,1.0,45.0,1.0,1.0,2.0"), 0.0)
    fixes += dec.flush()
    assert dec.rejects == {"decoder_error": 1}
    assert [f.sentences for f in fixes] == [("GGA",)]


# --- untimed sentences after a cycle's learnt end ----------------------------------------------


def _rx210_like(i: int, gga_hdop: str, gsa_hdop: str | None, fix_type: int = 3) -> bytes:
    """A u-blox GN cycle RMC, GGA (the learnt end), then maybe two GSAs with ``gsa_hdop``."""
    t = f"1235{19 + i}"
    gga = "GN" + _t(GGA, t)[2:].replace(",0.9,", f",{gga_hdop},")
    out = line("GN" + _t(RMC, t)[2:]) + line(gga)
    if gsa_hdop is not None:
        for system in ("31,21", "75,86"):
            out += line(f"GNGSA,A,{fix_type},{system},,,,,,,,,,,2.5,{gsa_hdop},2.1")
    return out


def test_gsa_after_the_learnt_end_with_its_cycles_hdop_refines_that_cycle() -> None:
    dec = NmeaDecoder()
    out = []
    for i in range(4):
        out += dec.feed(_rx210_like(i, "1.0", None), float(i))
    assert dec.assembler._ender == "GGA" and dec.assembler._starter == "RMC"
    # cycle 4 has no fix yet (GSA fix type 1, HDOP 28.64 as its GGA), cycle 5 has one
    out += dec.feed(_rx210_like(4, "28.64", "28.64", fix_type=1), 4.0)
    out += dec.feed(_rx210_like(5, "3.62", None), 5.0)
    out += dec.flush()
    by_time: dict[int, list[object]] = {}
    for f in out:
        by_time.setdefault(f.time_us // 1_000_000 - 45319, []).append(f)  # type: ignore
    first, refined = by_time[4]
    assert first.sentences == ("RMC", "GGA") and first.valid  # type: ignore[attr-defined]
    assert refined.sentences == ("RMC", "GGA", "GSA", "GSA")  # type: ignore[attr-defined]
    assert refined.revision == 1 and not refined.valid  # type: ignore[attr-defined]
    assert refined.invalid_reason == "gsa_fix_type_1"  # type: ignore[attr-defined]
    (fifth,) = by_time[5]
    assert fifth.valid and fifth.sentences == ("RMC", "GGA")  # type: ignore[attr-defined]


def test_gsa_after_the_learnt_end_with_another_hdop_waits_for_the_next_cycle() -> None:
    dec = NmeaDecoder()
    out = []
    for i in range(4):
        out += dec.feed(_rx210_like(i, "1.0", None), float(i))
    out += dec.feed(_rx210_like(4, "1.0", "3.62", fix_type=1), 4.0)
    out += dec.feed(_rx210_like(5, "3.62", None), 5.0) + dec.flush()
    assert [f.revision for f in out] == [0] * 6
    assert out[4].sentences == ("RMC", "GGA") and out[4].valid
    assert out[5].sentences == ("GSA", "GSA", "RMC", "GGA")
    assert out[5].invalid_reason == "gsa_fix_type_1"


def test_gsa_learnt_to_start_the_cycle_is_never_given_back() -> None:
    """A receiver whose cycle is GSA, GGA, RMC with a steady HDOP: every GSA is its own
    cycle's, even though its HDOP equals the emitted cycle's GGA."""
    dec = NmeaDecoder()
    out = []
    for i in range(8):
        t = f"1235{19 + i}"
        gsa = f"GPGSA,A,3,04,05,,09,12,,,24,,,,,{i}.5,0.9,2.1"
        out += dec.feed(line(gsa) + line(_t(GGA, t)) + line(_t(RMC, t)), float(i))
    out += dec.flush()
    assert dec.assembler._starter == "GSA"
    assert all(f.revision == 0 for f in out)
    for f in out[2:]:
        k = f.time_us // 1_000_000 - (12 * 3600 + 35 * 60 + 19)
        assert f.sentences == ("GSA", "GGA", "RMC") and f.pdop == k + 0.5
