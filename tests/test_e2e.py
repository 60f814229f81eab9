"""End-to-end protection: CRC-8 SAE J1850 over data ID + payload, alive counter checks."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.protocols import e2e
from augv.core.protocols.e2e import CheckState, E2EParams, Verdict

DATA_ID = 0x1200
PARAMS = E2EParams(max_delta=2, frozen_after=3, sync_frames=3)
SYNCED = PARAMS.sync_frames + 1  # in_sequence of a receiver that has been following the stream


def synced(counter: int) -> CheckState:
    return CheckState(counter=counter, same_count=1, in_sequence=SYNCED)


def frame(counter: int, payload: bytes = bytes(range(1, 7)), data_id: int = DATA_ID) -> bytes:
    raw = bytes((0, counter & 0x0F)) + payload
    return e2e.protect(raw, data_id)


@pytest.mark.parametrize(
    ("data", "crc"),
    [
        # AUTOSAR SWS CRC Library, Crc_CalculateCRC8 check values, and the catalogue check.
        (bytes(4), 0x59),
        (bytes((0xF2, 0x01, 0x83)), 0x37),
        (bytes((0x0F, 0xAA, 0x00, 0x55)), 0x79),
        (bytes((0x00, 0xFF, 0x55, 0x11)), 0xB8),
        (bytes((0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF)), 0xCB),
        (bytes((0x92, 0x6B, 0x55)), 0x8C),
        (bytes((0xFF,) * 4), 0x74),
        (b"123456789", 0x4B),
    ],
)
def test_crc8_j1850_check_values(data: bytes, crc: int) -> None:
    assert e2e.crc8_j1850(data) == crc


def test_crc_covers_data_id_low_byte_first() -> None:
    f = frame(5)
    assert f[0] == e2e.crc8_j1850(bytes((0x00, 0x12)) + f[1:])
    assert f[0] != e2e.crc8_j1850(bytes((0x12, 0x00)) + f[1:])


def test_every_single_bit_flip_is_detected() -> None:
    """All 64 bit positions, for frames of every counter value and several payloads."""
    for counter in range(16):
        for payload in (bytes(6), bytes((0xFF,) * 6), bytes(range(10, 16))):
            good = frame(counter, payload)
            state = synced((counter - 1) % 16)
            assert e2e.check(good, DATA_ID, state, PARAMS)[0] is Verdict.OK
            for bit in range(64):
                bad = bytearray(good)
                bad[bit // 8] ^= 1 << (bit % 8)
                verdict, after = e2e.check(bytes(bad), DATA_ID, state, PARAMS)
                assert verdict is Verdict.CRC_ERROR, (counter, payload.hex(), bit)
                assert after == state, "a corrupt frame must not move the reference counter"


@pytest.mark.parametrize("payload", [bytes(6), bytes((0xFF,) * 6), bytes(range(10, 16))])
def test_every_double_bit_flip_is_detected(payload: bytes) -> None:
    """All 2016 pairs of bit positions in the 64-bit frame (CRC included). Triple flips are not
    all detected (198 of 41664 patterns pass this CRC), which is why a frame also needs a valid
    counter step before it is acted on."""
    good = frame(5, payload)
    for a, b in itertools.combinations(range(64), 2):
        bad = bytearray(good)
        bad[a // 8] ^= 1 << (a % 8)
        bad[b // 8] ^= 1 << (b % 8)
        assert e2e.check(bytes(bad), DATA_ID, CheckState(), PARAMS)[0] is Verdict.CRC_ERROR, (a, b)


def test_wrong_data_id_is_detected_for_every_other_id() -> None:
    """A frame of another message (masquerade) fails: no other data ID gives the same CRC for
    more than a handful of IDs, and the message's neighbours and the other defaults never."""
    good = frame(3)
    same = [i for i in range(0x10000) if i != DATA_ID and e2e.frame_crc(i, good) == good[0]]
    # 8-bit CRC: about 1 in 256 of the 65535 other IDs collide for one given frame...
    assert len(same) < 400
    # ...but none of the IDs that are actually on this bus, nor single-bit neighbours of ours.
    for other in (0x1180, 0x1300, *(DATA_ID ^ (1 << b) for b in range(16))):
        assert e2e.check(good, other, synced(2), PARAMS)[0] is Verdict.CRC_ERROR


