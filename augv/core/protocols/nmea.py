"""NMEA 0183 GPS decoding: byte framer, sentence fields, epoch assembler. Pure: no I/O, no clock.

Three stages, each usable alone:

- :class:`NmeaFramer` turns an arbitrary byte stream into checksum-verified sentence strings. It
  resynchronises on ``$``, bounds the line length, drops NUL bytes, skips ``#`` comment lines of
  recorded logs and rejects garbage, spliced or truncated sentences and missing or bad checksums,
  counting each reject by reason. A sentence cut short by the ``$`` of the next one is kept only
  if its own checksum is complete and right (``...*1E$GPRMC,...`` from a receiver that forgot
  the line end).
- :func:`parse_sentence` reads the fields of the sentences a fix is made of (GGA, RMC, GLL, GSA,
  VTG, GST, ZDA, any talker) through pynmea2, with pynmea2's traps handled here: it never checks
  the checksum unless asked (the framer did), gives latitude 0.0 for an empty field, returns the
  raw string when a number does not parse, and rounds fractional seconds through a float. Times
  are therefore parsed here, exactly, to microseconds of the UTC day.
- :class:`EpochAssembler` merges the sentences of one receiver cycle (same UTC time) into one
  :class:`GpsFix`. A fix is valid only if some sentence gives a position with a valid status and
  no sentence of the epoch declares it invalid: GGA quality 0 or 6 (estimated/dead reckoning) or
  7/8, RMC/GLL status V, FAA mode N or E, NMEA 4.1 navigational status U (unsafe). Status V
  there means "no navigational status provided" (Quectel and u-blox always send it with a good
  fix), not an invalid fix: pynmea2's ``RMC.is_valid`` wrongly reads it as one.

:class:`NmeaDecoder` chains the three. The records of ``augv decode nmea`` are made in
:mod:`augv.core.protocols.records`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import pynmea2

from augv.core.log import get_logger

log = get_logger(__name__)

MAX_SENTENCE = 130
"""Longest sentence accepted, ``$`` to checksum: gpsd's ``NMEA_MAX`` (130). NMEA says 82;
real receivers exceed it (gpsd's gpsd.h lists a 91-character Trimble GGA, 100- and
103-character Skytraq PSTI, a 119-character Inertial Sense $INFO), so the bound only stops a
run of garbage from growing the buffer. gpsd counts the CR LF in its 130, this bound does not:
every sentence gpsd takes is taken here."""

TALKERS = frozenset({"GP", "GN", "GL", "GA", "BD", "GB", "GQ", "GI"})
"""GPS, multi-constellation, GLONASS, Galileo, BeiDou (two spellings), QZSS, NavIC."""

USED_KINDS = frozenset({"GGA", "RMC", "GLL", "GSA", "VTG", "GST", "ZDA"})
UNTIMED_KINDS = frozenset({"GSA", "VTG"})
TIME_FIELD: dict[str, int] = {"GGA": 0, "RMC": 0, "GLL": 4, "GST": 0, "ZDA": 0}
"""Where the UTC time is among a sentence's data fields (those after the address), by kind.
The kinds of :data:`UNTIMED_KINDS` carry none."""

MAX_FIELD = 20
"""Longest field a sentence a fix is made of may have. The longest in the real logs is a
14-character coordinate (``4134.50180419``); a number of 21 or more digits is corruption, and
its sentence a ``bad_field`` reject (it would otherwise overflow a float, or a date)."""

KNOT_MPS = 1852.0 / 3600.0
DATE_MIN = dt.date(1980, 1, 6)
DATE_MAX = dt.date(2099, 12, 31)
"""Dates a fix may carry: from the start of GPS time to the end of the century that RMC's
two-digit years can name. Anything else (a ZDA year 9999, an RMC date of 1970) is a field that
does not make sense, and its sentence a ``bad_field`` reject."""
VALID_GGA_QUALITY = frozenset({1, 2, 3, 4, 5})  # 0 none, 6 estimated, 7 manual, 8 simulator
INVALID_FAA_MODES = frozenset({"N", "E", "M", "S"})  # none, estimated, manual, simulator

_HEX = b"0123456789ABCDEFabcdef"


# --- framing ------------------------------------------------------------------------------------


class NmeaFramer:
    """Bytes in, checksum-verified sentences (``$`` .. ``*HH``, as str) out.

    ``rejects`` counts what was dropped by reason: ``garbage`` (bytes outside any sentence, one
    count per run), ``nul_byte`` (per byte), ``truncated`` (a sentence cut by the next ``$``),
    ``too_long``, ``bad_char`` (non-printable byte inside a sentence), ``no_checksum``,
    ``bad_checksum``. With ``comments`` (recorded files only), ``#`` lines are skipped and
    counted in ``comment_lines``; on a live port a ``#`` is garbage like any other byte, so a
    stray one cannot swallow the sentence that follows it on the same line."""

    def __init__(self, max_len: int = MAX_SENTENCE, comments: bool = False) -> None:
        self.max_len = max_len
        self.comments = comments
        self.rejects: Counter[str] = Counter()
        self.comment_lines = 0
        self._buf = bytearray()
        self._in_sentence = False
        self._in_comment = False
        self._line_start = True
        self._garbage_run = False

    def feed(self, data: bytes) -> list[str]:
        if b"\x00" in data:
            n = data.count(b"\x00")
            self.rejects["nul_byte"] += n
            data = data.replace(b"\x00", b"")
        buf = self._buf
        buf += data
        out: list[str] = []
        pos = 0
        end = len(buf)
        while pos < end:
            if self._in_comment:
                nl = buf.find(b"\n", pos)
                if nl < 0:
                    pos = end
                    break
                pos = nl + 1
                self._in_comment = False
                self._line_start = True
                continue
            if not self._in_sentence:
                c = buf[pos]
                if self._line_start and c == 0x23 and self.comments:  # '#'
                    self._in_comment = True
                    self.comment_lines += 1
                    continue
                if c == 0x24:  # '$'
                    self._in_sentence = True
                    self._garbage_run = False
                    continue
                if c in (0x0A, 0x0D):
                    self._line_start = True
                    self._garbage_run = False
                    pos += 1
                    continue
                if not self._garbage_run:
                    self.rejects["garbage"] += 1
                    self._garbage_run = True
                self._line_start = False
                pos += 1
                continue
            # In a sentence starting at pos: find its end (line end or the next '$'), looking no
            # further than the longest sentence allowed, so each byte is scanned a bounded
            # number of times and an overlong run is rejected as soon as it is one byte too long.
            m = _END.search(buf, pos + 1, min(end, pos + self.max_len + 1))
            stop = m.start() if m is not None else -1
            if stop < 0:
                if end - pos > self.max_len:
                    self.rejects["too_long"] += 1
                    self._drop_sentence()
                    pos += 1  # skip the '$'; the rest is garbage until the next '$'
                    continue
                break  # wait for the rest of the sentence
            candidate = bytes(buf[pos:stop])
            cut = buf[stop] == 0x24
            sentence = self._check(candidate, cut)
            if sentence is not None:
                out.append(sentence)
            self._in_sentence = False
            pos = stop
            self._line_start = not cut
        del buf[:pos]
        return out

    def _drop_sentence(self) -> None:
        self._in_sentence = False
        self._line_start = False
        self._garbage_run = True

    def _check(self, s: bytes, cut: bool) -> str | None:
        if len(s) > self.max_len:
            self.rejects["too_long"] += 1
            return None
        star = s.rfind(b"*")
        if star < 0 or len(s) - star != 3 or s[-1] not in _HEX or s[-2] not in _HEX:
            self.rejects["truncated" if cut else "no_checksum"] += 1
            return None
        body = s[1:star]
        total = 0
        for b in body:
            if b < 0x20 or b > 0x7E:
                self.rejects["bad_char"] += 1
                return None
            total ^= b
        if total != int(s[star + 1 :], 16):
            self.rejects["truncated" if cut else "bad_checksum"] += 1
            return None
        return s.decode("ascii")

    def reset(self) -> None:
        """Forget a partial sentence (after a reconnect the stream restarts mid-line)."""
        self._buf.clear()
        self._in_sentence = self._in_comment = self._garbage_run = False
        self._line_start = True


_END = re.compile(rb"[\r\n$]")


# --- fields -------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Sentence:
    """The fields of one sentence that a fix is made of; absent fields are None."""

    talker: str
    kind: str
    time_us: int | None = None  # microseconds since UTC midnight; None: empty or no time field
    lat: float | None = None
    lon: float | None = None
    status: str | None = None  # RMC/GLL A or V
    faa_mode: str | None = None  # NMEA 2.3 mode indicator
    nav_status: str | None = None  # NMEA 4.1 RMC navigational status
    quality: int | None = None  # GGA
    satellites: int | None = None
    hdop: float | None = None
    pdop: float | None = None
    vdop: float | None = None
    alt_m: float | None = None
    geoid_sep_m: float | None = None
    fix_type: int | None = None  # GSA 1/2/3
    speed_mps: float | None = None
    course_deg: float | None = None
    date: dt.date | None = None
    std_lat_m: float | None = None
    std_lon_m: float | None = None
    std_alt_m: float | None = None


class FieldError(ValueError):
    """A sentence with a good checksum whose fields do not make sense."""


def parse_time(s: str) -> int | None:
    """``hhmmss[.sss]`` -> microseconds since midnight, exactly; '' -> None."""
    if s == "":
        return None
    if len(s) < 6 or not s[:6].isdigit():
        raise FieldError(f"bad time {s!r}")
    h, m, sec = int(s[0:2]), int(s[2:4]), int(s[4:6])
    frac = s[6:]
    us = 0
    if frac:
        if frac[0] != "." or not (frac[1:].isdigit() or frac == "."):
            raise FieldError(f"bad time {s!r}")
        digits = (frac[1:] + "000000")[:6]
        us = int(digits)
    if h > 23 or m > 59 or sec > 60:  # 60: a leap second
        raise FieldError(f"bad time {s!r}")
    return ((h * 60 + m) * 60 + sec) * 1_000_000 + us


def _utc(kind: str, d: list[str]) -> int | None:
    """The time field of a sentence of ``kind`` with data fields ``d``."""
    i = TIME_FIELD[kind]
    if len(d) <= i:
        if kind == "GLL":
            return None  # a GLL of NMEA before 2.0 ends after the longitude
        raise FieldError(f"{kind} without its time field")
    return parse_time(d[i])


_SENTENCE_TEXT = re.compile(r"[^$*]*")


def line_time_us(line: bytes | str) -> int | None:
    """The UTC time of a raw NMEA line, in microseconds since midnight, or None when it has
    none: not a sentence, a kind without a time field (GSA, VTG, GSV...), an empty or malformed
    time. The line need not be framed: it is read from its first ``$`` to the next ``$`` or
    ``*``, and its checksum is not checked, because this reads a recorded log as it was sent,
    to cut it into receiver cycles. ``030131.00`` and ``030131.000`` are one time."""
    if isinstance(line, bytes):
        line = line.decode("ascii", "replace")
    start = line.find("$")
    if start < 0:
        return None
    text = _SENTENCE_TEXT.match(line, start + 1)
    _, kind = _kind_of("$" + text.group())
    i = TIME_FIELD.get(kind)
    fields = text.group().split(",")
    if i is None or i + 1 >= len(fields):
        return None
    try:
        return parse_time(fields[i + 1].strip())
    except FieldError:
        return None


def _coord(value: str, hemi: str, pos: str, neg: str, max_deg: float) -> float | None:
    """ddmm.mmmm + hemisphere -> signed degrees; None if either is empty (no fix)."""
    if value == "" or hemi == "":
        return None
    if hemi not in (pos, neg):
        raise FieldError(f"bad hemisphere {hemi!r}")
    deg = pynmea2.nmea_utils.dm_to_sd(value)  # raises ValueError on a malformed coordinate
    dot = value.find(".")
    minutes = float(value[(dot if dot >= 0 else len(value)) - 2 :])
    if not 0.0 <= deg <= max_deg or not 0.0 <= minutes < 60.0:
        raise FieldError(f"coordinate out of range {value!r}")
    return -deg if hemi == neg else deg


def _num(msg: Any, name: str) -> float | None:
    """A numeric field: None if empty; pynmea2 hands back the raw string when it cannot convert,
    which is an error here, not a value."""
    v = getattr(msg, name)
    if v is None or v == "":
        return None
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            raise FieldError(f"{name} = {v!r}") from None
    f = float(v)
    if not math.isfinite(f):
        raise FieldError(f"{name} = {v!r}")
    return f


def _int(msg: Any, name: str) -> int | None:
    v = _num(msg, name)
    if v is None:
        return None
    if v != int(v):
        raise FieldError(f"{name} = {v!r} is not an integer")
    return int(v)


def _str(msg: Any, name: str) -> str:
    v = getattr(msg, name, "")
    return v if isinstance(v, str) else ""


def _kind_of(line: str) -> tuple[str, str]:
    """('GP', 'GGA') from '$GPGGA,...'; ('', '') for proprietary or malformed addresses."""
    comma = line.find(",")
    addr = line[1:comma] if comma > 0 else line[1 : line.find("*")]
    if len(addr) != 5 or addr[0] == "P" or not addr.isalpha() or not addr.isupper():
        return "", addr
    return addr[:2], addr[2:]


def parse_sentence(line: str) -> Sentence | None:
    """The fields of a checksum-verified sentence, or None for a kind no fix uses.

    Raises :class:`FieldError` (a ValueError) for fields that do not parse."""
    talker, kind = _kind_of(line)
    if kind not in USED_KINDS:
        return None
    if talker not in TALKERS:
        raise FieldError(f"unknown talker {talker!r}")
    try:
        msg = pynmea2.parse(line, check=False)
    except (pynmea2.ParseError, ValueError, TypeError, AttributeError, OverflowError) as exc:
        raise FieldError(str(exc)) from exc
    data: list[str] = msg.data
    if max(map(len, data), default=0) > MAX_FIELD:
        raise FieldError(f"{kind}: a field of more than {MAX_FIELD} characters")
    try:
        return _EXTRACT[kind](talker, msg, data)
    except (ValueError, TypeError, AttributeError, IndexError, OverflowError) as exc:
        if isinstance(exc, FieldError):
            raise
        raise FieldError(f"{kind}: {exc}") from exc


def _gga(talker: str, m: Any, d: list[str]) -> Sentence:
    return Sentence(
        talker,
        "GGA",
        time_us=_utc("GGA", d),
        lat=_coord(m.lat, m.lat_dir, "N", "S", 90.0),
        lon=_coord(m.lon, m.lon_dir, "E", "W", 180.0),
        quality=_int(m, "gps_qual"),
        satellites=_int(m, "num_sats"),
        hdop=_num(m, "horizontal_dil"),
        alt_m=_num(m, "altitude"),
        geoid_sep_m=_num(m, "geo_sep"),
    )


def _rmc(talker: str, m: Any, d: list[str]) -> Sentence:
    speed = _num(m, "spd_over_grnd")
    date = None
    ds = d[8] if len(d) > 8 else ""
    if ds:
        if len(ds) != 6 or not ds.isdigit():
            raise FieldError(f"bad date {ds!r}")
        date = _sane_date(pynmea2.nmea_utils.datestamp(ds))  # 69-99 -> 19xx, as gpsd
    return Sentence(
        talker,
        "RMC",
        time_us=_utc("RMC", d),
        status=_str(m, "status"),
        lat=_coord(m.lat, m.lat_dir, "N", "S", 90.0),
        lon=_coord(m.lon, m.lon_dir, "E", "W", 180.0),
        speed_mps=None if speed is None else speed * KNOT_MPS,
        course_deg=_num(m, "true_course"),
        date=date,
        faa_mode=_str(m, "mode_indicator") or None,
        nav_status=_str(m, "nav_status") or None,
    )


def _gll(talker: str, m: Any, d: list[str]) -> Sentence:
    return Sentence(
        talker,
        "GLL",
        time_us=_utc("GLL", d),
        lat=_coord(m.lat, m.lat_dir, "N", "S", 90.0),
        lon=_coord(m.lon, m.lon_dir, "E", "W", 180.0),
        status=_str(m, "status"),
        faa_mode=_str(m, "faa_mode") or None,
    )


def _gsa(talker: str, m: Any, d: list[str]) -> Sentence:
    return Sentence(
        talker,
        "GSA",
        fix_type=_int(m, "mode_fix_type"),
        pdop=_num(m, "pdop"),
        hdop=_num(m, "hdop"),
        vdop=_num(m, "vdop"),
    )


def _vtg(talker: str, m: Any, d: list[str]) -> Sentence:
    knots = _num(m, "spd_over_grnd_kts")
    kmh = _num(m, "spd_over_grnd_kmph")
    speed = knots * KNOT_MPS if knots is not None else (kmh / 3.6 if kmh is not None else None)
    return Sentence(
        talker,
        "VTG",
        course_deg=_num(m, "true_track"),
        speed_mps=speed,
        faa_mode=_str(m, "faa_mode") or None,
    )


def _gst(talker: str, m: Any, d: list[str]) -> Sentence:
    return Sentence(
        talker,
        "GST",
        time_us=_utc("GST", d),
        std_lat_m=_num(m, "std_dev_latitude"),
        std_lon_m=_num(m, "std_dev_longitude"),
        std_alt_m=_num(m, "std_dev_altitude"),
    )


def _zda(talker: str, m: Any, d: list[str]) -> Sentence:
    day, month, year = (d[i] if len(d) > i else "" for i in (1, 2, 3))
    date = None
    if day and month and year:
        # bounded lengths first: dt.date raises OverflowError, not ValueError, for a month of
        # ten digits
        if not (
            1 <= len(day) <= 2
            and 1 <= len(month) <= 2
            and len(year) == 4
            and (day + month + year).isdigit()
        ):
            raise FieldError(f"bad ZDA date {day!r} {month!r} {year!r}")
        date = _sane_date(dt.date(int(year), int(month), int(day)))
    return Sentence(talker, "ZDA", time_us=_utc("ZDA", d), date=date)


def _sane_date(date: dt.date) -> dt.date:
    if not DATE_MIN <= date <= DATE_MAX:
        raise FieldError(f"date {date.isoformat()} outside {DATE_MIN}..{DATE_MAX}")
    return date


_EXTRACT = {
    "GGA": _gga,
    "RMC": _rmc,
    "GLL": _gll,
    "GSA": _gsa,
    "VTG": _vtg,
    "GST": _gst,
    "ZDA": _zda,
}


# --- epochs -------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One receiver cycle. ``lat``/``lon`` are None unless ``valid``; ``host_time`` is the host's
    monotonic clock when the byte completing the epoch arrived."""

    host_time: float
    time_us: int | None  # UTC time of day, microseconds; None when the receiver sent none
    date: dt.date | None  # from RMC/ZDA of this epoch, else carried from an earlier one
    valid: bool
    mode: int  # 1 no fix, 2 two-dimensional, 3 three-dimensional
    lat: float | None = None
    lon: float | None = None
    alt_m: float | None = None  # above mean sea level
    geoid_sep_m: float | None = None
    quality: int | None = None  # GGA fix quality as sent
    satellites: int | None = None
    hdop: float | None = None
    pdop: float | None = None
    vdop: float | None = None
    speed_mps: float | None = None
    course_deg: float | None = None  # true
    std_lat_m: float | None = None
    std_lon_m: float | None = None
    std_alt_m: float | None = None
    invalid_reason: str | None = None
    talker: str = ""
    sentences: tuple[str, ...] = ()
    revision: int = 0  # > 0: a refinement of an epoch already emitted, superseding it

    @property
    def utc(self) -> dt.datetime | None:
        if self.time_us is None or self.date is None:
            return None
        base = dt.datetime(self.date.year, self.date.month, self.date.day, tzinfo=dt.UTC)
        return base + dt.timedelta(microseconds=self.time_us)

    def time_iso(self) -> str | None:
        """``2006-08-10T03:08:58.000Z``, or ``03:08:58.000`` without a date, as gpsd prints."""
        if self.time_us is None:
            return None
        s, us = divmod(self.time_us, 1_000_000)
        h, rem = divmod(min(s, 86_399), 3600)
        sec = rem % 60 + (s - 86_399 if s > 86_399 else 0)  # 23:59:60, a leap second
        clock = f"{h:02d}:{rem // 60:02d}:{sec:02d}.{us // 1000:03d}"
        if self.date is None:
            return clock
        return f"{self.date.isoformat()}T{clock}Z"


