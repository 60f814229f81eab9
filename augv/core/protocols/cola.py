"""SICK CoLa A (ASCII) and CoLa B (binary) telegrams, the LMDscandata decoder and its encoder.

Pure: bytes in, typed messages out; no I/O, no clock (the caller passes the host receive time).

CoLa A: ``02 <ASCII tokens separated by single spaces> 03``, numbers in hex (or signed decimal
with a leading + or -). It has no checksum: a scan telegram is checked by its field count.
CoLa B: ``02 02 02 02 | u32 BE payload length | payload | XOR of the payload``; the payload
starts with the ASCII command type and name, then binary big-endian arguments. The records of
``augv decode cola-a|cola-b`` are made in :mod:`augv.core.protocols.records`.

Angles: LMDscandata's start angle is in 1/10000 deg, signed, in SICK's convention where 90 deg
is the scanner's forward direction and angles grow counter-clockwise (the LMS111 reports
-45..225 deg, a 270 deg field symmetric about 90 deg). The scanner-frame angle (REP-103, 0 =
forward, positive to the left) is therefore ``sick_deg - 90``.
"""

from __future__ import annotations

import math
import re
import struct
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from augv.core.log import get_logger
from augv.core.protocols.scan import BeamReason, Scan

log = get_logger(__name__)

STX = 0x02
ETX = 0x03
B_MAGIC = b"\x02\x02\x02\x02"
# The largest scan, 5 echoes x 1141 points with RSSI, is about 57 KB in CoLa A (<= 5 characters
# a value) and 23 KB in CoLa B: a frame beyond 64 KiB is garbage, not a scan.
MAX_PAYLOAD = 64 * 1024
FULL_CIRCLE = 3_600_000  # 360 deg in LMDscandata's 1/10000 deg
DIST_SCALES = (1.0, 2.0)
"""The scale factors SICK sends for a distance channel (2 where a u16 of mm would not reach the
scanner's range); its offset is 0. Anything else is a corrupt telegram (the one-byte XOR of
CoLa B lets a random corruption through once in 256): rejected ("scale")."""
MAX_RANGE_M = 80.0
"""The longest range of the scanners that send LMDscandata here (LMS5xx: 80 m; LMS1xx 20-50 m,
TiM 4-25 m). A range beyond it is no distance: an IMPLAUSIBLE beam."""

# SOPAS error codes carried by sFA.
SOPAS_ERRORS: dict[int, str] = {
    0: "no error",
    1: "access denied (log in first)",
    2: "unknown method index",
    3: "unknown variable index",
    4: "local condition failed",
    5: "invalid data",
    6: "unknown error",
    7: "buffer overflow",
    8: "buffer underflow",
    9: "unknown type",
    10: "variable write access denied",
    11: "unknown command for name server",
    12: "unknown CoLa command",
    13: "method server busy",
    14: "flex array out of bounds",
    15: "unknown event index",
    16: "CoLa A value overflow",
    17: "CoLa A invalid character",
    18: "OSAI no message",
    19: "OSAI no answer message",
    20: "internal error",
    21: "hub address corrupted",
    22: "hub address decoding",
    23: "hub address exceeded",
    24: "hub address blank expected",
    25: "asynchronous methods are suppressed",
    32: "complex arrays not supported",
}

# SetAccessMode levels and their well-known default passwords (hashes as SICK documents them).
ACCESS_AUTHORIZED_CLIENT = 0x03
PASSWORD_AUTHORIZED_CLIENT = 0xF4724744


# --- framing -------------------------------------------------------------------------------


