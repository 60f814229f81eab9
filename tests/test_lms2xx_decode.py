"""LMS2xx framer, CRC and reply decoder against the real LMS200 bytes in tests/data/sick/."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from augv.core.protocols import lms2xx as L
from augv.core.protocols import records as R
from augv.core.protocols.scan import BeamReason, Scan

DATA = Path(__file__).parent / "data" / "sick"


STREAM50 = "lms2xx_atlas_b0_stream50.bin"


def read(name: str) -> bytes:
    return (DATA / name).read_bytes()


def telegrams(data: bytes) -> list[L.Telegram]:
    f = L.Framer()
    return [e for e in f.feed(data) + f.expire() if isinstance(e, L.Telegram)]


def test_crc_of_the_documented_example() -> None:
    # DESIGN.md: 02 00 02 00 30 01 -> 31 18 (0x1831, low byte first)
    assert L.crc_reference(bytes.fromhex("020002003001")) == 0x1831
    assert L.crc(bytes.fromhex("020002003001")) == 0x1831
    assert L.request_one_scan() == bytes.fromhex("0200020030013118")


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=L.MAX_TELEGRAM))
def test_fast_crc_equals_reference(data: bytes) -> None:
    assert L.crc(data) == L.crc_reference(data)


def test_every_real_reply_has_a_valid_crc_and_decodes() -> None:
    expected = {
        "lms2xx_atlas_reply_a0.bin": L.ModeReply,
        "lms2xx_atlas_reply_b1.bin": L.StatusReply,
        "lms2xx_atlas_reply_b2.bin": L.OtherReply,
        "lms2xx_atlas_reply_ba.bin": L.TypeReply,
        "lms2xx_atlas_reply_f4.bin": L.ConfigReply,
        "lms2xx_atlas_reply_f7.bin": L.ConfigReply,
    }
    for name, cls in expected.items():
        tgs = telegrams(read(name))
        assert len(tgs) == 1, name
        assert tgs[0].raw == read(name)
        assert isinstance(L.decode_reply(tgs[0], 0.0), cls), name
    a0 = L.decode_reply(telegrams(read("lms2xx_atlas_reply_a0.bin"))[0], 0.0)
    assert isinstance(a0, L.ModeReply) and a0.ok and a0.status == 0x10
    ba = L.decode_reply(telegrams(read("lms2xx_atlas_reply_ba.bin"))[0], 0.0)
    assert isinstance(ba, L.TypeReply) and ba.text == "LMS200;S18063;V02.19"
    b1 = L.decode_reply(telegrams(read("lms2xx_atlas_reply_b1.bin"))[0], 0.0)
    assert isinstance(b1, L.StatusReply) and b1.version == "V02.19"
    # F4 (configuration): blanking u16, peak, stop, availability, mode 04, unit 01 = mm (as the
    # scans say)
    f4 = telegrams(read("lms2xx_atlas_reply_f4.bin"))[0]
    assert f4.cmd == 0xF4 and len(f4.data) == L.CONFIG_BLOCK_LEN
    c4 = L.decode_reply(f4, 0.0)
    assert isinstance(c4, L.ConfigReply) and c4.unit == L.Unit.MM and c4.ok is None
    assert c4.measuring_mode == 4
    # F7 = "01" (written) + the same block: 02 80 25 00 f7 01 00 00 70 00 00 04 01 ...
    c7 = L.decode_reply(telegrams(read("lms2xx_atlas_reply_f7.bin"))[0], 0.0)
    assert isinstance(c7, L.ConfigReply) and c7.ok and c7.block == c4.block


def test_single_scan_worked_by_hand() -> None:
    data = read("lms2xx_atlas_b0_single.bin")
    (tg,) = telegrams(data)
    # a scan cannot be read without the scanner's measuring mode: rejected, never guessed
    assert L.decode_reply(tg, 12.5) == L.Rejected("mode", 0xB0)
    # the same session's 0xF4 reply says measuring mode 4 (16 m, 14 range bits)
    scan = L.decode_reply(tg, 12.5, L.MODE_16M_FA_FB)
    assert isinstance(scan, Scan)
    assert scan.extra["measuring_mode"] == 4 and scan.extra["range_bits"] == 14
    # bytes 5-6 "69 41": count word 0x4169 -> bits 0-9 = 0x169 = 361 values, bits 14-15 = 01 mm
    assert scan.n_beams == 361 and scan.extra["unit"] == "mm"
    # bytes 7-8 "dd 03" -> 0x03dd = 989 mm; bytes 727-728 "dd 07" -> 2013 mm; byte 729 status
    assert scan.ranges[0] == pytest.approx(0.989)
    assert scan.ranges[-1] == pytest.approx(2.013)
    assert scan.status == 0x11
    # 0 deg (right) .. 180 deg (left) at 0.5 deg -> -90 deg .. +90 deg in the scanner frame
    assert scan.angles[0] == pytest.approx(-math.pi / 2)
    assert scan.angles[-1] == pytest.approx(math.pi / 2)
    assert np.diff(scan.angles) == pytest.approx(np.full(360, math.radians(0.5)))
    assert scan.host_time == 12.5


def test_stream_of_50_gives_50_scans_of_361() -> None:
    records, rejects = R.decode_lms2xx(read("lms2xx_atlas_b0_stream50.bin"))
    assert [r["type"] for r in records] == ["scan"] * 50
    assert all(r["n_beams"] == 361 and len(r["ranges"]) == 361 for r in records)
    assert rejects == {}
    # no 0xF4 in the file: the default mode is the one of the recording session (its F4 says 4)
    assert all(r["measuring_mode"] == L.DEFAULT_MEASURING_MODE == 4 for r in records)
    # error codes are not distances: every null has a non-zero reason, every number reason 0
    for r in records:
        for rng, why in zip(r["ranges"], r["reasons"], strict=True):
            assert (rng is None) == (why != BeamReason.VALID)
            assert rng is None or 0.0 <= rng < 16.375


def _raw_values(frame: bytes) -> np.ndarray:
    return np.frombuffer(frame, "<u2", count=361, offset=7)


def test_real_stream_is_16_m_mode_no_phantom_obstacles_in_8_m_runs() -> None:
    data = read("lms2xx_atlas_b0_stream50.bin")
    records, _ = R.decode_lms2xx(data)
    raw = np.stack([_raw_values(data[k * 732 : (k + 1) * 732]) for k in range(50)])
    ranges = np.array([[np.nan if v is None else v for v in r["ranges"]] for r in records])
    reasons = np.array([r["reasons"] for r in records])
    # the raw values worked out by hand: 243 values between 8192 and 16374 (8.19-8.57 m
    # with 14 range bits; with 13 they would be 0.0-0.38 m), and only three codes >= 16375:
    # 16379 x 17, 16381 x 3, 16383 x 11 (0x3FFB low S/N, 0x3FFD overflow, 0x3FFF no return)
    between = (raw > 8191) & (raw < 16375)
    assert between.sum() == 243
    codes, counts = np.unique(raw[raw >= 16375], return_counts=True)
    assert dict(zip(codes.tolist(), counts.tolist(), strict=True)) == {
        16379: 17,
        16381: 3,
        16383: 11,
    }
    assert np.isnan(ranges).sum() == 31
    assert (reasons == BeamReason.LOW_SNR).sum() == 17
    assert (reasons == BeamReason.OVERFLOW).sum() == 3
    assert (reasons == BeamReason.NO_RETURN).sum() == 11
    assert ranges[between] == pytest.approx(raw[between] / 1000.0)
    assert np.nanmin(ranges[between]) > 8.19 and np.nanmax(ranges[between]) < 8.57
    # frame 23, beam 257 reads 8190 between 8194 and 8174: a range of 8.190 m, not dazzle
    assert raw[23, 255:258].tolist() == [8194, 8174, 8190]
    assert ranges[23, 257] == pytest.approx(8.190) and reasons[23, 257] == BeamReason.VALID
    # inside runs that are otherwise around 8 m no beam comes out under 0.4 m
    left, mid, right = ranges[:, :-2], ranges[:, 1:-1], ranges[:, 2:]
    in_run = (left > 7.5) & (left < 9.0) & (right > 7.5) & (right < 9.0)
    assert in_run.sum() > 100
    assert not (in_run & (mid < 0.4)).any()


def test_range_width_follows_the_measuring_mode() -> None:
    # 8 m / 80 m modes 0-2: 13 bits, codes 8183..8191, bits 13-15 are flags
    codes = np.array([8191, 8190, 8189, 8187, 8186, 8183, 8184, 100, 100 | 0x2000], np.uint16)
    for mode in (0, 1, 2):
        ranges, reasons, flags = L.decode_values(codes, L.Unit.MM, mode)
        assert np.isnan(ranges[:7]).all()
        assert reasons.tolist() == [1, 2, 3, 4, 5, 6, 7, 0, 0]
        assert ranges[7] == pytest.approx(0.1) and ranges[8] == pytest.approx(0.1)
        assert flags.tolist()[-1] == 1
    # 16 m modes 3-4: 14 bits, codes 16375..16383; bit 13 is range, 8190 a distance
    codes = np.array([16383, 16382, 16381, 16379, 16378, 16375, 16376, 8190, 100 | 0x2000])
    for mode in (3, 4):
        ranges, reasons, flags = L.decode_values(codes.astype(np.uint16), L.Unit.MM, mode)
        assert reasons.tolist() == [1, 2, 3, 4, 5, 6, 7, 0, 0]
        assert ranges[7] == pytest.approx(8.190) and ranges[8] == pytest.approx(8.292)
        assert flags.tolist() == [0] * 9
        ranges, _, flags = L.decode_values(np.array([0x4000 | 5], np.uint16), L.Unit.MM, mode)
        assert ranges[0] == pytest.approx(0.005) and flags[0] == 1  # bit 14: a field flag
    # 32 m modes 5-6: 15 bits, codes 32759..32767
    codes = np.array([32767, 32766, 32765, 32763, 32762, 32759, 32760, 16383, 0x8000 | 7])
    for mode in (5, 6):
        ranges, reasons, flags = L.decode_values(codes.astype(np.uint16), L.Unit.MM, mode)
        assert reasons.tolist() == [1, 2, 3, 4, 5, 6, 7, 0, 0]
        assert ranges[7] == pytest.approx(16.383) and ranges[8] == pytest.approx(0.007)
        assert flags[-1] == 1
    with pytest.raises(ValueError):
        L.decode_values(codes.astype(np.uint16), L.Unit.MM, 0x3F)


def _scan_of(values: list[int], unit: int) -> bytes:
    """A CRC-valid 0xB0 reply carrying ``values`` in ``unit`` (0 cm, 1 mm)."""
    data = bytes([len(values) & 0xFF, (len(values) >> 8) | (unit << 6)])
    data += np.array(values, "<u2").tobytes()
    return L.encode(0xB0, data, addr=L.REPLY_ADDR, status=0x10)


def test_centimetre_values_beyond_80_m_are_implausible_not_ranges() -> None:
    # the campaign's reproducer: 101 beams of 16000 in centimetres, read in the 16 m mode 4,
    # came out as 160 m; no LMS2xx measures beyond 80 m
    (scan,) = R.decode_lms2xx(_scan_of([16000] * 101, unit=0), measuring_mode=4)[0]
    assert scan["unit"] == "cm" and scan["ranges"] == [None] * 101
    assert scan["reasons"] == [BeamReason.IMPLAUSIBLE] * 101
    # 32 m mode 6 in centimetres: 32000 would be 320 m; 8000 cm is 80 m, the family's longest
    values = [32000, 8001, 8000, 1234, 32767]  # 32767: no return
    ranges, reasons, _ = L.decode_values(np.array(values, np.uint16), L.Unit.CM, 6)
    assert reasons.tolist() == [8, 8, 0, 0, BeamReason.NO_RETURN]
    assert ranges[2] == pytest.approx(80.0) and ranges[3] == pytest.approx(12.34)
    # in millimetres the range field's own width bounds the range: 16.374 m in the 16 m modes
    ranges, reasons, _ = L.decode_values(np.array([16374, 16375], np.uint16), L.Unit.MM, 4)
    assert ranges[0] == pytest.approx(16.374) and reasons.tolist() == [0, 6]


@pytest.mark.parametrize(
    ("unit", "mode", "largest"),
    [
        (1, 0, 8.182),  # mm, 8 m: 8182 is the last value below the codes 8183..8191
        (1, 4, 16.374),
        (1, 6, 32.758),
        (0, 0, 80.0),  # cm: 8182 cm would be 81.82 m, beyond the family
        (0, 4, 80.0),
        (0, 6, 80.0),
    ],
)
def test_largest_real_range_of_each_unit_and_mode(unit: int, mode: int, largest: float) -> None:
    assert L.max_range_m(unit, mode) == pytest.approx(largest)


def _config_reply(mode: int, cmd: int = 0xF4) -> bytes:
    """The real 0xF4 reply with its measuring-mode byte set to ``mode`` (CRC recomputed)."""
    (tg,) = telegrams(read("lms2xx_atlas_reply_f4.bin"))
    block = bytearray(tg.data)
    block[L.CONFIG_MODE_INDEX] = mode
    data = bytes(block) if cmd == 0xF4 else b"\x01" + bytes(block)
    return L.encode(cmd, data, addr=L.REPLY_ADDR, status=tg.status)


def test_decode_stream_takes_the_mode_from_a_config_reply_in_the_stream() -> None:
    stream = read("lms2xx_atlas_b0_stream50.bin")
    # frame 0 holds 8304 (0x2070) at beam 236 (worked out from the bytes)
    assert int(_raw_values(stream[:732])[236]) == 8304
    # the real F4 (mode 4) before the scans: 8.304 m
    recs, _ = R.decode_lms2xx(read("lms2xx_atlas_reply_f4.bin") + stream)
    assert recs[0]["type"] == "config_reply" and recs[0]["measuring_mode"] == 4
    assert recs[1]["ranges"][236] == pytest.approx(8.304)
    # an F4 saying mode 0 (8 m): the same value is 0x70 = 0.112 m with flag bit 13 set
    recs, _ = R.decode_lms2xx(_config_reply(0) + stream)
    assert recs[1]["measuring_mode"] == 0 and recs[1]["ranges"][236] == pytest.approx(0.112)
    assert recs[1]["beam_flags"][236] == 1
    # an F7 after the first 10 scans applies from there; the first F4/F7 applies from the start
    recs, _ = R.decode_lms2xx(stream[: 10 * 732] + _config_reply(0, 0xF7) + stream[10 * 732 :])
    scans = [r for r in recs if r["type"] == "scan"]
    assert [s["measuring_mode"] for s in scans] == [0] * 50
    recs, _ = R.decode_lms2xx(
        _config_reply(4) + stream[: 10 * 732] + _config_reply(0, 0xF7) + stream[10 * 732 :]
    )
    scans = [r for r in recs if r["type"] == "scan"]
    assert [s["measuring_mode"] for s in scans] == [4] * 10 + [0] * 40
    # an explicit mode wins over the stream's
    recs, _ = R.decode_lms2xx(_config_reply(0) + stream, measuring_mode=4)
    assert recs[1]["ranges"][236] == pytest.approx(8.304)


def test_scans_in_a_mode_not_decoded_are_rejected() -> None:
    # 0x3F: reflectivity values instead of ranges; 0x0F: 32 m immediate
    for mode in (0x3F, 0x0F):
        recs, rejects = R.decode_lms2xx(_config_reply(mode) + read("lms2xx_atlas_b0_single.bin"))
        assert [r["type"] for r in recs] == ["config_reply", "rejected"]
        assert rejects == {"mode": 1}


def test_partial_scans_are_rejected_not_given_wrong_angles() -> None:
    (tg,) = telegrams(read("lms2xx_atlas_b0_single.bin"))
    for index in (1, 2, 3):  # count-word bits 11-12: offset 0.25, 0.5, 0.75 deg
        d = bytearray(tg.data)
        d[1] |= index << 3
        part = L.Telegram(tg.addr, tg.cmd, bytes(d), tg.status, b"")
        assert L.decode_reply(part, 0.0, 4) == L.Rejected("partial", 0xB0)


def test_scan_angles_are_read_only() -> None:
    (tg,) = telegrams(read("lms2xx_atlas_b0_single.bin"))
    a = L.decode_reply(tg, 0.0, 4)
    b = L.decode_reply(tg, 1.0, 4)
    assert isinstance(a, Scan) and isinstance(b, Scan)
    with pytest.raises(ValueError):
        a.angles[0] = 1.0
    assert b.angles[0] == pytest.approx(-math.pi / 2)


def test_config_block_of_a_wrong_length_is_not_a_framing_length_reject() -> None:
    bad = L.encode(0xF4, bytes(10), addr=L.REPLY_ADDR, status=0x10)
    _, rejects = R.decode_lms2xx(bad)
    assert rejects == {"config_length": 1}


@pytest.mark.parametrize("i", [0, 1, 2])
def test_corrupt_buffers_give_no_scan_and_count_crc(i: int) -> None:
    records, rejects = R.decode_lms2xx(read(f"lms2xx_atlas_corrupt_{i}.bin"))
    assert not [r for r in records if r["type"] == "scan"]
    assert rejects["crc"] >= 1
    # the type reply embedded in the cut-short scan is CRC-valid and is found by the resync,
    # and the ACK right before it is the scanner's ACK of the type request (real bytes:
    # "... 06 02 80 17 00 ba ..."), not garbage
    assert [r["type"] for r in records] == ["ack", "type_reply"]


def test_resync_after_a_cut_frame_in_a_stream() -> None:
    frames = read("lms2xx_atlas_b0_stream50.bin")
    cut = frames[: 732 + 300] + frames[2 * 732 :]  # frame 2 cut after 300 bytes
    records, rejects = R.decode_lms2xx(cut)
    assert sum(r["type"] == "scan" for r in records) == 49
    assert rejects["crc"] == 1


def test_ack_nak_and_incremental_feed() -> None:
    a0 = read("lms2xx_atlas_reply_a0.bin")
    f = L.Framer()
    out: list[object] = []
    for b in b"\x06" + a0 + b"\x15":
        out += f.feed(bytes([b]))
    assert isinstance(out[0], L.Ack) and isinstance(out[1], L.Telegram)
    assert isinstance(out[2], L.Nak)


def test_ack_nak_after_a_cut_scan_are_seen() -> None:
    scan = read("lms2xx_atlas_b0_single.bin")
    a0 = read("lms2xx_atlas_reply_a0.bin")
    # a stop sent while streaming: [cut scan] 06 [0xA0 reply]: the ACK is the scanner's
    f = L.Framer()
    assert f.feed(scan[:400] + b"\x06") == []
    out = f.expire()  # quiet: the ACK came, the reply (a slow mode change) not yet
    assert out == [L.ACK_EVENT]
    out = f.feed(a0)
    assert [type(e) for e in out] == [L.Telegram]
    # the same with the reply already there: ACK then reply
    f = L.Framer()
    f.feed(scan[:400] + b"\x06" + a0)
    out = f.expire()
    assert [type(e) for e in out] == [L.Ack, L.Telegram]
    # garbage then a NAK (bad request CRC: nothing follows it)
    f = L.Framer()
    assert f.feed(b"\x55\x66\x77\x15") == []
    assert f.expire() == [L.NAK_EVENT]
    # a 06 inside garbage that is neither before a valid telegram nor last stays garbage
    f = L.Framer()
    assert f.feed(b"\x55\x06\x77\x88") == []
    assert f.expire() == [] and f.rejects["garbage"] == 4
    # garbage then 06 then a corrupt telegram: no ACK
    f = L.Framer()
    bad = bytearray(a0)
    bad[5] ^= 1
    assert f.feed(b"\x55\x06" + bytes(bad) + b"\x55") == []
    # after a request is written, its answer is expected: the hunt is over
    f = L.Framer()
    f.feed(b"\x55\x66")
    f.expect_answer()
    assert f.feed(b"\x06") == [L.ACK_EVENT]


def test_expire_recovers_a_reply_swallowed_by_a_cut_frame() -> None:
    scan = read("lms2xx_atlas_b0_single.bin")
    a0 = read("lms2xx_atlas_reply_a0.bin")
    f = L.Framer()
    assert f.feed(scan[:400] + b"\x06" + a0) == []  # still waiting for the scan's 732 bytes
    out = f.expire()
    assert [type(e) for e in out] == [L.Ack, L.Telegram] and out[1].cmd == 0xA0
    assert f.rejects["truncated"] == 1


def test_request_encoder_round_trip() -> None:
    f = L.Framer(addr=L.HOST_ADDR)
    req = L.request_variant(180, 50)
    (tg,) = f.feed(req)
    assert tg.cmd == L.CMD_VARIANT and tg.data == bytes.fromhex("b4003200")
    with pytest.raises(ValueError):
        L.request_variant(180, 25)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=3000))
def test_random_bytes_never_raise(data: bytes) -> None:
    records, rejects = R.decode_lms2xx(data)
    assert all(isinstance(v, int) and v > 0 for v in rejects.values())
    # random bytes almost never hold a CRC-valid telegram: what comes out is ACK/NAK bytes,
    # or a record of a telegram whose CRC really matches
    for r in records:
        assert r["type"] in {"ack", "nak"} or r["type"] in RECORD_TYPES
    json.dumps(records, allow_nan=False)


RECORD_TYPES = {
    "scan",
    "mode_reply",
    "status_reply",
    "type_reply",
    "variant_reply",
    "config_reply",
    "reply",
    "rejected",
}


REAL_FRAMES = [
    "lms2xx_atlas_b0_single.bin",
    "lms2xx_atlas_reply_a0.bin",
    "lms2xx_atlas_reply_b1.bin",
    "lms2xx_atlas_reply_ba.bin",
    "lms2xx_atlas_reply_f4.bin",
]


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.sampled_from(REAL_FRAMES),
    st.data(),
)
def test_mutated_real_frames_give_no_telegram(name: str, data: st.DataObject) -> None:
    frame = bytearray(read(name))
    pos = data.draw(st.integers(0, len(frame) - 1))
    new = data.draw(st.integers(0, 255).filter(lambda b: b != frame[pos]))
    frame[pos] = new
    records, rejects = R.decode_lms2xx(bytes(frame))
    assert [r for r in records if r["type"] not in ("ack", "nak")] == []
    assert sum(rejects.values()) >= 1


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=200), st.binary(max_size=200))
def test_real_scan_found_between_random_bytes(pre: bytes, post: bytes) -> None:
    scan = read("lms2xx_atlas_b0_single.bin")
    records, _ = R.decode_lms2xx(pre + scan + post)
    scans = [r for r in records if r["type"] == "scan"]
    assert len(scans) >= 1
    assert any(r["ranges"][0] == pytest.approx(0.989) for r in scans)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from([0xA0, 0xB0, 0xB1, 0xBA, 0xBB, 0xF4, 0xF7, 0x92]),
    st.binary(max_size=800),
    st.integers(0, 255),
)
def test_crc_valid_telegrams_with_random_contents_never_raise(cmd: int, data: bytes, status: int):
    frame = L.encode(cmd, data[: L.MAX_LEN - 2], addr=L.REPLY_ADDR, status=status)
    records, rejects = R.decode_lms2xx(frame)
    assert len(records) + sum(rejects.values()) >= 1
    json.dumps(records, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(sorted(L.VARIANT_BY_COUNT)),
    st.binary(min_size=802, max_size=802),
    st.integers(0, 2),
    st.sampled_from(sorted(L.RANGE_BITS_OF_MODE)),
)
def test_random_scan_values_decode_to_valid_or_reasoned_beams(
    n: int, raw: bytes, unit: int, mode: int
):
    data = bytes([n & 0xFF, (n >> 8) | (unit << 6)]) + raw[: 2 * n]
    scan = L.decode_reply(L.Telegram(L.REPLY_ADDR, 0xB0, data, 0x10, b""), 0.0, mode)
    assert isinstance(scan, Scan) and scan.n_beams == n
    assert (np.isnan(scan.ranges) == (scan.reasons != 0)).all()
    bits = L.RANGE_BITS_OF_MODE[mode]
    scale = {0: 0.01, 1: 0.001, 2: 0.1}[unit]
    assert np.nanmax(scan.ranges, initial=0.0) < L.first_error_code(bits) * scale
    assert np.nanmax(scan.ranges, initial=0.0) <= 80.0  # no LMS2xx measures further


@pytest.mark.slow
def test_augv_decode_lms2xx_cli_reads_the_real_stream_in_16_m_mode() -> None:
    root = Path(__file__).resolve().parent.parent
    r = subprocess.run(
        [sys.executable, "-m", "augv", "decode", "lms2xx", str(DATA / STREAM50)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=root,
        env=dict(os.environ, PYTHONPATH=str(root)),
    )
    assert r.returncode == 0, r.stderr
    recs = [json.loads(line) for line in r.stdout.splitlines()]
    scans = [x for x in recs if x["type"] == "scan"]
    assert len(scans) == 50 and all(s["measuring_mode"] == 4 for s in scans)
    # frame 0, beam 236 holds 8304: 8.304 m, not 0.112 m
    assert scans[0]["ranges"][236] == pytest.approx(8.304)
    valid = [v for s in scans for v in s["ranges"] if v is not None]
    assert sum(8.19 < v < 8.57 for v in valid) == 243  # none folded down to 0.0-0.38 m