MAX_EPOCH_PARTS = 32
"""Sentences one epoch (or the untimed ones waiting for the next) may hold. A multi-constellation
receiver sends up to a GSA per system besides GGA, RMC, GLL, VTG, GST and ZDA; more is a stream
that never changes its time, and must not grow memory."""


@dataclass
class _Epoch:
    key: int | None
    parts: list[Sentence] = field(default_factory=list)
    hosts: list[float] = field(default_factory=list)  # arrival of each part
    kinds: set[str] = field(default_factory=set)
    last_timed: int = -1  # index of the last part that carries a time field
    emitted: bool = False
    emissions: int = 0
    host_time: float = 0.0
    first_host_time: float | None = None  # host_time of the first emission

    def add(self, s: Sentence, host_time: float) -> None:
        self.parts.append(s)
        self.hosts.append(host_time)
        self.kinds.add(s.kind)
        if s.kind not in UNTIMED_KINDS:
            self.last_timed = len(self.parts) - 1
        self.host_time = host_time
        self.emitted = False

    def split_head(self, next_host_time: float) -> list[tuple[Sentence, float]]:
        """Take off the untimed sentences after the last timed one that belong to the next
        cycle: those after the longest silence between this epoch's last timed sentence and the
        next cycle's first. A receiver sends a cycle as one burst, so a VTG that leads a cycle
        arrives after the pause, a GSA that ends one before it. Without a pause (a recorded file,
        one read) they stay here, as gpsd keeps them."""
        lo = self.last_timed
        if lo < 0 or lo == len(self.parts) - 1:
            return []
        times = [*self.hosts[lo:], next_host_time]
        best, at = 0.0, len(times) - 2  # ties go to the tail: the longest gap found last
        for i in range(len(times) - 2, -1, -1):
            gap = times[i + 1] - times[i]
            if gap > best:
                best, at = gap, i
        cut = lo + 1 + at
        if at == len(times) - 2 or best <= 0.0:
            return []
        head = list(zip(self.parts[cut:], self.hosts[cut:], strict=True))
        del self.parts[cut:], self.hosts[cut:]
        self.kinds = {p.kind for p in self.parts}
        self.host_time = self.hosts[-1]
        return head