def test_counter_sequence_verdicts() -> None:
    s = CheckState()
    v, s = e2e.check(frame(11), DATA_ID, s, PARAMS)
    assert v is Verdict.INITIAL and not v.accepted
    for c in (12, 13, 14):
        v, s = e2e.check(frame(c), DATA_ID, s, PARAMS)
        assert v is Verdict.SYNCING and not v.accepted, "trusted only after sync_frames"
    v, s = e2e.check(frame(15), DATA_ID, s, PARAMS)
    assert v is Verdict.OK
    v, s = e2e.check(frame(0), DATA_ID, s, PARAMS)
    assert v is Verdict.OK, "wrap 15 -> 0 is a step of one"
    v, s = e2e.check(frame(2), DATA_ID, s, PARAMS)
    assert v is Verdict.OK_SOME_LOST and v.accepted, "one lost frame is tolerated, counted"
    v, s = e2e.check(frame(5), DATA_ID, s, PARAMS)
    assert v is Verdict.WRONG_SEQUENCE and not v.accepted
    for c in (6, 7, 8):
        v, s = e2e.check(frame(c), DATA_ID, s, PARAMS)
        assert v is Verdict.SYNCING and not v.accepted
    v, s = e2e.check(frame(9), DATA_ID, s, PARAMS)
    assert v is Verdict.OK, "the stream re-synchronises after a wrong sequence"


@pytest.mark.parametrize("ring", [2, 3, 4])
def test_a_sender_replaying_a_ring_of_old_frames_is_never_accepted(ring: int) -> None:
    s = CheckState()
    frames = [frame(c) for c in range(5, 5 + ring)]
    verdicts = []
    for i in range(20 * ring):
        v, s = e2e.check(frames[i % ring], DATA_ID, s, PARAMS)
        verdicts.append(v)
    assert not any(v.accepted for v in verdicts)
    assert Verdict.WRONG_SEQUENCE in verdicts


def test_repeated_then_frozen_never_recovers() -> None:
    s = CheckState()
    _, s = e2e.check(frame(7), DATA_ID, s, PARAMS)
    _, s = e2e.check(frame(8), DATA_ID, s, PARAMS)
    verdicts = []
    for _ in range(40):
        v, s = e2e.check(frame(8), DATA_ID, s, PARAMS)
        verdicts.append(v)
    assert verdicts[0] is Verdict.REPEATED
    assert set(verdicts[1:]) == {Verdict.FROZEN}
    assert not e2e.check(frame(9), DATA_ID, s, PARAMS)[0].accepted


def test_max_delta_one_rejects_any_loss() -> None:
    strict = E2EParams(max_delta=1)
    assert e2e.check(frame(5), DATA_ID, synced(3), strict)[0] is Verdict.WRONG_SEQUENCE


@settings(max_examples=300, deadline=None)
@given(prev=st.integers(0, 15), new=st.integers(0, 15))
def test_counter_verdict_depends_only_on_the_step(prev: int, new: int) -> None:
    v, after = e2e.check(frame(new), DATA_ID, synced(prev), PARAMS)
    delta = (new - prev) % 16
    expected = {0: Verdict.REPEATED, 1: Verdict.OK, 2: Verdict.OK_SOME_LOST}.get(
        delta, Verdict.WRONG_SEQUENCE
    )
    assert v is expected
    assert after.counter == new


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=16))
def test_check_never_raises_on_arbitrary_bytes(data: bytes) -> None:
    v, _ = e2e.check(data, DATA_ID, synced(1), PARAMS)
    if len(data) != 8:
        assert v is Verdict.WRONG_LENGTH


def test_params_are_checked() -> None:
    with pytest.raises(ValueError):
        E2EParams(max_delta=0)
    with pytest.raises(ValueError):
        E2EParams(frozen_after=1)
    with pytest.raises(ValueError):
        E2EParams(sync_frames=0)
