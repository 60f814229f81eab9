"""NMEA framer, fields and epoch assembler: each trap of DESIGN.md, and fuzzing with hypothesis."""

from __future__ import annotations

import datetime as dt
import functools
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.nmea import (
    EpochAssembler,
    NmeaDecoder,
    NmeaFramer,
    decode_stream,
    parse_sentence,
    parse_time,
)

DATA = Path(__file__).parent / "data" / "gps"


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
    f = NmeaFramer()
    out = f.feed(b"# header $GPGGA,not a sentence*00\n" + line(GGA) + b"# note\r\n" + line(RMC))
    assert out == [nmea(GGA), nmea(RMC)]
    assert f.comment_lines == 2 and not f.rejects
    # '#' inside a line is garbage, not a comment
    f = NmeaFramer()
    assert f.feed(b"x# y" + line(GGA)) == [nmea(GGA)]
    assert f.rejects == {"garbage": 1}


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
    return decode_stream(b"".join(line(b) for b in bodies))[0]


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
