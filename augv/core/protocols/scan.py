"""The laser scan message both SICK families produce, in the scanner frame.

Angles are radians in the scanner frame as REP-103: 0 = the scanner's forward axis (x),
positive counter-clockwise (to the left) seen from above. Ranges are metres; a beam without a
valid return has NaN in ``ranges`` and its reason in ``reasons`` (never a fake distance). Its
record in ``augv decode`` is :func:`augv.core.protocols.records.scan_record`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class BeamReason(enum.IntEnum):
    """Why a beam has no range (``VALID`` when it has one)."""

    VALID = 0
    NO_RETURN = 1  # LMS2xx 8191; CoLa value 0
    DAZZLE = 2  # LMS2xx 8190
    OVERFLOW = 3  # LMS2xx 8189: operation overflow
    LOW_SNR = 4  # LMS2xx 8187: signal-to-noise ratio too small
    READ_ERROR = 5  # LMS2xx 8186: error reading channel
    MAX_EXCEEDED = 6  # LMS2xx 8183: measured value above the maximum
    OTHER_CODE = 7  # any other LMS2xx code >= 8183 (8184, 8185, 8188)
    # a decoded range beyond what the device family can measure: a corrupt value, unit or
    # scale, not a distance (and not "nothing there" either)
    IMPLAUSIBLE = 8


@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One complete scan. Arrays have one entry per beam, in increasing angle order."""

    source: str  # "lms2xx", "cola-a" or "cola-b"
    host_time: float  # time.monotonic() when the telegram was received (given by the caller)
    angles: np.ndarray  # float64, rad, scanner frame
    ranges: np.ndarray  # float64, m, NaN where reasons != VALID
    reasons: np.ndarray  # uint8, BeamReason per beam
    intensities: np.ndarray | None = None  # float64, device units (CoLa RSSI channel)
    beam_flags: np.ndarray | None = None  # uint8, LMS2xx bits 13-15 of each value
    status: int = 0  # device status (LMS2xx status byte; CoLa the two status bytes as u16)
    scan_counter: int | None = None
    telegram_counter: int | None = None
    device_time_us: int | None = None  # CoLa time since start-up (u32, wraps every 71.6 min)
    transmit_time_us: int | None = None  # CoLa time of transmission (u32)
    scan_frequency_hz: float | None = None
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def n_beams(self) -> int:
        return int(self.angles.shape[0])


class CounterUnwrapper:
    """Turn a wrapping unsigned counter (u16 telegram counter, u32 µs clock) into a monotonic
    int: a step back by more than half the range is a wrap, a smaller one a genuine jump back
    (a device reset), which restarts the unwrapped count at the new raw value."""

    def __init__(self, bits: int) -> None:
        self._modulus = 1 << bits
        self._last_raw: int | None = None
        self._offset = 0
        self.wraps = 0
        self.resets = 0

    def update(self, raw: int) -> int:
        raw %= self._modulus
        if self._last_raw is not None:
            delta = (raw - self._last_raw) % self._modulus
            if delta < self._modulus // 2:
                if raw < self._last_raw:
                    self._offset += self._modulus
                    self.wraps += 1
            else:
                # a large step back: the device restarted its counter
                self._offset = 0
                self.resets += 1
        self._last_raw = raw
        return self._offset + raw
