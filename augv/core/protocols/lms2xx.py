"""SICK LMS2xx serial protocol: CRC, telegram framer, request encoder, reply decoder.

Pure: bytes in, typed messages out; no I/O, no clock (the caller passes the host receive time).

Telegram: ``02 | addr | len lo | len hi | cmd | data | [status] | crc lo | crc hi``. The host
sends to address 0x00, the scanner replies from 0x80; ``len`` counts cmd..status; the CRC is
SICK's own (polynomial 0x8005 in a shifted byte-pair form) over STX..status, sent low byte first.
A single ``06`` is an ACK, ``15`` a NAK. The records of ``augv decode lms2xx`` are made in
:mod:`augv.core.protocols.records`.
"""

from __future__ import annotations

import enum
import math
import struct
from collections import Counter
from dataclasses import dataclass

import numpy as np

from augv.core.log import get_logger
from augv.core.protocols.scan import BeamReason, Scan

log = get_logger(__name__)

STX = 0x02
ACK = 0x06
NAK = 0x15
HOST_ADDR = 0x00
REPLY_ADDR = 0x80
MAX_TELEGRAM = 812  # the longest reply, STX to CRC
MAX_LEN = MAX_TELEGRAM - 6  # the largest sensible len field

# Commands (request codes); a reply's code is the request's + 0x80.
CMD_MODE = 0x20
CMD_GET_SCAN = 0x30
CMD_STATUS = 0x31
CMD_ERRORS = 0x32
CMD_TYPE = 0x3A
CMD_VARIANT = 0x3B
CMD_CONFIG_READ = 0x74
CMD_CONFIG_WRITE = 0x77

MODE_INSTALLATION = 0x00
MODE_STREAM_ALL = 0x24
MODE_POLLING = 0x25
MODE_BAUD = {38400: 0x40, 19200: 0x41, 9600: 0x42, 500000: 0x48}
BAUD_OF_MODE = {v: k for k, v in MODE_BAUD.items()}
INSTALLATION_PASSWORD = b"SICK_LMS"
CONFIG_BLOCK_LEN = 34  # the 0x74/0x77 configuration block (0xF4 reply data)
CONFIG_AVAILABILITY_INDEX = 4  # availability flags, after blanking u16 and two thresholds
CONFIG_MODE_INDEX = 5  # measuring mode byte, after the availability
CONFIG_UNIT_INDEX = 6  # unit byte, after the mode: 0 cm, 1 mm
AVAILABILITY_REALTIME_INDICES = 0x02
"""Availability flag: every measured-values telegram carries a real-time scan index (one byte
after the values; sicktoolbox's SickLMS2xx reads it the same way)."""
CMD_INCORRECT = 0x92
"""The scanner's reply to a command it does not know or does not accept (gearbox:
RESP_INCORRECT_COMMAND); its data is the refused command."""

# (angular field deg, resolution in 1/100 deg) by the number of values of a full scan; the
# count alone tells the variant apart because no two variants share one.
VARIANT_BY_COUNT: dict[int, tuple[int, int]] = {
    101: (100, 100),
    201: (100, 50),
    401: (100, 25),
    181: (180, 100),
    361: (180, 50),
}
VARIANTS = {(a, r) for a, r in VARIANT_BY_COUNT.values()}

# Measuring modes (byte 5 of the 0x74/0xF4 configuration block) and how many low bits of a
# value carry the range in each; the bits above are field/reflector flags. The real LMS200 at
# hand runs mode 4 (16 m, fields A and B): its values run smoothly past 8191 and its error
# codes are 16379, 16381, 16383, so "range = v & 0x1FFF" holds only for modes 0-2.
MODE_8M_FA_FB_DAZZLE = 0x00
MODE_8M_REFLECTOR = 0x01
MODE_8M_FA_FB_FC = 0x02
MODE_16M_REFLECTOR = 0x03
MODE_16M_FA_FB = 0x04
MODE_32M_REFLECTOR = 0x05
MODE_32M_FA = 0x06
RANGE_BITS_OF_MODE: dict[int, int] = {0: 13, 1: 13, 2: 13, 3: 14, 4: 14, 5: 15, 6: 15}
# 0x0F (32 m immediate, no flags) and 0x3F (reflectivity instead of range) are not decoded:
# their scans are rejected ("mode") rather than guessed at.
DEFAULT_MEASURING_MODE = MODE_16M_FA_FB  # what the shared real recordings were taken in