_DAY_US = 86_400 * 1_000_000


class EpochAssembler:
    """Merges the sentences of one receiver cycle into one :class:`GpsFix`.

    A cycle is the run of sentences with the same UTC time; GSA and VTG carry none. A timed
    sentence of a kind the open cycle already holds starts a new cycle even with the same time
    (counted ``repeated_time``): a receiver that repeats its time without a new fix must not
    have a later "no fix" hidden behind the first sentence of that time.

    The fix is emitted as soon as the cycle's last sentence arrives, that kind being learnt from
    the cycles before (gpsd does the same); otherwise when the next cycle starts. A kind is
    learnt as the end only if two cycles in a row end with it and it occurs once in the cycle
    (a GN receiver's three GSAs end a cycle: the first must not emit it). The cycle's first kind
    is learnt too: when it is untimed (a receiver that leads with VTG), its arrival closes the
    open cycle, so a VTG is never merged into the fix before it. Where an untimed sentence
    between two cycles belongs is decided by the pause before it (:meth:`_Epoch.split_head`),
    and, after a cycle already emitted at its learnt end, by the DOPs a GSA shares with that
    cycle's GGA (:meth:`_still_of`).

    A sentence of an already emitted cycle reopens it, and the refined fix is emitted again
    with the same time, a higher ``revision`` and the ``host_time`` of its first emission (it
    is not fresher data). A time that goes backwards starts a new cycle and is counted."""

    def __init__(self) -> None:
        self.stats: Counter[str] = Counter()
        self.forget()

    def forget(self) -> None:
        """Drop the open cycle and everything learnt (after a reconnect: maybe another
        receiver, another cycle order, another day). ``stats`` are kept."""
        self._cur: _Epoch | None = None
        self._pending: list[tuple[Sentence, float]] = []
        self._ender = ""
        self._end_candidate = ""
        self._starter = ""
        self._start_candidate = ""
        self._date: dt.date | None = None
        self._last_time: int | None = None

    def push(self, s: Sentence, host_time: float) -> list[GpsFix]:
        out: list[GpsFix] = []
        cur = self._cur
        if s.kind in UNTIMED_KINDS:
            if cur is not None and not cur.emitted:
                if s.kind == self._starter:
                    out.append(self._emit(cur))  # the next cycle has begun
                    self._hold(s, host_time)
                    return out
                if len(cur.parts) >= MAX_EPOCH_PARTS:
                    self.stats["epoch_overflow"] += 1
                    return out
                cur.add(s, host_time)
                if s.kind == self._ender:
                    out.append(self._emit(cur))
            elif cur is not None and self._still_of(cur, s):
                if len(cur.parts) >= MAX_EPOCH_PARTS:
                    self.stats["epoch_overflow"] += 1
                    return out
                self.stats["refined"] += 1
                cur.add(s, host_time)  # reopened: emitted again, refined, when the next begins
            else:
                self._hold(s, host_time)
            return out
        same = cur is not None and s.time_us == cur.key and s.kind not in cur.kinds
        if cur is not None and not same and s.time_us is not None and s.time_us == cur.key:
            self.stats["repeated_time"] += 1
            log.debug("nmea_repeated_time", kind=s.kind, time_us=s.time_us)
        if same:
            assert cur is not None
            if cur.emitted:
                self.stats["refined"] += 1
            if len(cur.parts) + len(self._pending) >= MAX_EPOCH_PARTS:
                self.stats["epoch_overflow"] += 1
                self._pending.clear()
                return out
            for p, t in self._pending:
                cur.add(p, t)
            self._pending.clear()
        else:
            head: list[tuple[Sentence, float]] = []
            if cur is not None:
                if not cur.emitted:
                    head = cur.split_head(host_time)
                    out.append(self._emit(cur))
                self._learn_ender(cur)
            cur = self._cur = _Epoch(s.time_us)
            for p, t in [*head, *self._pending]:
                cur.add(p, t)
            self._pending.clear()
            self._learn_starter(cur.parts[0].kind if cur.parts else s.kind)
        cur.add(s, host_time)
        if s.kind == self._ender:
            out.append(self._emit(cur))
        return out

    def _still_of(self, cur: _Epoch, s: Sentence) -> bool:
        """Whether an untimed sentence that arrives after ``cur`` was emitted at its learnt end
        is still ``cur``'s, by the evidence the sentences carry. A u-blox GN receiver sends RMC,
        GGA and, every few cycles, its GSAs after the GGA; the GSAs carry that cycle's DOPs (a
        HDOP of 28.64 after a GGA of 28.64, the next GGA saying 3.62). Given to the next cycle,
        their fix type 1 would refuse its valid fix. So a GSA is the emitted cycle's when its
        HDOP is that of the cycle's GGA, the learnt order does not start the next cycle with a
        GSA, and nothing is already held for the next cycle (sentences arrive in order)."""
        if s.kind != "GSA" or s.hdop is None or s.kind == self._starter or self._pending:
            return False
        gga = next((p for p in cur.parts if p.kind == "GGA"), None)
        return gga is not None and gga.hdop == s.hdop

    def _hold(self, s: Sentence, host_time: float) -> None:
        """Keep an untimed sentence for the cycle that has not started yet."""
        if len(self._pending) >= MAX_EPOCH_PARTS:
            self.stats["epoch_overflow"] += 1
            return
        self._pending.append((s, host_time))

    def _learn_ender(self, e: _Epoch) -> None:
        # Adopted only when two cycles in a row end with it: one cycle whose tail was lost to a
        # truncated sentence must not make every later fix leave before its RMC.
        kind = e.parts[-1].kind if e.parts else ""
        if sum(p.kind == kind for p in e.parts) > 1:
            kind = ""  # a kind sent several times a cycle cannot tell its end
        if kind and kind == self._end_candidate:
            self._ender = kind
        self._end_candidate = kind

    def _learn_starter(self, kind: str) -> None:
        if kind == self._start_candidate:
            self._starter = kind
        self._start_candidate = kind

    def flush(self) -> list[GpsFix]:
        """Emit the open cycle (end of a recording, or a device that went away)."""
        out: list[GpsFix] = []
        cur = self._cur
        for p, t in self._pending:
            if cur is None or cur.emitted:
                if cur is not None:
                    self._learn_ender(cur)
                cur = self._cur = _Epoch(None)
            cur.add(p, t)
        self._pending.clear()
        if cur is not None and not cur.emitted:
            out.append(self._emit(cur))
        self._cur = None
        return out

    def _emit(self, e: _Epoch) -> GpsFix:
        e.emitted = True
        fix = self._merge(e)
        if e.first_host_time is None:
            e.first_host_time = e.host_time
        else:
            fix = dataclasses.replace(fix, host_time=e.first_host_time)
        e.emissions += 1
        self.stats["fixes"] += 1
        if fix.valid:
            self.stats["valid_fixes"] += 1
        return fix

    def _merge(self, e: _Epoch) -> GpsFix:
        by: dict[str, Sentence] = {}
        for p in e.parts:
            by.setdefault(p.kind, p)  # the first of a kind; GSA x3 (one per system) agree on DOPs
        gga, rmc, gll = by.get("GGA"), by.get("RMC"), by.get("GLL")
        gsa, vtg, gst, zda = by.get("GSA"), by.get("VTG"), by.get("GST"), by.get("ZDA")

        date = (rmc.date if rmc else None) or (zda.date if zda else None)
        if e.key is not None:
            if date is None and self._date is not None:
                date = self._date
                if self._last_time is not None and e.key < self._last_time - _DAY_US // 2:
                    date = date + dt.timedelta(days=1)  # midnight passed since the last date
            last = self._last_time
            if last is not None and last - _DAY_US // 2 <= e.key < last:  # not midnight
                self.stats["time_backwards"] += 1
                log.debug("nmea_time_backwards", was_us=self._last_time, now_us=e.key)
            self._last_time = e.key
        if date is not None:
            self._date = date

        gsas = [p for p in e.parts if p.kind == "GSA"]
        reason = _invalid_reason(gga, rmc, gll, vtg, gsas)
        pos = None
        if reason is None:
            for src in (gga, rmc, gll):
                if src is not None and src.lat is not None and src.lon is not None:
                    pos = src
                    break
            if pos is None:
                reason = "no_position"
        valid = pos is not None
        alt = gga.alt_m if (gga is not None and valid) else None
        if not valid:
            mode = 1
        elif any(g.fix_type in (2, 3) for g in gsas):
            mode = max(g.fix_type for g in gsas if g.fix_type in (2, 3))  # type: ignore[type-var]
        else:
            mode = 3 if alt is not None else 2
        speed = course = None
        if valid:
            for src in (rmc, vtg):
                if src is not None and speed is None:
                    speed = src.speed_mps
                if src is not None and course is None:
                    course = src.course_deg
        talker = e.parts[0].talker if e.parts else ""
        return GpsFix(
            host_time=e.host_time,
            time_us=e.key,
            date=date,
            valid=valid,
            mode=mode,
            lat=pos.lat if pos else None,
            lon=pos.lon if pos else None,
            alt_m=alt,
            geoid_sep_m=gga.geoid_sep_m if gga else None,
            quality=gga.quality if gga else None,
            satellites=gga.satellites if gga else None,
            hdop=(gga.hdop if gga and gga.hdop is not None else (gsa.hdop if gsa else None)),
            pdop=gsa.pdop if gsa else None,
            vdop=gsa.vdop if gsa else None,
            speed_mps=speed,
            course_deg=course,
            std_lat_m=gst.std_lat_m if gst else None,
            std_lon_m=gst.std_lon_m if gst else None,
            std_alt_m=gst.std_alt_m if gst else None,
            invalid_reason=reason,
            talker=talker,
            sentences=tuple(p.kind for p in e.parts),
            revision=e.emissions,
        )