class FramerA:
    """STX..ETX framer. Bytes outside a frame are garbage; an STX inside a frame means the
    previous frame was cut short (counted truncated) and a new one starts."""

    def __init__(self, max_len: int = MAX_PAYLOAD) -> None:
        self.max_len = max_len
        self._buf = bytearray()
        self._in_frame = False
        self.rejects: Counter[str] = Counter()

    def feed(self, data: bytes | bytearray) -> list[bytes]:
        out: list[bytes] = []
        buf = self._buf
        i = 0
        n = len(data)
        while i < n:
            if not self._in_frame:
                j = data.find(STX, i)
                if j < 0:
                    self.rejects["garbage"] += n - i
                    break
                if j > i:
                    self.rejects["garbage"] += j - i
                self._in_frame = True
                buf.clear()
                i = j + 1
                continue
            j_etx = data.find(ETX, i)
            j_stx = data.find(STX, i)
            if j_stx >= 0 and (j_etx < 0 or j_stx < j_etx):
                self.rejects["truncated"] += 1
                buf.clear()
                i = j_stx + 1
                continue
            end = n if j_etx < 0 else j_etx
            buf += data[i:end]
            if len(buf) > self.max_len:
                self.rejects["length"] += 1
                buf.clear()
                self._in_frame = False
                i = end
                continue
            if j_etx < 0:
                break
            out.append(bytes(buf))
            buf.clear()
            self._in_frame = False
            i = j_etx + 1
        return out

    def flush(self) -> None:
        """End of input: a frame still open is truncated."""
        if self._in_frame:
            self.rejects["truncated"] += 1
        self._in_frame = False
        self._buf.clear()


class FramerB:
    """``02020202 | len | payload | xor`` framer. Frames are taken by their length (payloads
    may contain 02020202); an implausible length or a bad XOR drops one byte and hunts for the
    next magic, so a frame embedded in a corrupted one is still found. A payload that does not
    begin as every CoLa telegram does (``s`` and two letters: ``sSN``, ``sRA``, ``sFA``...) is
    no frame either, and is given up as soon as its first three bytes are in: junk that looks
    like a header announcing a long frame would otherwise hold every telegram behind it until
    that many bytes had come (a second of scans for 60 KiB)."""

    def __init__(self, max_len: int = MAX_PAYLOAD) -> None:
        self.max_len = max_len
        self._buf = bytearray()
        self.rejects: Counter[str] = Counter()

    @property
    def pending(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes | bytearray) -> list[bytes]:
        out: list[bytes] = []
        buf = self._buf
        buf += data
        pos = 0
        while True:
            j = buf.find(B_MAGIC, pos)
            if j < 0:
                # keep a tail that may be the start of a magic
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) - pos >= k and buf[len(buf) - k :] == B_MAGIC[:k]:
                        keep = k
                        break
                if len(buf) - pos - keep:
                    self.rejects["garbage"] += len(buf) - pos - keep
                pos = len(buf) - keep
                break
            if j > pos:
                self.rejects["garbage"] += j - pos
                pos = j
            if len(buf) - pos < 8:
                break
            length = int.from_bytes(buf[pos + 4 : pos + 8], "big")
            if length < 3 or length > self.max_len:
                self.rejects["length"] += 1
                self.rejects["garbage"] += 1
                pos += 1
                continue
            # the payload's first three bytes, as far as they are in: b"s" and two letters
            head = bytes(buf[pos + 8 : pos + 11])
            if head and (head[0] != 0x73 or not (len(head) == 1 or head[1:].isalpha())):
                self.rejects["kind"] += 1
                self.rejects["garbage"] += 1
                pos += 1
                continue
            total = 8 + length + 1
            if len(buf) - pos < total:
                break
            payload = bytes(buf[pos + 8 : pos + 8 + length])
            if xor(payload) != buf[pos + 8 + length]:
                self.rejects["checksum"] += 1
                self.rejects["garbage"] += 1
                pos += 1
                continue
            out.append(payload)
            pos += total
        del buf[:pos]
        return out

    def flush(self) -> None:
        if self._buf:
            self.rejects["truncated"] += 1
        self._buf.clear()


def xor(data: bytes | bytearray) -> int:
    if len(data) > 64:
        return int(np.bitwise_xor.reduce(np.frombuffer(data, np.uint8)))
    x = 0
    for b in data:
        x ^= b
    return x


# --- telegram encoders ---------------------------------------------------------------------


def encode_a(kind: str, name: str, *args: str | int) -> bytes:
    """``02 kind name args... 03``; ints are written in hex, as the device writes them."""
    parts = [kind, name] + [format(a, "X") if isinstance(a, int) else a for a in args]
    return b"\x02" + " ".join(parts).encode("ascii") + b"\x03"


def encode_b(kind: str, name: str, args: bytes = b"") -> bytes:
    payload = f"{kind} {name}".encode("ascii") + (b" " + args if args else b"")
    return B_MAGIC + struct.pack(">I", len(payload)) + payload + bytes([xor(payload)])


