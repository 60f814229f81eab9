"""LMS2xx framer, CRC and reply decoder against the real LMS200 bytes in tests/data/sick/."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import lms2xx as L
from drivers.scan import BeamReason, Scan

DATA = Path(__file__).parent / "data" / "sick"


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
    scan = L.decode_reply(tg, 12.5)
    assert isinstance(scan, Scan)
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
    records, rejects = L.decode_stream(read("lms2xx_atlas_b0_stream50.bin"))
    assert [r["type"] for r in records] == ["scan"] * 50
    assert all(r["n_beams"] == 361 and len(r["ranges"]) == 361 for r in records)
    assert rejects == {}
    # error codes are not distances: every null has a non-zero reason, every number reason 0
    for r in records:
        for rng, why in zip(r["ranges"], r["reasons"], strict=True):
            assert (rng is None) == (why != BeamReason.VALID)
            assert rng is None or 0.0 <= rng < 8.183


def test_error_codes_become_reasons_not_ranges() -> None:
    codes = np.array([8191, 8190, 8189, 8187, 8186, 8183, 8184, 100, 100 | 0x2000], np.uint16)
    ranges, reasons, flags = L.decode_values(codes, L.Unit.MM)
    assert np.isnan(ranges[:7]).all()
    assert reasons.tolist() == [1, 2, 3, 4, 5, 6, 7, 0, 0]
    assert ranges[7] == pytest.approx(0.1) and ranges[8] == pytest.approx(0.1)
    assert flags.tolist()[-1] == 1


@pytest.mark.parametrize("i", [0, 1, 2])
def test_corrupt_buffers_give_no_scan_and_count_crc(i: int) -> None:
    records, rejects = L.decode_stream(read(f"lms2xx_atlas_corrupt_{i}.bin"))
    assert not [r for r in records if r["type"] == "scan"]
    assert rejects["crc"] >= 1
    # the type reply embedded in the cut-short scan is CRC-valid and is found by the resync
    assert [r["type"] for r in records] == ["type_reply"]


def test_resync_after_a_cut_frame_in_a_stream() -> None:
    frames = read("lms2xx_atlas_b0_stream50.bin")
    cut = frames[: 732 + 300] + frames[2 * 732 :]  # frame 2 cut after 300 bytes
    records, rejects = L.decode_stream(cut)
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


def test_expire_recovers_a_reply_swallowed_by_a_cut_frame() -> None:
    scan = read("lms2xx_atlas_b0_single.bin")
    a0 = read("lms2xx_atlas_reply_a0.bin")
    f = L.Framer()
    assert f.feed(scan[:400] + b"\x06" + a0) == []  # still waiting for the scan's 732 bytes
    out = f.expire()
    assert [type(e) for e in out] == [L.Telegram] and out[0].cmd == 0xA0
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
    records, rejects = L.decode_stream(data)
    assert all(isinstance(v, int) and v > 0 for v in rejects.values())
    for r in records:
        assert r["type"] in {"ack", "nak"} or isinstance(r, dict)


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
    records, rejects = L.decode_stream(bytes(frame))
    assert [r for r in records if r["type"] not in ("ack", "nak")] == []
    assert sum(rejects.values()) >= 1


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=200), st.binary(max_size=200))
def test_real_scan_found_between_random_bytes(pre: bytes, post: bytes) -> None:
    scan = read("lms2xx_atlas_b0_single.bin")
    records, _ = L.decode_stream(pre + scan + post)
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
    records, rejects = L.decode_stream(frame)
    assert len(records) + sum(rejects.values()) >= 1
    json.dumps(records, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(sorted(L.VARIANT_BY_COUNT)),
    st.binary(min_size=802, max_size=802),
    st.integers(0, 2),
)
def test_random_scan_values_decode_to_valid_or_reasoned_beams(n: int, raw: bytes, unit: int):
    data = bytes([n & 0xFF, (n >> 8) | (unit << 6)]) + raw[: 2 * n]
    scan = L.decode_reply(L.Telegram(L.REPLY_ADDR, 0xB0, data, 0x10, b""), 0.0)
    assert isinstance(scan, Scan) and scan.n_beams == n
    assert (np.isnan(scan.ranges) == (scan.reasons != 0)).all()
    assert np.nanmax(scan.ranges, initial=0.0) < 819.1