def _invalid_reason(
    gga: Sentence | None,
    rmc: Sentence | None,
    gll: Sentence | None,
    vtg: Sentence | None,
    gsas: list[Sentence],
) -> str | None:
    """Why the epoch holds no usable fix, or None. Any sentence saying "invalid" wins: a 3 m wide
    vehicle is better off without a position than with an estimated one. For GSA that is fix
    type 1 in every GSA of the epoch: a multi-constellation receiver sends one per system, and
    one system without satellites in use says 1 while the fix stands on the others."""
    if gga is not None and gga.quality not in VALID_GGA_QUALITY:
        return f"gga_quality_{gga.quality}"
    for s in (rmc, gll):
        if s is None:
            continue
        if s.status != "A":
            return f"{s.kind.lower()}_status_{s.status or 'empty'}"
        if s.faa_mode in INVALID_FAA_MODES:
            return f"{s.kind.lower()}_mode_{s.faa_mode}"
        if s.nav_status == "U":
            return f"{s.kind.lower()}_nav_status_U"
    if vtg is not None and vtg.faa_mode in INVALID_FAA_MODES:
        return f"vtg_mode_{vtg.faa_mode}"
    if gsas and all(g.fix_type == 1 for g in gsas):
        return "gsa_fix_type_1"
    return None


