"""LMDscandata, the scan telegram of SICK's CoLa scanners, in either dialect: every field, and the
common scan message of its distance channel.

Angles: LMDscandata's start angle is in 1/10000 deg, signed, in SICK's convention where 90 deg
is the scanner's forward direction and angles grow counter-clockwise (the LMS111 reports
-45..225 deg, a 270 deg field symmetric about 90 deg). The scanner-frame angle (REP-103, 0 =
forward, positive to the left) is therefore ``sick_deg - 90``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from augv.core.protocols.cola.a import Tokens
from augv.core.protocols.cola.telegram import BadScan, Telegram
from augv.core.protocols.scan import BeamReason, Scan

FULL_CIRCLE = 3_600_000  # 360 deg in LMDscandata's 1/10000 deg
DIST_SCALES = (1.0, 2.0)
"""The scale factors SICK sends for a distance channel (2 where a u16 of mm would not reach the
scanner's range); its offset is 0. Anything else is a corrupt telegram (the one-byte XOR of
CoLa B lets a random corruption through once in 256): rejected ("scale")."""
MAX_RANGE_M = 80.0
"""The longest range of the scanners that send LMDscandata here (LMS5xx: 80 m; LMS1xx 20-50 m,
TiM 4-25 m). A range beyond it is no distance: an IMPLAUSIBLE beam."""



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
        """Scanner-frame angles (REP-103): SICK angle minus 90 deg (read-only: one array
        serves every scan of a field)."""
        return _angles(self.start_angle, self.step, self.values.shape[0])


_ANGLES: dict[tuple[int, int, int], np.ndarray] = {}
_ANGLES_KEPT = 64  # fields kept: a scanner sends one; corrupt telegrams must not fill memory


def _angles(start: int, step: int, n: int) -> np.ndarray:
    key = (start, step, n)
    got = _ANGLES.get(key)
    if got is None:
        idx = np.arange(n, dtype=np.float64)
        got = np.deg2rad((start + idx * step) / 10000.0 - 90.0)
        got.setflags(write=False)
        if len(_ANGLES) >= _ANGLES_KEPT:
            _ANGLES.clear()
        _ANGLES[key] = got
    return got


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

    def to_scan(
        self, host_time: float, extra: dict[str, object] | None = None
    ) -> Scan | None:
        """The common scan message from DIST1 (and RSSI1 as intensities when it matches);
        None if the telegram carries no distance channel. ``extra`` joins the scan's
        ``extra`` after the serial number."""
        dist = self.channel("DIST")
        if dist is None:
            return None
        raw = dist.values
        if dist.offset == 0.0 and dist.scale in DIST_SCALES:
            # the scales SICK sends are powers of two: one product, the very same floats
            ranges = raw * (dist.scale * 0.001)
        else:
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
            extra={"serial": self.serial, **extra} if extra else {"serial": self.serial},
        )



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
    t = Tokens(args)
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
    head = (version, device, serial, status, tcount, scount, t_start, t_tx, inputs, outputs,
            reserved, scan_f, meas_f)
    return ScanData(*head, encoders, *chans, position, name, comment, dtime, event,
                    source="cola-a")


_HEAD_B = struct.Struct(">HHIBBHHIIBBBBHII")


def decode_scandata_b(args: bytes) -> ScanData:
    """The binary arguments after ``sSN|sRA LMDscandata `` -> ScanData; raises BadScan."""
    mv = memoryview(args)
    n = len(args)
    if n < _HEAD_B.size + 2:
        raise BadScan("length")
    v = _HEAD_B.unpack_from(mv, 0)
    # status, inputs and outputs are pairs of bytes
    head = (*v[:3], (v[3], v[4]), *v[5:9], (v[9], v[10]), (v[11], v[12]), *v[13:])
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
    return ScanData(*head, encoders, *chans, position, name, comment, dtime, event,
                    source="cola-b")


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