# --- telegrams -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Telegram:
    """A framed CoLa telegram: command type (sRA, sSN, sEA, sAN, sFA...), name and arguments:
    CoLa A tokens after the name, or the CoLa B binary bytes after the name."""

    kind: str
    name: str
    args: tuple[bytes, ...] | bytes
    payload: bytes


@dataclass(frozen=True, slots=True)
class ColaError:
    """``sFA code``: the device refused the last request."""

    code: int

    @property
    def meaning(self) -> str:
        return SOPAS_ERRORS.get(self.code, "unknown code")


def parse_a(payload: bytes) -> Telegram | ColaError | None:
    """CoLa A payload (between STX and ETX) -> telegram, or None if it is not CoLa A text."""
    toks = payload.split(b" ")
    if not toks or len(toks[0]) != 3 or not toks[0].isalpha():
        return None
    kind = toks[0].decode("ascii")
    if kind == "sFA":
        if len(toks) != 2:
            return None
        code = parse_number(toks[1])
        return None if code is None else ColaError(code)
    if len(toks) < 2 or not toks[1]:
        return None
    try:
        name = toks[1].decode("ascii")
    except UnicodeDecodeError:
        return None
    return Telegram(kind, name, tuple(toks[2:]), payload)


def parse_b(payload: bytes) -> Telegram | ColaError | None:
    """CoLa B payload -> telegram, or None if it does not start with ``kind name``."""
    if len(payload) < 3 or not payload[:3].isalpha():
        return None
    try:
        kind = payload[:3].decode("ascii")
    except UnicodeDecodeError:
        return None
    if kind == "sFA":
        rest = payload[3:]
        if rest[:1] == b" ":
            rest = rest[1:]
        if not 1 <= len(rest) <= 2:
            return None
        return ColaError(int.from_bytes(rest, "big"))
    if payload[3:4] != b" ":
        return None
    end = payload.find(b" ", 4)
    name_b = payload[4:] if end < 0 else payload[4:end]
    args = b"" if end < 0 else payload[end + 1 :]
    try:
        name = name_b.decode("ascii")
    except UnicodeDecodeError:
        return None
    if not name:
        return None
    return Telegram(kind, name, args, payload)


# CoLa A numbers: up to 8 hex digits (a u32), or a sign and up to 10 decimal digits. Python's
# int() would also take "0x", "_", surrounding whitespace and any length.
_NUMBER = re.compile(rb"[0-9A-Fa-f]{1,8}|[+-][0-9]{1,10}")
_HEX8 = re.compile(rb"[0-9A-Fa-f]{8}")
_HEX_DIGIT = np.full(256, 255, np.uint8)  # character -> hex digit value, 255 for a non-digit
for _i, _c in enumerate(b"0123456789ABCDEF"):
    _HEX_DIGIT[_c] = _i
    _HEX_DIGIT[bytes([_c]).lower()[0]] = _i
_POW16 = 16 ** np.arange(8, dtype=np.int64)


def parse_hex_run(toks: tuple[bytes, ...] | list[bytes]) -> np.ndarray | None:
    """Tokens of 1 to 8 hex digits each -> int64 array, or None if any is not one. Vectorised
    (the channel values are most of a telegram): digits by table look-up, each weighted by its
    power of 16 from the token's end, summed per token."""
    n = len(toks)
    if n == 0:
        return np.zeros(0, np.int64)
    lens = np.fromiter(map(len, toks), np.int64, n)
    if lens.min() < 1 or lens.max() > 8:
        return None
    digits = _HEX_DIGIT[np.frombuffer(b"".join(toks), np.uint8)]
    if digits.max() == 255:
        return None
    ends = np.cumsum(lens)
    starts = ends - lens
    # power of each character: characters left in its token after it
    pos = np.repeat(ends - 1, lens) - np.arange(int(ends[-1]))
    return np.add.reduceat(digits.astype(np.int64) * _POW16[pos], starts)


def parse_number(tok: bytes) -> int | None:
    """A CoLa A number token -> int, or None if it is not one."""
    if _NUMBER.fullmatch(tok) is None:
        return None
    if tok[:1] in (b"+", b"-"):
        return int(tok, 10)
    return int(tok, 16)