# --- the whole chain ----------------------------------------------------------------------------


class NmeaDecoder:
    """Bytes in, fixes out. ``rejects`` counts dropped input by reason (framer reasons plus
    ``bad_field``, and ``decoder_error`` for a sentence that made the field parser fail in a way
    it does not expect: a bug, logged with its traceback, that costs one sentence, not the
    stream); ``stats`` counts sentences by kind, ignored kinds and assembler events."""

    def __init__(self, max_len: int = MAX_SENTENCE, comments: bool = False) -> None:
        self.framer = NmeaFramer(max_len, comments)
        self.assembler = EpochAssembler()
        self.rejects = self.framer.rejects
        self.stats: Counter[str] = Counter()
        self.sentences = 0  # checksum-verified sentences framed: proof of the right line speed

    def feed(self, data: bytes, host_time: float) -> list[GpsFix]:
        out: list[GpsFix] = []
        lines = self.framer.feed(data)
        self.sentences += len(lines)
        for line in lines:
            try:
                s = parse_sentence(line)
            except ValueError as exc:
                self.rejects["bad_field"] += 1
                log.debug("nmea_bad_field", sentence=line, error=str(exc))
                continue
            except Exception as exc:  # a parser bug must cost one sentence, not the driver
                self.rejects["decoder_error"] += 1
                log.exception("nmea_decoder_error", sentence=line, error=repr(exc))
                continue
            if s is None:
                self.stats["ignored"] += 1
                continue
            self.stats[s.kind] += 1
            out.extend(self.assembler.push(s, host_time))
        return out

    def flush(self) -> list[GpsFix]:
        return self.assembler.flush()

    def reset(self) -> None:
        """After a reconnect: drop the partial line, the open epoch and what was learnt about
        the receiver (call :meth:`flush` first to keep the open epoch)."""
        self.framer.reset()
        self.assembler.forget()