MAX_RANGE_M = 80.0
"""The longest range the family is specified for (LMS200/211/221/291: 80 m, in centimetre units).
The 16 m and 32 m modes are 16 and 32 m in millimetres; in centimetres their wider values could
name 160 m and 320 m, which no LMS2xx measures."""

# The error codes sit at the top of the range field: max - k for the k below (8 m: 8191 no
# return ... 8183 above the maximum; 16 m: 16383 ... 16375; 32 m: 32767 ... 32759).
N_ERROR_CODES = 9
_REASON_OF_OFFSET = {
    0: BeamReason.NO_RETURN,
    1: BeamReason.DAZZLE,
    2: BeamReason.OVERFLOW,
    4: BeamReason.LOW_SNR,
    5: BeamReason.READ_ERROR,
    8: BeamReason.MAX_EXCEEDED,
}
# lookup by code - first error code, for the 9 codes of any width
_REASON_TABLE = np.array(
    [
        int(_REASON_OF_OFFSET.get(N_ERROR_CODES - 1 - k, BeamReason.OTHER_CODE))
        for k in range(N_ERROR_CODES)
    ],
    np.uint8,
)


def range_bits(measuring_mode: int) -> int | None:
    """Bits of range in a value for ``measuring_mode``, or None for a mode not decoded."""
    return RANGE_BITS_OF_MODE.get(measuring_mode)


def first_error_code(bits: int) -> int:
    """The lowest value that is an error code rather than a range (8183 for 13 bits)."""
    return (1 << bits) - N_ERROR_CODES


def _largest_value(unit: int, bits: int) -> int:
    """The largest raw value that is a real range: below the error codes, and no further than
    :data:`MAX_RANGE_M` in ``unit``."""
    return min(first_error_code(bits) - 1, round(MAX_RANGE_M / _SCALE_OF_CODE[unit]))


def max_range_m(unit: int, measuring_mode: int) -> float | None:
    """The largest real range of a value in ``unit`` read in ``measuring_mode``: the largest
    value below the error codes, and no more than the family's :data:`MAX_RANGE_M` (None for a
    mode or unit not decoded). 8.182 m, 16.374 m, 32.758 m in millimetres; 80 m in centimetres
    whatever the mode."""
    bits = range_bits(measuring_mode)
    if bits is None or unit not in _SCALE_OF_CODE:
        return None
    return _largest_value(unit, bits) * _SCALE_OF_CODE[unit]


# --- the status byte ------------------------------------------------------------------------

STATUS_GENERAL_MASK = 0x07
STATUS_RESTART = 0x20
STATUS_POLLUTION = 0x80
_GENERAL = {0: "ok", 1: "info", 2: "warning", 3: "error", 4: "fatal error"}


def status_meaning(status: int) -> tuple[str, str]:
    """(level, meaning) of the status byte that ends every reply and scan: bits 0-2 the
    general status (0 ok, 1 info, 2 warning, 3 error, 4 fatal error, as gearbox's
    gbxsickacfr reads them), bit 7 pollution. Bits 3-4 are type-specific (the real LMS200
    sets 0x10 on every reply) and bit 5 marks a restart: neither is judged. Level ``fault``
    for an error or fatal error (or an undefined general status 5-7), ``warning`` for a
    warning or pollution, else ``ok``."""
    general = status & STATUS_GENERAL_MASK
    words = [_GENERAL.get(general, f"undefined general status {general}")]
    if status & STATUS_POLLUTION:
        words.append("pollution")
    if status & STATUS_RESTART:
        words.append("restart")
    meaning = ", ".join(words)
    if general >= 3:
        return "fault", meaning
    if general == 2 or status & STATUS_POLLUTION:
        return "warning", meaning
    return "ok", meaning