# --- LMDscandata ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class Channel:
    """One output channel: DIST1..5 (16-bit) or RSSI1..5 (8- or 16-bit). Compared by identity:
    field-wise equality would compare the value arrays, whose truth is ambiguous (a 16-bit and
    an 8-bit channel alike but for their values made ``c in channels16`` raise)."""

    name: str
    scale: float
    offset: float
    start_angle: int  # 1/10000 deg, SICK convention (90 deg = forward)
    step: int  # 1/10000 deg
    values: np.ndarray  # raw integers

    @property
    def angles_rad(self) -> np.ndarray:
        """Scanner-frame angles (REP-103): SICK angle minus 90 deg."""
        idx = np.arange(self.values.shape[0], dtype=np.float64)
        deg = (self.start_angle + idx * self.step) / 10000.0 - 90.0
        return np.deg2rad(deg)


@dataclass(frozen=True, slots=True)
class DeviceTime:
    year: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    microsecond: int

    @property
    def clock_unset(self) -> bool:
        """Devices whose clock was never set report 1970: not a usable absolute time."""
        return self.year < 2000


@dataclass(frozen=True, slots=True)
class ScanData:
    """Every field of an LMDscandata telegram, in order."""

    version: int
    device_number: int
    serial: int
    status: tuple[int, int]
    telegram_counter: int  # u16, wraps
    scan_counter: int  # u16, wraps
    time_since_startup_us: int  # u32, wraps every 71.6 min
    time_of_transmission_us: int  # u32
    inputs: tuple[int, int]
    outputs: tuple[int, int]
    reserved: int
    scan_frequency: int  # 1/100 Hz
    measurement_frequency: int  # 100 Hz
    encoders: tuple[tuple[int, int], ...]  # (position, speed)
    channels16: tuple[Channel, ...]
    channels8: tuple[Channel, ...]
    position: tuple[float, ...] | None
    name: str | None
    comment: str | None
    time: DeviceTime | None
    event: tuple[bytes, int, int, int] | None
    source: str = "cola"
    extra: dict[str, object] = field(default_factory=dict)

    def channel(self, prefix: str) -> Channel | None:
        for ch in self.channels16 + self.channels8:
            if ch.name.startswith(prefix):
                return ch
        return None

    def to_scan(self, host_time: float) -> Scan | None:
        """The common scan message from DIST1 (and RSSI1 as intensities when it matches);
        None if the telegram carries no distance channel."""
        dist = self.channel("DIST")
        if dist is None:
            return None
        raw = dist.values
        ranges = (raw.astype(np.float64) * dist.scale + dist.offset) * 0.001
        reasons = np.zeros(raw.shape[0], np.uint8)
        # 0 is SICK's "no return" (a range of 0, as is anything a scaling makes non-positive
        # or NaN); beyond the family's reach is no distance either
        bad = ~((ranges > 0.0) & (ranges <= MAX_RANGE_M))
        if bad.any():
            reasons[bad] = BeamReason.NO_RETURN
            beyond = ranges > MAX_RANGE_M
            if beyond.any():
                reasons[beyond] = BeamReason.IMPLAUSIBLE
            ranges[bad] = math.nan
        rssi = self.channel("RSSI")
        intens = None
        if rssi is not None and rssi.values.shape == raw.shape:
            intens = rssi.values.astype(np.float64) * rssi.scale + rssi.offset
        return Scan(
            source=self.source,
            host_time=host_time,
            angles=dist.angles_rad,
            ranges=ranges,
            reasons=reasons,
            intensities=intens,
            status=(self.status[0] << 8) | self.status[1],
            scan_counter=self.scan_counter,
            telegram_counter=self.telegram_counter,
            device_time_us=self.time_since_startup_us,
            transmit_time_us=self.time_of_transmission_us,
            scan_frequency_hz=self.scan_frequency / 100.0,
            extra={"serial": self.serial},
        )


class BadScan(Exception):
    """Internal: the telegram does not hold a well-formed LMDscandata (reason in args[0])."""


