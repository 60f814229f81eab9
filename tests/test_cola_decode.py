"""CoLa A/B framers and the LMDscandata decoder against the real TiM55x / LMS111 bytes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.protocols import cola as C
from augv.core.protocols import records as R
from augv.core.protocols.scan import BeamReason

DATA = Path(__file__).parent / "data" / "sick"
TIM_SRA = "colaa_tim55x_sRA_271pts_dist_rssi.raw"
TIM_SSN = "colaa_tim55x_sSN_271pts_dist_rssi.raw"
LMS_B = "colab_lms111_lmdscandata_single.bin"
SESSION = "colab_lms111_session_first120frames.bin"


def read(name: str) -> bytes:
    return (DATA / name).read_bytes()


def scandata_a(raw: bytes) -> C.ScanData:
    (payload,) = C.FramerA().feed(raw)
    tg = C.parse_a(payload)
    assert isinstance(tg, C.Telegram) and C.is_scandata(tg)
    return C.decode_telegram(tg)


def scandata_b(raw: bytes) -> C.ScanData:
    (payload,) = C.FramerB().feed(raw)
    tg = C.parse_b(payload)
    assert isinstance(tg, C.Telegram) and C.is_scandata(tg)
    return C.decode_telegram(tg)


@pytest.mark.parametrize("name", [TIM_SRA, TIM_SSN])
def test_tim_cola_a_worked_by_hand(name: str) -> None:
    sd = scandata_a(read(name))
    # tokens after the name: "1 1 107375C 0 0 <tcount> <scount> ... 5DC 36 0 1 DIST1 3F800000
    # 00000000 FFF92230 2710 10F ..." -> version 1, device 1, serial 0x107375C, 15.00 Hz,
    # no encoder, one 16-bit channel: scale 1.0, offset 0, start -450000/10000 = -45 deg,
    # step 0x2710 = 10000 -> 1 deg, 0x10F = 271 values; then one 8-bit channel RSSI1 alike.
    assert (sd.version, sd.device_number, sd.serial) == (1, 1, 0x107375C)
    assert sd.scan_frequency == 0x5DC and sd.measurement_frequency == 0x36
    (dist,) = sd.channels16
    (rssi,) = sd.channels8
    assert dist.name == "DIST1" and rssi.name == "RSSI1"
    assert (dist.scale, dist.offset, dist.start_angle, dist.step) == (1.0, 0.0, -450000, 10000)
    assert dist.values.shape == (271,) and rssi.values.shape == (271,)
    # the name block is "1 B not defined": 0xB = 11 characters, containing a space
    assert sd.name == "not defined" and sd.comment is None and sd.time is None
    scan = sd.to_scan(3.0)
    assert scan is not None and scan.n_beams == 271
    # SICK -45 deg .. 225 deg with 90 deg forward -> -135 deg .. +135 deg in the scanner frame
    assert math.degrees(scan.angles[0]) == pytest.approx(-135.0)
    assert math.degrees(scan.angles[-1]) == pytest.approx(135.0)
    assert math.degrees(scan.angles[135]) == pytest.approx(0.0)
    assert scan.intensities is not None and scan.intensities.shape == (271,)
    # zeros in DIST1 are "no return", NaN not 0 m
    zeros = dist.values == 0
    assert zeros.sum() > 0
    assert np.isnan(scan.ranges[zeros]).all() and (scan.reasons[zeros] == 1).all()
    assert np.nanmax(scan.ranges) < 20.0


def test_tim_sra_first_values_by_hand() -> None:
    sd = scandata_a(read(TIM_SRA))
    # "2AD8 2ADD" telegram/scan counters; first DIST1 values "116 120 123" mm; first RSSI "9A"
    assert (sd.telegram_counter, sd.scan_counter) == (0x2AD8, 0x2ADD)
    assert (sd.time_since_startup_us, sd.time_of_transmission_us) == (0x7907F6FD, 0x79080660)
    assert sd.channels16[0].values[:3].tolist() == [0x116, 0x120, 0x123]
    assert sd.channels8[0].values[0] == 0x9A
    scan = sd.to_scan(0.0)
    assert scan is not None and scan.ranges[0] == pytest.approx(0.278)


def test_lms111_cola_b_worked_by_hand() -> None:
    raw = read(LMS_B)
    # 02020202, length 0x0000049e = 1182, payload, XOR byte: 8 + 1182 + 1 = 1191 bytes
    assert len(raw) == 1191
    sd = scandata_b(raw)
    # bytes 0x16.. "0001 0001 0114097a 0100 f768 0004": version 1, device 1, serial 0x0114097a,
    # status (1, 0), telegram counter 0xf768, scan counter 4
    assert (sd.version, sd.device_number, sd.serial) == (1, 1, 0x0114097A)
    assert sd.status == (1, 0)
    assert (sd.telegram_counter, sd.scan_counter) == (0xF768, 4)
    assert (sd.time_since_startup_us, sd.time_of_transmission_us) == (0x74287D59, 0x74288993)
    # "00001388 00000168": 50.00 Hz, 36 kHz; "0000" no encoder; "0001" one 16-bit channel
    assert sd.scan_frequency == 5000 and sd.measurement_frequency == 0x168
    (dist,) = sd.channels16
    assert sd.channels8 == ()
    # "DIST1 3f800000 00000000 fff92230 1388 021d": scale 1, offset 0, -45 deg, 0.5 deg, 541
    assert (dist.scale, dist.offset, dist.start_angle, dist.step) == (1.0, 0.0, -450000, 5000)
    assert dist.values.shape == (541,)
    # first values "005d 0050" = 93, 80 mm; last "004d" = 77 mm
    assert dist.values[:2].tolist() == [0x5D, 0x50] and dist.values[-1] == 0x4D
    # time block "07b2 01 01 02 37 22 000d90a8": 1970-01-01 02:55:34.889000 (clock never set)
    assert sd.time is not None and sd.time.clock_unset
    t = sd.time
    assert (t.year, t.month, t.day, t.hour, t.minute, t.second) == (1970, 1, 1, 2, 55, 34)
    assert t.microsecond == 0x000D90A8
    scan = sd.to_scan(0.0)
    assert scan is not None and scan.n_beams == 541
    assert math.degrees(scan.angles[0]) == pytest.approx(-135.0)
    assert math.degrees(scan.angles[-1]) == pytest.approx(135.0)
    assert scan.ranges[0] == pytest.approx(0.093)
    assert scan.scan_frequency_hz == 50.0


def test_session_capture_of_both_directions() -> None:
    records, rejects = R.decode_cola_b(read(SESSION))
    scans = [r for r in records if r["type"] == "scan"]
    tels = [r for r in records if r["type"] == "telegram"]
    # 120 frames: 102 dialogue telegrams, 18 scans of which one is a TCP duplicate
    assert len(records) + rejects.get("duplicate", 0) == 120
    assert len(scans) == 17 and rejects == {"duplicate": 1}
    assert (tels[0]["kind"], tels[0]["name"]) == ("sMN", "SetAccessMode")
    assert tels[0]["args"] == "03f4724744"  # level 3, the documented client password
    assert ("sEN", "LMDscandata") in {(t["kind"], t["name"]) for t in tels}
    counters = [s["telegram_counter"] for s in scans]
    assert counters == sorted(counters) and len(set(counters)) == 17
    assert all(s["n_beams"] == 541 for s in scans)


def test_stream_decoders_on_the_real_files() -> None:
    for name in (TIM_SRA, TIM_SSN):
        records, rejects = R.decode_cola_a(read(name))
        assert [r["type"] for r in records] == ["scan"] and rejects == {}
        assert records[0]["n_beams"] == 271 and records[0]["name"] == "not defined"
    records, rejects = R.decode_cola_b(read(LMS_B))
    assert [r["type"] for r in records] == ["scan"] and rejects == {}


def test_sfa_errors_are_surfaced_by_code() -> None:
    (p,) = C.FramerA().feed(b"\x02sFA 5\x03")
    err = C.parse_a(p)
    assert isinstance(err, C.ColaError) and err.code == 5 and err.meaning == "invalid data"
    (p,) = C.FramerB().feed(
        C.B_MAGIC + b"\x00\x00\x00\x06sFA \x00\x01" + bytes([C.xor(b"sFA \x00\x01")])
    )
    err = C.parse_b(p)
    assert isinstance(err, C.ColaError) and err.code == 1
    records, _ = R.decode_cola_a(b"\x02sFA 1\x03")
    assert records == [{"type": "error", "code": 1, "meaning": C.SOPAS_ERRORS[1]}]


def test_framer_b_takes_frames_by_length_not_by_magic() -> None:
    # the real sRA LIDinputstate reply carries 02020202 inside its payload
    records, rejects = R.decode_cola_b(read(SESSION)[2574 : 2574 + 39])
    assert rejects == {} and records[0]["name"] == "LIDinputstate"


def test_framer_a_resyncs_on_a_cut_frame() -> None:
    raw = read(TIM_SSN)
    data = b"junk" + raw[:500] + raw + b"\x02sAN Run 1"
    records, rejects = R.decode_cola_a(data)
    assert [r["type"] for r in records] == ["scan"]
    assert rejects["truncated"] == 2 and rejects["garbage"] == 4


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=3000))
def test_random_bytes_never_raise(data: bytes) -> None:
    R.decode_cola_a(data)
    R.decode_cola_b(data)
    R.decode_cola_b(C.B_MAGIC + data)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.sampled_from([b"0", b"1", b"FF", b"DIST1", b"3F800000", b"-1", b"+2", b"Z"]), max_size=80
    )
)
def test_random_token_telegrams_never_raise(toks: list[bytes]) -> None:
    R.decode_cola_a(b"\x02sSN LMDscandata " + b" ".join(toks) + b"\x03")


@pytest.mark.slow
@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.sampled_from([LMS_B, SESSION]), st.data())
def test_mutated_cola_b_frames_give_no_scan_from_the_bad_frame(name: str, data) -> None:
    raw = bytearray(read(name))
    first = 0 if name == LMS_B else 3111  # the first scan of the session
    pos = data.draw(st.integers(first, first + 1190))
    raw[pos] ^= data.draw(st.integers(1, 255))
    records, rejects = R.decode_cola_b(bytes(raw))
    counters = [r["telegram_counter"] for r in records if r["type"] == "scan"]
    assert 0xF768 not in counters  # the mutated scan never comes out
    assert sum(rejects.values()) >= 1


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.sampled_from([TIM_SRA, TIM_SSN]), st.data())
def test_cola_a_with_a_token_lost_or_split_gives_no_scan(name: str, data) -> None:
    raw = read(name)
    toks = raw[1:-1].split(b" ")
    i = data.draw(st.integers(2, len(toks) - 1))
    if data.draw(st.booleans()):
        del toks[i]  # a field lost
    else:
        toks.insert(i, b"0")  # a field too many
    records, rejects = R.decode_cola_a(b"\x02" + b" ".join(toks) + b"\x03")
    assert records == [] and sum(rejects.values()) == 1


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.sampled_from([TIM_SRA, TIM_SSN]), st.data())
def test_cola_a_random_byte_mutation_never_raises(name: str, data) -> None:
    raw = bytearray(read(name))
    pos = data.draw(st.integers(0, len(raw) - 1))
    raw[pos] = data.draw(st.integers(0, 255))
    records, rejects = R.decode_cola_a(bytes(raw))
    for r in records:
        if r["type"] == "scan":
            assert r["n_beams"] == 271 and len(r["ranges"]) == 271
    assert len(records) + sum(rejects.values()) >= 1


def test_scan_without_a_distance_channel_is_rejected() -> None:
    raw = read(TIM_SRA).replace(b" DIST1 ", b" XXXX1 ")
    records, rejects = R.decode_cola_a(raw)
    assert records == [] and rejects == {"no_distance": 1}


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1500))
def test_cola_b_scandata_with_a_valid_xor_and_random_contents_never_raises(args: bytes) -> None:
    real = read(LMS_B)[8 + 16 : -1]  # the real arguments after "sSN LMDscandata "
    for body in (args, real[: len(args)], real[:60] + args):
        records, rejects = R.decode_cola_b(C.encode_b("sSN", "LMDscandata", body))
        assert len(records) + sum(rejects.values()) == 1
        json.dumps(records, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_cola_a_scandata_with_random_numbers_never_raises(data) -> None:
    toks = read(TIM_SRA)[1:-1].split(b" ")
    for _ in range(data.draw(st.integers(1, 5))):
        i = data.draw(st.integers(2, len(toks) - 1))
        toks[i] = data.draw(
            st.sampled_from(
                [
                    b"0",
                    b"1",
                    b"FFFFFFFF",
                    b"7F800000",
                    b"-1",
                    b"+9",
                    b"FFFF",
                    b"10F",
                    b"B",
                    b"",
                    b"x",
                    b"F" * 20,
                    b"F" * 9,
                    b"7F7FFFFF",
                    b"+" + b"9" * 25,
                    b"-" + b"9" * 25,
                    b"0x10",
                    b"1_0",
                    b"3F\t80000",
                ]
            )
        )
    records, rejects = R.decode_cola_a(b"\x02" + b" ".join(toks) + b"\x03")
    assert len(records) + sum(rejects.values()) == 1
    json.dumps(records, allow_nan=False)


def _tim_tokens() -> list[bytes]:
    return read(TIM_SRA)[1:-1].split(b" ")


def _decode_tokens(toks: list[bytes]) -> tuple[list[dict], dict[str, int]]:
    return R.decode_cola_a(b"\x02" + b" ".join(toks) + b"\x03")


# token positions in the real TiM sRA telegram (split on spaces, "sRA" = 0): 20 "DIST1",
# 21 scale "3F800000", 23 start "FFF92230", 24 step "2710", 25 count "10F", 26 first value "116"
@pytest.mark.parametrize(
    ("pos", "tok"),
    [
        (26, b"F" * 20),  # >= 2^63: np.int64 overflowed (OverflowError escaped the decoder)
        (26, b"F" * 9),  # more than a u32
        (26, b"0x1F"),  # int(t, 16) takes a 0x prefix
        (26, b"1_0"),  # ... and underscores
        (26, b"\t1F"),  # ... and surrounding whitespace
        (21, b"3F\t80000"),  # fromhex skipped the tab: struct.error escaped the decoder
        (23, b"+" + b"9" * 30),  # a signed start angle far beyond an i32
        (7, b"F" * 20),  # the telegram counter
        (9, b"+" + b"9" * 11),  # the µs clock
    ],
)
def test_loose_or_oversized_numbers_are_syntax_rejects(pos: int, tok: bytes) -> None:
    toks = _tim_tokens()
    toks[pos] = tok
    records, rejects = _decode_tokens(toks)
    assert records == [] and rejects == {"syntax": 1}


@pytest.mark.parametrize(
    ("pos", "tok"),
    [
        (24, b"0"),  # step 0: every beam at the same angle
        (23, b"7FFFFFFF"),  # start 214748 deg
        (24, b"FFFF"),  # 271 x 6.5535 deg: more than a circle
    ],
)
def test_implausible_angles_are_rejected(pos: int, tok: bytes) -> None:
    toks = _tim_tokens()
    toks[pos] = tok
    records, rejects = _decode_tokens(toks)
    assert records == [] and rejects == {"angle": 1}


def test_implausible_cola_b_angles_are_rejected() -> None:
    raw = bytearray(read(LMS_B))
    # DIST1 at payload offset 46 (worked out: 16 name bytes + 26 header + 2 + 2), then
    # scale (4), offset (4), start (4), step (2) at 13 + 46 + 8 .. : patch the step to 0
    p = 8 + raw[8:].index(b"DIST1") + 5 + 8 + 4
    assert raw[p : p + 2] == b"\x13\x88"  # 5000 = 0.5 deg, as in the worked example
    raw[p : p + 2] = b"\x00\x00"
    raw[-1] = C.xor(raw[8:-1])
    records, rejects = R.decode_cola_b(bytes(raw))
    assert records == [] and rejects == {"angle": 1}


def test_an_empty_name_does_not_swallow_the_next_field() -> None:
    toks = _tim_tokens()
    i = toks.index(b"not")
    assert toks[i - 2 : i + 2] == [b"1", b"B", b"not", b"defined"]
    toks[i - 1 : i + 2] = [b"0"]  # name present, of length 0
    records, rejects = _decode_tokens(toks)
    assert rejects == {} and records[0]["name"] == "" and records[0]["comment"] is None


def test_a_decoder_bug_costs_one_telegram_not_the_stream(monkeypatch: pytest.MonkeyPatch) -> None:
    from augv.core.protocols.cola import scandata

    real = scandata.decode_telegram
    calls = {"n": 0}

    def flaky(tg: C.Telegram) -> C.ScanData:
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("decoder bug")
        return real(tg)

    monkeypatch.setattr(scandata, "decode_telegram", flaky)  # where the stream decoder reads it
    records, rejects = R.decode_cola_a(read(TIM_SRA) + read(TIM_SSN))
    assert [r["type"] for r in records] == ["scan"] and rejects == {"decoder_error": 1}


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.sampled_from(
            [
                b"0",
                b"1",
                b"FF",
                b"DIST1",
                b"3F800000",
                b"7F7FFFFF",
                b"-1",
                b"+2",
                b"Z",
                b"F" * 20,
                b"F" * 9,
                b"+" + b"9" * 25,
                b"0x1",
                b"1_0",
                b"\t1",
            ]
        ),
        max_size=80,
    )
)
def test_random_token_telegrams_with_huge_numbers_never_raise(toks: list[bytes]) -> None:
    records, _ = R.decode_cola_a(b"\x02sSN LMDscandata " + b" ".join(toks) + b"\x03")
    json.dumps(records, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=10), max_size=40))
def test_hex_runs_parse_exactly_the_strict_hex_tokens(toks: list[bytes]) -> None:
    strict = all(
        1 <= len(t) <= 8 and all(c in b"0123456789abcdefABCDEF" for c in t) for t in toks
    )
    got = C.parse_hex_run(toks)
    if strict:
        assert got is not None and got.tolist() == [int(t, 16) for t in toks]
    else:
        assert got is None


def _lms_b_with_dist1(scale: bytes | None = None, offset: bytes | None = None) -> bytes:
    """The real LMS111 frame with DIST1's scale and/or offset (float32 bytes) replaced and its
    XOR recomputed, as a corruption that passes the one-byte XOR would leave it."""
    raw = bytearray(read(LMS_B))
    p = 8 + raw[8:].index(b"DIST1") + 5  # scale (4 bytes), then offset (4 bytes)
    assert raw[p : p + 8] == bytes.fromhex("3f80000000000000")  # 1.0, 0.0 as sent
    if scale is not None:
        raw[p : p + 4] = scale
    if offset is not None:
        raw[p + 4 : p + 8] = offset
    raw[-1] = C.xor(raw[8:-1])
    return bytes(raw)


def test_cola_b_absurd_dist_offset_is_rejected() -> None:
    # the campaign's reproducer: offset bytes 69 01 00 00 (9.7e24) gave ranges of 9.7e21 m
    records, rejects = R.decode_cola_b(_lms_b_with_dist1(offset=bytes.fromhex("69010000")))
    assert records == [] and rejects == {"scale": 1}


@pytest.mark.parametrize(
    ("scale", "offset"),
    [
        ("3f000000", None),  # scale 0.5
        ("40400000", None),  # scale 3
        ("bf800000", None),  # scale -1
        ("00000000", None),  # scale 0: every beam at 0 m
        (None, "3f800000"),  # offset 1 mm
        (None, "80000001"),  # offset -1.4e-45 (a denormal)
        ("7f800000", None),  # infinity
        ("7fc00000", None),  # NaN
    ],
)
def test_cola_b_dist_scaling_other_than_sicks_is_rejected(scale: str | None, offset: str | None):
    data = _lms_b_with_dist1(
        None if scale is None else bytes.fromhex(scale),
        None if offset is None else bytes.fromhex(offset),
    )
    assert R.decode_cola_b(data) == ([], {"scale": 1})


def test_cola_b_dist_scale_2_doubles_the_ranges() -> None:
    (rec,) = R.decode_cola_b(_lms_b_with_dist1(scale=bytes.fromhex("40000000")))[0]
    assert rec["ranges"][0] == pytest.approx(0.186)  # 0x5D = 93 x 2 mm, worked out by hand


def test_cola_a_dist_scaling_other_than_sicks_is_rejected() -> None:
    for pos, tok in ((21, b"3F000000"), (22, b"69010000"), (21, b"C0000000")):
        toks = _tim_tokens()
        assert toks[20] == b"DIST1"
        toks[pos] = tok
        assert _decode_tokens(toks) == ([], {"scale": 1}), (pos, tok)
    # the RSSI channel's scaling is the device's own business: 0.5 is kept
    toks = _tim_tokens()
    i = toks.index(b"RSSI1")
    toks[i + 1] = b"3F000000"
    records, rejects = _decode_tokens(toks)
    assert rejects == {} and records[0]["intensities"][0] == 0x9A * 0.5


def test_cola_ranges_beyond_the_familys_80_m_are_implausible_beams() -> None:
    layout = C.ScanLayout(count=4, step=10000, start_angle=400000)
    # the encoder writes scale 1: 65.535 m at most; patch scale 2 to reach beyond 80 m
    tel = bytearray(
        C.COLA_B.scandata(layout, np.array([1.0, 39.999, 40.001, 65.0]), 1, 1, 0, 0)
    )
    p = 8 + tel[8:].index(b"DIST1") + 5
    tel[p : p + 4] = bytes.fromhex("40000000")
    tel[-1] = C.xor(tel[8:-1])
    (rec,) = R.decode_cola_b(bytes(tel))[0]
    assert rec["ranges"][:2] == [2.0, 79.998] and rec["ranges"][2:] == [None, None]
    assert rec["reasons"] == [0, 0, BeamReason.IMPLAUSIBLE, BeamReason.IMPLAUSIBLE]


def test_two_channels_alike_but_for_their_values_do_not_break_the_record() -> None:
    # found by the campaign (tests/data/fuzz/cola-a/found-f0f6720d2693.raw, minimised): a 16-bit
    # and an 8-bit channel both "DIST1 3F800000 00000000 FFF92230 2710 1F"; the record asked
    # "c in channels16", which compared the value arrays and raised out of augv decode
    zeros = [b"0"] * 31
    head = [b"sRA", b"LMDscandata"] + [b"0"] * 17  # 16 header fields, no encoder
    chan = [b"DIST1", b"3F800000", b"00000000", b"FFF92230", b"2710", b"1F"]
    toks = [*head, b"1", *chan, *zeros, b"1", *chan, *zeros, b"0", b"0", b"0", b"0", b"0"]
    ((rec,), rejects) = R.decode_cola_a(b"\x02" + b" ".join(toks) + b"\x03")
    assert rejects == {} and [c["bits"] for c in rec["channels"]] == [16, 8]
    assert rec["ranges"] == [None] * 31 and rec["reasons"] == [BeamReason.NO_RETURN] * 31
