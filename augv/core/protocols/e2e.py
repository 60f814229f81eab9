"""End-to-end protection of CAN frames: CRC-8 over a data ID and the payload, 4-bit alive counter.

The layout follows the AUTOSAR E2E idea (profile 11 style) for 8-byte classic frames:

- byte 0 is the CRC: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF, not reflected) over
  the 16-bit data ID (low byte, then high byte) followed by bytes 1..7. The data ID is never on
  the bus; a frame of another message (masquerade) or of another sender fails the CRC.
- the low nibble of byte 1 is the alive counter, advanced by 1 (mod 16) with every frame sent.

The receiver check is a pure function over an immutable state: bytes, data ID and the previous
state in; a verdict and the next state out. Only ``OK`` and ``OK_SOME_LOST`` frames may be acted
on. ``INITIAL`` and ``WRONG_SEQUENCE`` re-synchronise the counter but are not acted on, and after
a re-synchronisation the next ``sync_frames`` in-sequence frames are ``SYNCING``, not acted on
either: a sender stuck replaying a short ring of old frames (A, B, A, B, ...) jumps back at every
turn of the ring and so is never accepted, whatever the ring's length up to ``sync_frames + 1``.
A repeated counter never re-synchronises, so a stuck sender stays rejected however long it
repeats itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

FRAME_LENGTH = 8
COUNTER_MODULO = 16


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE_J1850 = _make_table(0x1D)


def crc8_j1850(data: bytes, start: int = 0xFF) -> int:
    """CRC-8 SAE J1850 (AUTOSAR ``Crc_CalculateCRC8``): ``crc8_j1850(b"123456789") == 0x4B``."""
    crc = start
    for byte in data:
        crc = _TABLE_J1850[crc ^ byte]
    return crc ^ 0xFF


def frame_crc(data_id: int, frame: bytes) -> int:
    """The CRC byte that ``frame`` (byte 0 ignored) must carry under ``data_id``."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"data ID {data_id!r} is not a 16-bit value")
    return crc8_j1850(bytes((data_id & 0xFF, data_id >> 8)) + bytes(frame[1:]))


def counter_of(frame: bytes) -> int:
    return frame[1] & 0x0F


def next_counter(counter: int) -> int:
    return (counter + 1) % COUNTER_MODULO


def protect(frame: bytes, data_id: int) -> bytes:
    """``frame`` with its CRC byte set; the counter must already be in byte 1."""
    if len(frame) != FRAME_LENGTH:
        raise ValueError(f"a protected frame has {FRAME_LENGTH} bytes, got {len(frame)}")
    return bytes((frame_crc(data_id, frame),)) + bytes(frame[1:])


class Verdict(StrEnum):
    OK = "ok"
    OK_SOME_LOST = "ok_some_lost"  # accepted; counter skipped by 2..max_delta
    INITIAL = "initial"  # first frame seen: counter taken as reference, not acted on
    SYNCING = "syncing"  # in sequence, but too soon after a re-synchronisation to be trusted
    WRONG_LENGTH = "wrong_length"
    CRC_ERROR = "crc_error"  # corruption, or a frame of another data ID (masquerade)
    REPEATED = "repeated"  # same counter as the last frame
    FROZEN = "frozen"  # the same counter for frozen_after frames or more: a stuck sender
    WRONG_SEQUENCE = "wrong_sequence"  # counter jumped by more than max_delta

    @property
    def accepted(self) -> bool:
        return self in (Verdict.OK, Verdict.OK_SOME_LOST)


@dataclass(frozen=True)
class E2EParams:
    max_delta: int = 2  # 1: no loss tolerated; 2: one lost frame accepted (counted)
    frozen_after: int = 3  # frames carrying the same counter before the sender counts as frozen
    sync_frames: int = 3  # in-sequence frames after a re-synchronisation before one is accepted

    def __post_init__(self) -> None:
        if not 1 <= self.sync_frames <= COUNTER_MODULO - 2:
            raise ValueError(f"sync_frames {self.sync_frames} outside 1..{COUNTER_MODULO - 2}")
        if not 1 <= self.max_delta <= COUNTER_MODULO - 2:
            raise ValueError(f"max_delta {self.max_delta} outside 1..{COUNTER_MODULO - 2}")
        if self.frozen_after < 2:
            raise ValueError(f"frozen_after {self.frozen_after} must be >= 2")


@dataclass(frozen=True)
class CheckState:
    counter: int | None = None  # reference counter; None before the first intact frame
    same_count: int = 0  # frames in a row that carried ``counter``
    in_sequence: int = 0  # in-sequence frames since the last re-synchronisation


def check(
    frame: bytes, data_id: int, state: CheckState, params: E2EParams
) -> tuple[Verdict, CheckState]:
    """Check one received frame; never raises on frame contents."""
    if len(frame) != FRAME_LENGTH:
        return Verdict.WRONG_LENGTH, state
    if frame[0] != frame_crc(data_id, frame):
        return Verdict.CRC_ERROR, state
    counter = counter_of(frame)
    if state.counter is None:
        return Verdict.INITIAL, CheckState(counter, 1, 0)
    delta = (counter - state.counter) % COUNTER_MODULO
    if delta == 0:
        same = state.same_count + 1
        verdict = Verdict.FROZEN if same >= params.frozen_after else Verdict.REPEATED
        return verdict, CheckState(counter, same, state.in_sequence)
    if delta > params.max_delta:
        return Verdict.WRONG_SEQUENCE, CheckState(counter, 1, 0)
    in_sequence = min(state.in_sequence + 1, params.sync_frames + 1)
    new_state = CheckState(counter, 1, in_sequence)
    if in_sequence <= params.sync_frames:
        return Verdict.SYNCING, new_state
    return (Verdict.OK if delta == 1 else Verdict.OK_SOME_LOST), new_state