class _Tokens:
    __slots__ = ("i", "toks")

    def __init__(self, toks: tuple[bytes, ...]) -> None:
        self.toks = toks
        self.i = 0

    def take(self) -> bytes:
        if self.i >= len(self.toks):
            raise BadScan("field_count")
        t = self.toks[self.i]
        self.i += 1
        return t

    def num(self) -> int:
        v = parse_number(self.take())
        if v is None:
            raise BadScan("syntax")
        return v

    def u32(self) -> int:
        v = self.num()
        if not 0 <= v <= 0xFFFFFFFF:
            raise BadScan("syntax")
        return v

    def i32(self) -> int:
        t = self.take()
        v = parse_number(t)
        if v is None:
            raise BadScan("syntax")
        if t[:1] not in (b"+", b"-") and v >= 0x80000000:
            v -= 1 << 32
        if not -0x80000000 <= v <= 0x7FFFFFFF:
            raise BadScan("syntax")
        return v

    def real(self) -> float:
        t = self.take()
        if _HEX8.fullmatch(t) is None:
            raise BadScan("syntax")
        return struct.unpack(">f", bytes.fromhex(t.decode("ascii")))[0]

    def string(self) -> str:
        """A length-prefixed string that may contain spaces: join tokens until the length."""
        n = self.num()
        if n < 0 or n > MAX_PAYLOAD:
            raise BadScan("syntax")
        if n == 0:
            return ""  # an empty string has no token of its own
        parts: list[bytes] = []
        got = -1
        while got < n:
            t = self.take()
            parts.append(t)
            got += len(t) + 1
        if got != n:
            raise BadScan("field_count")
        return b" ".join(parts).decode("latin-1")

    def values(self, n: int) -> np.ndarray:
        end = self.i + n
        if end > len(self.toks):
            raise BadScan("field_count")
        vals = parse_hex_run(self.toks[self.i : end])
        if vals is None:
            raise BadScan("syntax")
        self.i = end
        return vals


def _check_angles(start: int, step: int, count: int) -> None:
    """A plausible field: start within +-360 deg, a positive step, at most a full circle."""
    if not -FULL_CIRCLE <= start <= FULL_CIRCLE:
        raise BadScan("angle")
    if count > 1 and not 0 < step <= FULL_CIRCLE:
        raise BadScan("angle")
    if count > 1 and (count - 1) * step > FULL_CIRCLE:
        raise BadScan("angle")


def _sane(ch: Channel, width: int | None) -> None:
    """A channel's scaling and values make sense: finite scale and offset, those SICK sends for
    a distance channel (:data:`DIST_SCALES`, offset 0), values within its ``width`` (None: the
    values were read at their width, as CoLa B's are)."""
    if not math.isfinite(ch.scale) or not math.isfinite(ch.offset):
        raise BadScan("scale")
    if ch.name.startswith("DIST") and (ch.scale not in DIST_SCALES or ch.offset != 0.0):
        raise BadScan("scale")
    values = ch.values
    if width is not None and values.size and (values.min() < 0 or values.max() >= 1 << width):
        raise BadScan("syntax")


def decode_scandata_a(args: tuple[bytes, ...]) -> ScanData:
    """The tokens after ``sSN|sRA LMDscandata`` -> ScanData; raises BadScan(reason)."""
    t = _Tokens(args)
    version = t.num()
    device = t.num()
    serial = t.u32()
    status = (t.num(), t.num())
    tcount, scount = t.num(), t.num()
    t_start, t_tx = t.u32(), t.u32()
    inputs = (t.num(), t.num())
    outputs = (t.num(), t.num())
    reserved = t.num()
    scan_f, meas_f = t.u32(), t.u32()
    n_enc = t.num()
    if not 0 <= n_enc <= 16:
        raise BadScan("syntax")
    encoders = tuple((t.u32(), t.num()) for _ in range(n_enc))
    chans: list[tuple[Channel, ...]] = []
    for width in (16, 8):
        n_ch = t.num()
        if not 0 <= n_ch <= 16:
            raise BadScan("syntax")
        cs = []
        for _ in range(n_ch):
            name = t.take().decode("latin-1")
            scale, offset = t.real(), t.real()
            start, step, count = t.i32(), t.num(), t.num()
            if not 0 <= count <= 65535:
                raise BadScan("syntax")
            _check_angles(start, step, count)
            ch = Channel(name, scale, offset, start, step, t.values(count))
            _sane(ch, width)
            cs.append(ch)
        chans.append(tuple(cs))
    position = None
    if t.num():
        position = (*(t.real() for _ in range(6)), float(t.num()))
    name = t.string() if t.num() else None
    comment = t.string() if t.num() else None
    dtime = None
    if t.num():
        dtime = DeviceTime(*(t.num() for _ in range(6)), t.u32())
    event = None
    if t.num():
        event = (t.take(), t.u32(), t.u32(), t.i32())
    if t.i != len(args):
        raise BadScan("field_count")
    return ScanData(
        version,
        device,
        serial,
        status,
        tcount,
        scount,
        t_start,
        t_tx,
        inputs,
        outputs,
        reserved,
        scan_f,
        meas_f,
        encoders,
        chans[0],
        chans[1],
        position,
        name,
        comment,
        dtime,
        event,
        source="cola-a",
    )