LMS_FAST_MODELS = ("LMS211;S14", "LMS221;S14", "LMS291;S14")
"""The LMS-Fast units: they refuse the variant command 0x3B (sicktoolbox's SetSickVariant
refuses them before asking)."""


def supports_variant(type_text: str) -> bool:
    """False for the models that refuse 0x3B (:data:`LMS_FAST_MODELS`)."""
    return not any(m in type_text for m in LMS_FAST_MODELS)


# --- CRC -----------------------------------------------------------------------------------


def crc_reference(data: bytes | bytearray | memoryview) -> int:
    """SICK's CRC as the manual writes it, byte by byte (the readable reference)."""
    crc = 0
    prev = 0
    for b in bytes(data):
        crc = (((crc & 0x7FFF) << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1) & 0xFFFF
        crc ^= b | (prev << 8)
        prev = b
    return crc


def _shift_tables(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The CRC step is linear over GF(2): crc_n = XOR_i M^(n-1-i) (d_i | d_(i-1) << 8), with M
    the one-bit shift-and-reduce. LO[j][b] = M^j(b), HI[j][b] = M^j(b << 8)."""
    basis = np.zeros((n, 16), np.uint16)
    vecs = np.array([1 << k for k in range(16)], np.uint32)
    for j in range(n):
        basis[j] = vecs
        top = (vecs & 0x8000) != 0
        vecs = np.where(top, ((vecs & 0x7FFF) << 1) ^ 0x8005, (vecs << 1) & 0xFFFF)
    bits = ((np.arange(256)[:, None] >> np.arange(8)[None, :]) & 1).astype(bool)  # (256, 8)
    lo = np.zeros((n, 256), np.uint16)
    hi = np.zeros((n, 256), np.uint16)
    for k in range(8):
        lo ^= np.where(bits[None, :, k], basis[:, k, None], 0).astype(np.uint16)
        hi ^= np.where(bits[None, :, k], basis[:, k + 8, None], 0).astype(np.uint16)
    return lo, hi


_LO, _HI = (t.ravel() for t in _shift_tables(MAX_TELEGRAM))  # flat: row j at j * 256
# the row offset of each byte: the last n of these for n bytes (byte i's row is n-1-i)
_ROWS = np.arange(MAX_TELEGRAM - 1, -1, -1) * 256


def crc(data: bytes | bytearray | memoryview) -> int:
    """SICK's CRC, vectorised with numpy (same result as :func:`crc_reference`): byte i of n
    looks up row n-1-i of the tables, flat."""
    n = len(data)
    if n == 0:
        return 0
    if n > MAX_TELEGRAM:
        return crc_reference(data)
    rows = _ROWS[MAX_TELEGRAM - n :]
    d = np.frombuffer(data, np.uint8)
    acc = np.bitwise_xor.reduce(_LO.take(rows + d))
    if n > 1:
        acc ^= np.bitwise_xor.reduce(_HI.take(rows[1:] + d[:-1]))
    return int(acc)


# --- requests ------------------------------------------------------------------------------


def encode(cmd: int, data: bytes = b"", addr: int = HOST_ADDR, status: int | None = None) -> bytes:
    """One telegram. Requests (to 0x00) carry no status byte; replies (from 0x80) carry one."""
    body = bytes([cmd]) + data + (b"" if status is None else bytes([status]))
    head = bytes([STX, addr]) + struct.pack("<H", len(body))
    frame = head + body
    return frame + struct.pack("<H", crc(frame))


def request_mode(mode: int, password: bytes = b"") -> bytes:
    return encode(CMD_MODE, bytes([mode]) + password)


def request_installation_mode(password: bytes = INSTALLATION_PASSWORD) -> bytes:
    return request_mode(MODE_INSTALLATION, password)


def request_baud(baud: int) -> bytes:
    return request_mode(MODE_BAUD[baud])


def request_stream() -> bytes:
    return request_mode(MODE_STREAM_ALL)


def request_stop_stream() -> bytes:
    return request_mode(MODE_POLLING)


def request_one_scan() -> bytes:
    return encode(CMD_GET_SCAN, b"\x01")


def request_type() -> bytes:
    return encode(CMD_TYPE)


def request_variant(angle_deg: int, resolution_cdeg: int) -> bytes:
    if (angle_deg, resolution_cdeg) not in VARIANTS:
        raise ValueError(f"no LMS2xx variant {angle_deg} deg at {resolution_cdeg / 100} deg")
    return encode(CMD_VARIANT, struct.pack("<HH", angle_deg, resolution_cdeg))


# --- framer --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Telegram:
    addr: int
    cmd: int
    data: bytes  # between cmd and status (replies) or CRC (requests)
    status: int | None
    raw: bytes


class Ack:
    """A single ACK byte (the request was accepted)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "Ack()"


class Nak:
    """A single NAK byte (the request's CRC was bad: wait >= 30 ms and send it again)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "Nak()"


ACK_EVENT = Ack()
NAK_EVENT = Nak()
FramerEvent = Telegram | Ack | Nak


class Framer:
    """Incremental telegram framer with resynchronisation.

    ``feed(bytes)`` returns the complete events found so far. A candidate telegram is STX +
    expected address + a plausible length; it becomes a :class:`Telegram` only if its CRC
    matches. On a bad CRC the framer drops one byte and hunts again from there, so a reply
    embedded in a cut-short scan is still found. :meth:`expire` gives up on a pending partial
    telegram (the caller saw the line go quiet), which a host command sent during streaming
    causes. ``rejects`` counts by reason: crc, length, address, garbage, truncated.

    ACK/NAK while hunting (after garbage or a reject, e.g. noise at a wrong baud rate that
    happens to contain 06): a 06/15 byte counts as garbage unless it is proven by what follows
    it: a CRC-valid telegram right after it, or the line going quiet right after it
    (:meth:`expire`; a NAK, or an ACK before a slow reply). That is exactly the shape of the
    scanner's answer to a command that cut a streamed scan short: ``[cut scan] 06 [reply]``.
    :meth:`expect_answer` (called by the driver right after writing a request) ends the hunt,
    so the scanner's next byte is taken as the answer it is.
    """

    def __init__(self, addr: int = REPLY_ADDR, has_status: bool | None = None) -> None:
        self.addr = addr
        self.has_status = (addr == REPLY_ADDR) if has_status is None else has_status
        self._buf = bytearray()
        self._hunting = False
        self._held: Ack | Nak | None = None  # a 06/15 seen while hunting, not yet proven
        self.rejects: Counter[str] = Counter()
        self.telegrams = 0

    @property
    def pending(self) -> int:
        return len(self._buf)

    def _reject(self, reason: str, n: int = 1) -> None:
        self.rejects[reason] += n
        self._hunting = True
        self._drop_held()

    def _drop_held(self) -> None:
        if self._held is not None:
            self.rejects["garbage"] += 1
            self._held = None

    def expect_answer(self) -> None:
        """A request has just been written: the scanner's next 06/15 is its ACK/NAK."""
        self._drop_held()
        self._hunting = False

    def feed(self, data: bytes | bytearray) -> list[FramerEvent]:
        self._buf += data
        return self._scan()

    def expire(self) -> list[FramerEvent]:
        """The line went quiet with a partial telegram pending: reject it and rescan its bytes.
        A 06/15 that is the last byte before the quiet is reported (an ACK before a slow reply,
        or a NAK, which has nothing after it)."""
        if not self._buf and self._held is None:
            return []
        if self._buf and self._buf[0] == STX:
            self._reject("truncated")
            del self._buf[0]
        out = self._scan()
        if self._held is not None and not self._buf:
            out.append(self._held)
            self._held = None
        elif len(self._buf) == 1 and self._buf[0] in (ACK, NAK):
            out.append(ACK_EVENT if self._buf[0] == ACK else NAK_EVENT)
            self._buf.clear()
        # what is left cannot complete either: count it
        if self._buf:
            self._reject("truncated")
            self._buf.clear()
        self._drop_held()
        return out

    def _scan(self) -> list[FramerEvent]:
        out: list[FramerEvent] = []
        buf = self._buf
        while buf:
            b0 = buf[0]
            if b0 != STX:
                if b0 in (ACK, NAK):
                    ev = ACK_EVENT if b0 == ACK else NAK_EVENT
                    if not self._hunting:
                        out.append(ev)
                        del buf[0]
                        continue
                    if len(buf) == 1:
                        break  # proven (or not) by what comes next
                    if buf[1] == STX:
                        self._drop_held()
                        self._held = ev  # reported if the telegram after it is valid
                        del buf[0]
                        continue
                # skip to the next STX in one step
                self._drop_held()
                nxt = buf.find(STX)
                n = len(buf) if nxt < 0 else nxt
                if n > 1 and buf[n - 1] in (ACK, NAK):
                    n -= 1  # a 06/15 right before an STX or the end: it may yet be proven
                self.rejects["garbage"] += n
                self._hunting = True
                del buf[:n]
                continue
            if len(buf) < 2:
                break
            if buf[1] != self.addr:
                self._reject("address")
                del buf[0]
                continue
            if len(buf) < 4:
                break
            length = buf[2] | (buf[3] << 8)
            if length < (2 if self.has_status else 1) or length > MAX_LEN:
                self._reject("length")
                del buf[0]
                continue
            total = 4 + length + 2
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            if crc(memoryview(frame)[:-2]) != (frame[-2] | (frame[-1] << 8)):
                self._reject("crc")
                del buf[0]
                continue
            del buf[:total]
            self._hunting = False
            if self._held is not None:
                out.append(self._held)
                self._held = None
            self.telegrams += 1
            if self.has_status:
                tg = Telegram(self.addr, frame[4], frame[5:-3], frame[-3], frame)
            else:
                tg = Telegram(self.addr, frame[4], frame[5:-2], None, frame)
            out.append(tg)
        return out


# --- replies -------------------------------------------------------------------------------


class Unit(enum.IntEnum):
    CM = 0
    MM = 1
    DM = 2


@dataclass(frozen=True, slots=True)
class ModeReply:
    """0xA0: the answer to a mode change; ``ok`` when the scanner accepted it."""

    result: int  # 0 = success, 1 = wrong password, 2 = failure (e.g. baud not supported)
    status: int

    @property
    def ok(self) -> bool:
        return self.result == 0


@dataclass(frozen=True, slots=True)
class StatusReply:
    """0xB1: the status block; only the version string is interpreted."""

    version: str
    data: bytes
    status: int


@dataclass(frozen=True, slots=True)
class TypeReply:
    """0xBA: the device type string, e.g. ``LMS200;S18063;V02.19``."""

    text: str
    status: int


@dataclass(frozen=True, slots=True)
class VariantReply:
    """0xBB: the answer to a variant change."""

    ok: bool
    angle_deg: int
    resolution_cdeg: int
    status: int


@dataclass(frozen=True, slots=True)
class ConfigReply:
    """0xF4 (configuration read) or 0xF7 (configuration written, ``ok`` its result byte): the
    34-byte block; only what configuration needs is interpreted."""

    block: bytes
    unit: int  # Unit value, or another code the decoder does not know
    measuring_mode: int
    ok: bool | None  # None for 0xF4
    status: int

    @property
    def availability(self) -> int:
        """The availability flags (:data:`AVAILABILITY_REALTIME_INDICES` among them)."""
        return self.block[CONFIG_AVAILABILITY_INDEX]

    @property
    def realtime_indices(self) -> bool:
        """Scans carry a real-time index byte after their values."""
        return bool(self.availability & AVAILABILITY_REALTIME_INDICES)


@dataclass(frozen=True, slots=True)
class OtherReply:
    """A valid telegram this decoder does not interpret (0xB2 errors, 0xF4/0xF7 config...)."""

    cmd: int
    data: bytes
    status: int | None


@dataclass(frozen=True, slots=True)
class Rejected:
    """A CRC-valid telegram whose contents do not make sense (counted by ``reason``)."""

    reason: str
    cmd: int


Reply = (
    Scan | ModeReply | StatusReply | TypeReply | VariantReply | ConfigReply | OtherReply | Rejected
)


def beam_angles(n: int) -> np.ndarray | None:
    """Beam angles (rad, scanner frame) of a full scan of ``n`` values, or None if no variant
    has ``n`` values. LMS2xx 0 deg (right) .. 180 deg (left) maps to -90 deg .. +90 deg; the
    100-degree field is the centred 40..140 deg."""
    v = VARIANT_BY_COUNT.get(n)
    if v is None:
        return None
    field_deg, res_cdeg = v
    first_deg = -field_deg / 2.0
    return np.deg2rad(first_deg + np.arange(n) * (res_cdeg / 100.0))


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)  # shared by every scan of that size: nobody may change it
    return a


_ANGLES = {n: _frozen(a) for n in VARIANT_BY_COUNT if (a := beam_angles(n)) is not None}
_SCALE = {Unit.CM: 0.01, Unit.MM: 0.001, Unit.DM: 0.1}
_UNITS = tuple(Unit)  # by code
_UNIT_NAMES = {u: u.name.lower() for u in Unit}
_SCALE_OF_CODE = {int(u): v for u, v in _SCALE.items()}
_LARGEST = {(u, b): _largest_value(u, b) for u in _SCALE_OF_CODE for b in (13, 14, 15)}


def decode_values(
    raw: np.ndarray, unit: Unit, measuring_mode: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw u16 values -> (ranges m with NaN, reasons u8, flags u8). The measuring mode says
    how many low bits are range (13, 14 or 15); the bits above are returned as ``flags``. A
    value beyond :func:`max_range_m` is no range (``IMPLAUSIBLE``). Raises ValueError for a
    mode that is not decoded (callers check :func:`range_bits`)."""
    bits = range_bits(measuring_mode)
    if bits is None:
        raise ValueError(f"LMS2xx measuring mode {measuring_mode:#x} is not decoded")
    rng = raw & ((1 << bits) - 1)
    flags = (raw >> bits).astype(np.uint8)
    first_error = first_error_code(bits)
    bad = rng >= first_error
    ranges = rng * _SCALE[unit]  # float64
    reasons = np.zeros(raw.shape[0], np.uint8)
    if bad.any():
        ranges[bad] = math.nan
        reasons[bad] = _REASON_TABLE[rng[bad] - first_error]
    largest = _LARGEST[unit, bits]
    if largest < first_error - 1:  # only where the unit reaches beyond the family (cm, dm)
        beyond = (rng > largest) & ~bad
        if beyond.any():
            ranges[beyond] = math.nan
            reasons[beyond] = BeamReason.IMPLAUSIBLE
    return ranges, reasons, flags


def decode_scan(
    tg: Telegram, host_time: float, measuring_mode: int, realtime_indices: bool | None = None
) -> Scan | Rejected:
    """0xB0 measured values: count word (bits 0-9 count, 11-12 partial-scan index, 14-15
    unit), n LE u16, [real-time index], status. ``measuring_mode`` is the scanner's (from its
    0xF4 reply); so is ``realtime_indices`` (its availability flag). None: a bare recording
    without the reply, the form is inferred from the length and the scan says so
    (``extra["realtime_index_inferred"]``)."""
    d = tg.data
    if len(d) < 2:
        return Rejected("short", tg.cmd)
    bits = range_bits(measuring_mode)
    if bits is None:
        return Rejected("mode", tg.cmd)
    word = d[0] | (d[1] << 8)
    n = word & 0x3FF
    unit_code = word >> 14
    if unit_code > 2:
        return Rejected("unit", tg.cmd)
    if (word >> 11) & 0x3:
        # an interlaced part offset by 0.25/0.5/0.75 deg: the angles below would be wrong
        return Rejected("partial", tg.cmd)
    with_index = realtime_indices
    if with_index is None:
        with_index = len(d) == 3 + 2 * n
    if len(d) != 2 + 2 * n + int(with_index):
        return Rejected("count", tg.cmd)
    angles = _ANGLES.get(n)
    if angles is None:
        return Rejected("count", tg.cmd)
    raw = np.frombuffer(d, "<u2", count=n, offset=2)
    unit = _UNITS[unit_code]
    ranges, reasons, flags = decode_values(raw, unit, measuring_mode)
    extra: dict[str, object] = {
        "unit": _UNIT_NAMES[unit],
        "measuring_mode": measuring_mode,
        "range_bits": bits,
        "partial_bits": (word >> 10) & 0xF,
    }
    if with_index:
        extra["realtime_index"] = d[-1]
        if realtime_indices is None:
            extra["realtime_index_inferred"] = True
    return Scan(
        source="lms2xx",
        host_time=host_time,
        angles=angles,
        ranges=ranges,
        reasons=reasons,
        beam_flags=flags,
        status=tg.status or 0,
        extra=extra,
    )


def decode_reply(
    tg: Telegram,
    host_time: float,
    measuring_mode: int | None = None,
    realtime_indices: bool | None = None,
) -> Reply:
    """A CRC-valid reply telegram -> typed message. Never raises. A scan (0xB0) needs the
    scanner's ``measuring_mode``: without it, it is rejected ("mode") rather than guessed;
    ``realtime_indices`` as :func:`decode_scan`."""
    cmd, d, status = tg.cmd, tg.data, tg.status or 0
    if cmd == CMD_GET_SCAN + 0x80:
        if measuring_mode is None:
            return Rejected("mode", cmd)
        return decode_scan(tg, host_time, measuring_mode, realtime_indices)
    if cmd == CMD_MODE + 0x80:
        if len(d) != 1:
            return Rejected("short", cmd)
        return ModeReply(d[0], status)
    if cmd == CMD_STATUS + 0x80:
        return StatusReply(d[:7].decode("ascii", "replace").strip("\x00 "), d, status)
    if cmd == CMD_TYPE + 0x80:
        return TypeReply(d.decode("ascii", "replace").strip("\x00 "), status)
    if cmd == CMD_VARIANT + 0x80:
        if len(d) < 5:
            return Rejected("short", cmd)
        angle, res = struct.unpack_from("<HH", d, 1)
        return VariantReply(d[0] == 1, angle, res, status)
    if cmd in (CMD_CONFIG_READ + 0x80, CMD_CONFIG_WRITE + 0x80):
        ok = None
        if cmd == CMD_CONFIG_WRITE + 0x80:
            if not d:
                return Rejected("short", cmd)
            ok, d = d[0] == 1, d[1:]
        if len(d) != CONFIG_BLOCK_LEN:
            return Rejected("config_length", cmd)
        return ConfigReply(d, d[CONFIG_UNIT_INDEX], d[CONFIG_MODE_INDEX], ok, status)
    return OtherReply(cmd, d, tg.status)