_HEAD_B = struct.Struct(">HHIBBHHIIBBBBHII")


def decode_scandata_b(args: bytes) -> ScanData:
    """The binary arguments after ``sSN|sRA LMDscandata `` -> ScanData; raises BadScan."""
    mv = memoryview(args)
    n = len(args)
    if n < _HEAD_B.size + 2:
        raise BadScan("length")
    (
        version,
        device,
        serial,
        st0,
        st1,
        tcount,
        scount,
        t_start,
        t_tx,
        in0,
        in1,
        out0,
        out1,
        reserved,
        scan_f,
        meas_f,
    ) = _HEAD_B.unpack_from(mv, 0)
    p = _HEAD_B.size

    def need(k: int) -> None:
        if p + k > n:
            raise BadScan("length")

    def u16() -> int:
        nonlocal p
        need(2)
        v = (args[p] << 8) | args[p + 1]
        p += 2
        return v

    n_enc = u16()
    if n_enc > 16:
        raise BadScan("syntax")
    need(6 * n_enc)
    encoders = tuple(struct.unpack_from(">IH", mv, p + 6 * k) for k in range(n_enc))
    p += 6 * n_enc
    chans: list[tuple[Channel, ...]] = []
    for width, dtype in ((16, ">u2"), (8, "u1")):
        n_ch = u16()
        if n_ch > 16:
            raise BadScan("syntax")
        cs = []
        for _ in range(n_ch):
            need(21)
            name = bytes(mv[p : p + 5]).decode("latin-1")
            scale, offset, start, step, count = struct.unpack_from(">ffiHH", mv, p + 5)
            p += 21
            _check_angles(start, step, count)
            size = count * (width // 8)
            need(size)
            vals = np.frombuffer(args, dtype, count=count, offset=p)
            p += size
            ch = Channel(name, scale, offset, start, step, vals)
            _sane(ch, None)
            cs.append(ch)
        chans.append(tuple(cs))
    try:
        position, name, comment, dtime, event = _tail_b(mv, p, 1)
    except BadScan:
        # The telegram listing (and snark's reading) gives the name and comment blocks a u8
        # length; Wireshark's dissector reads a u16. A tail that does not fit with u8 lengths
        # is read once more with u16 ones, so either firmware decodes.
        position, name, comment, dtime, event = _tail_b(mv, p, 2)
    return ScanData(
        version,
        device,
        serial,
        (st0, st1),
        tcount,
        scount,
        t_start,
        t_tx,
        (in0, in1),
        (out0, out1),
        reserved,
        scan_f,
        meas_f,
        encoders,
        chans[0],
        chans[1],
        position,
        name,
        comment,
        dtime,
        event,
        source="cola-b",
    )


def _tail_b(
    mv: memoryview, p: int, len_width: int
) -> tuple[
    tuple[float, ...] | None,
    str | None,
    str | None,
    DeviceTime | None,
    tuple[bytes, int, int, int] | None,
]:
    """The optional blocks after the channels (position, name, comment, time, event), read from
    ``p`` to the telegram's end; the name and comment lengths are ``len_width`` bytes. Raises
    BadScan unless they end exactly at the end."""
    n = len(mv)

    def need(k: int) -> None:
        if p + k > n:
            raise BadScan("length")

    def uint(width: int) -> int:
        nonlocal p
        need(width)
        v = int.from_bytes(mv[p : p + width], "big")
        p += width
        return v

    position = None
    if uint(2):
        need(25)
        position = (*struct.unpack_from(">ffffff", mv, p), float(mv[p + 24]))
        p += 25
    texts: list[str | None] = []
    for _ in ("name", "comment"):
        text = None
        if uint(2):
            k = uint(len_width)
            need(k)
            text = bytes(mv[p : p + k]).decode("latin-1")
            p += k
        texts.append(text)
    dtime = None
    if uint(2):
        need(11)
        dtime = DeviceTime(*struct.unpack_from(">HBBBBBI", mv, p))
        p += 11
    event = None
    if uint(2):
        need(16)
        typ = bytes(mv[p : p + 4])
        enc, t_ev, ang = struct.unpack_from(">IIi", mv, p + 4)
        event = (typ, enc, t_ev, ang)
        p += 16
    if p != n:
        raise BadScan("length")
    return position, texts[0], texts[1], dtime, event


def is_scandata(tg: Telegram) -> bool:
    return tg.name == "LMDscandata" and tg.kind in ("sSN", "sRA")


def decode_telegram(tg: Telegram) -> ScanData:
    """LMDscandata telegram (either family) -> ScanData; raises BadScan."""
    if isinstance(tg.args, bytes):
        return decode_scandata_b(tg.args)
    return decode_scandata_a(tg.args)


# --- device status, device state, identity ----------------------------------------------

DEVICE_STATUS: dict[int, tuple[str, str]] = {
    0: ("ok", "ok"),
    1: ("fault", "device error"),
    2: ("warning", "pollution warning"),
    3: ("fault", "pollution error"),
    4: ("fault", "pollution error"),
    5: ("fault", "pollution error with device error"),
}
"""The second device-status byte of ``LMDscandata`` -> (level, meaning). 0-3 as the telegram
listing and snark's packets.h give them; 4 and 5 are the LMS5xx pollution errors (Wireshark's
dissector names 5). Any other value is a status nobody documents: a fault, not a guess."""


def status_meaning(status: tuple[int, int]) -> tuple[str, str]:
    """(level, meaning) of the two device-status bytes: level ``ok``, ``warning`` or
    ``fault``. The first byte is not judged: the real LMS111 at hand sends 1 in it for its
    first seven scans after LMCstartmeas with ordinary ranges, and no reference documents it
    (snark calls it "always zero"); it is reported as it is."""
    level, meaning = DEVICE_STATUS.get(status[1], ("fault", f"unknown device status {status[1]}"))
    return level, meaning


SC_DEVICE_STATES = {0: "busy", 1: "ready", 2: "error"}
"""``sRA SCdevicestate``: 0 busy (warming up, or measuring not started), 1 ready, 2 error."""
STLMS_STATES = {
    0: "undefined",
    1: "initialisation",
    2: "configuration",
    3: "idle",
    4: "rotating",
    5: "in preparation",
    6: "ready",
    7: "ready for measurement",
}
"""``sRA STlms`` state (its first value): 7 is ready for measurement (clearpath LMS1xx waits for
7; snark's packets.h lists the same states)."""


def first_uint(tg: Telegram, width: int = 1) -> int | None:
    """The first argument of a telegram as an unsigned number: CoLa A's first token, CoLa B's
    first ``width`` bytes (big-endian); None when there is none."""
    if isinstance(tg.args, bytes):
        if len(tg.args) < width:
            return None
        return int.from_bytes(tg.args[:width], "big")
    return parse_number(tg.args[0]) if tg.args else None


def parse_device_ident(tg: Telegram) -> tuple[str, str] | None:
    """``sRA DeviceIdent`` -> (name, version), e.g. ("LMS1xx", "V1.80"): two length-prefixed
    strings (CoLa B: u16 length; CoLa A: a hex length token, the text may hold spaces). None
    when the answer does not have that shape."""
    if isinstance(tg.args, bytes):
        out: list[str] = []
        p, a = 0, tg.args
        for _ in range(2):
            if p + 2 > len(a):
                return None
            k = int.from_bytes(a[p : p + 2], "big")
            p += 2
            if p + k > len(a):
                return None
            out.append(a[p : p + k].decode("latin-1"))
            p += k
        return out[0], out[1]
    t = _Tokens(tg.args)
    try:
        return t.string(), t.string()
    except BadScan:
        return None


# --- LMDscandata encoder (the simulated scanner, the benchmarks) ---------------------------


@dataclass(frozen=True)
class ScanLayout:
    """Geometry of an encoded scan, in SICK's units (1/10000 deg, 90 deg forward); the defaults
    are an LMS111's."""

    start_angle: int = -450000  # LMS111: -45 deg
    step: int = 5000  # 0.5 deg
    count: int = 541
    scan_frequency: int = 5000  # 1/100 Hz
    measurement_frequency: int = 0x168
    serial: int = 0x0114097A

    def angles_rad(self) -> np.ndarray:
        sick_deg = (self.start_angle + np.arange(self.count) * self.step) / 10000.0
        return np.deg2rad(sick_deg - 90.0)


def _hex_i32(v: int) -> str:
    return format(v & 0xFFFFFFFF, "X")


def encode_scandata(
    protocol: str,
    layout: ScanLayout,
    ranges_m: np.ndarray,
    telegram_counter: int,
    scan_counter: int,
    t_start_us: int,
    t_tx_us: int,
    rssi: np.ndarray | None = None,
    time_block: tuple[int, int, int, int, int, int, int] | None = None,
    name: str | None = None,
    kind: str = "sSN",
) -> bytes:
    """One LMDscandata telegram (framed) with DIST1 in mm (0 = no return) and optional RSSI1
    (8-bit), device name and time block."""
    r = np.asarray(ranges_m, np.float64)
    dist = np.where(
        np.isfinite(r) & (r > 0), np.clip(np.round(np.nan_to_num(r) * 1000), 1, 65535), 0
    )
    dist = dist.astype(np.int64)
    tc, sc = telegram_counter & 0xFFFF, scan_counter & 0xFFFF
    ts, tt = t_start_us & 0xFFFFFFFF, t_tx_us & 0xFFFFFFFF
    if protocol == "a":
        toks = [
            "1",
            "1",
            format(layout.serial, "X"),
            "0",
            "0",
            format(tc, "X"),
            format(sc, "X"),
            format(ts, "X"),
            format(tt, "X"),
            "0",
            "0",
            "0",
            "0",
            "0",
            format(layout.scan_frequency, "X"),
            format(layout.measurement_frequency, "X"),
            "0",
            "1",
            "DIST1",
            "3F800000",
            "00000000",
            _hex_i32(layout.start_angle),
            format(layout.step, "X"),
            format(layout.count, "X"),
        ]
        toks += [format(int(v), "X") for v in dist]
        if rssi is None:
            toks.append("0")
        else:
            toks += [
                "1",
                "RSSI1",
                "3F800000",
                "00000000",
                _hex_i32(layout.start_angle),
                format(layout.step, "X"),
                format(layout.count, "X"),
            ]
            toks += [format(int(v) & 0xFF, "X") for v in rssi]
        toks.append("0")  # position
        if name is None:
            toks.append("0")
        else:
            toks += ["1", format(len(name), "X"), name]
        toks.append("0")  # comment
        if time_block is None:
            toks.append("0")
        else:
            toks += ["1"] + [format(v, "X") for v in time_block]
        toks.append("0")  # event
        return b"\x02" + f"{kind} LMDscandata ".encode() + " ".join(toks).encode() + b"\x03"
    body = struct.pack(
        ">HHIBBHHIIBBBBHII",
        1,
        1,
        layout.serial,
        0,
        0,
        tc,
        sc,
        ts,
        tt,
        0,
        0,
        0,
        0,
        0,
        layout.scan_frequency,
        layout.measurement_frequency,
    )
    body += struct.pack(">HH", 0, 1)
    body += b"DIST1" + struct.pack(
        ">ffiHH", 1.0, 0.0, layout.start_angle, layout.step, layout.count
    )
    body += dist.astype(">u2").tobytes()
    if rssi is None:
        body += struct.pack(">H", 0)
    else:
        body += struct.pack(">H", 1) + b"RSSI1"
        body += struct.pack(">ffiHH", 1.0, 0.0, layout.start_angle, layout.step, layout.count)
        body += (np.asarray(rssi, np.int64) & 0xFF).astype(np.uint8).tobytes()
    body += struct.pack(">H", 0)
    if name is None:
        body += struct.pack(">H", 0)
    else:
        raw = name.encode("latin-1")
        body += struct.pack(">HB", 1, len(raw)) + raw  # u8 length, as the telegram listing
    body += struct.pack(">H", 0)
    if time_block is None:
        body += struct.pack(">H", 0)
    else:
        body += struct.pack(">H", 1) + struct.pack(">HBBBBBI", *time_block)
    body += struct.pack(">H", 0)
    return encode_b(kind, "LMDscandata", body)
