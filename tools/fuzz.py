"""Mutation campaign over the device decoders: the real recordings in, hostile variants out.

    python -m tools.fuzz                          # from the checkout: 20 000 inputs a family
    python -m tools.fuzz --family nmea --inputs 1000000 --seed 1
    nice -n 19 python -m tools.fuzz --inputs 1000000 --save tests/data/fuzz

Every decoder entry point is driven twice per input: the path a driver takes (the family's
stream decoder of :mod:`augv.core.streams` in uneven reads, streaming: NMEA's ``NmeaDecoder``,
LMS2xx's ``Framer`` + ``decode_reply``, CoLa's framer and parser of the dialect +
``decode_telegram`` + ``to_scan``; CAN ``CanCodec.decode`` + ``e2e.check``) and the path of
``augv decode`` (the family's records, :data:`augv.core.families.FAMILIES`). The contract
checked on every input:

- no exception leaves a decoder, and no ``decoder_error`` reject (a catch-all that fired is a
  bug found, not a success);
- no corrupt frame yields a message: every sentence, telegram or payload a framer passes has a
  good checksum, computed here independently;
- what comes out is plausible (docs/decoding.md, "Plausibility"): a scan's angles finite and
  strictly increasing within the field it reports, its ranges finite, positive and within the
  device family's reach, NaN exactly where a beam has a reason; a fix within latitude and
  longitude bounds, with a sane date and time of day; a CAN signal either within the DBC's range
  or listed in ``out_of_range``; an accepted E2E frame has the right CRC and counter step;
- the records are JSON without NaN or infinity, as ``augv decode`` prints them.

Inputs are mutated from seeds taken from ``tests/data`` (the gpsd logs, the SICK telegrams, the
CAN session), and mutations reach past the framers: a mutated NMEA sentence gets its checksum
recomputed, an LMS2xx telegram its length and CRC, a CoLa B frame its length and XOR, a CAN frame
of a protected message its CRC-8; some pieces are left raw so the framers are attacked too. A
failing input is minimised (pieces dropped, then the bytes, fields or tokens of each piece) to a
small reproducer, and with ``--save`` written to the corpus that ``tests/test_fuzz_corpus.py``
replays in the normal test run.

Why a tool of its own rather than atheris or HypoFuzz: the mutations that matter are structural
(a field of an NMEA sentence, a token of CoLa A, a count word of LMS2xx, each with its checksum
made good again), which a byte-level fuzzer finds only by luck, since each checksum
stops a mutated frame before the code behind it; the invariants need the decoded objects of two
paths, not just "did not crash"; and a run is a pure function of its seed, with nothing but the
project's own dependencies. atheris mutates bytes and needs a libFuzzer build; HypoFuzz would need
each of these structures written as hypothesis strategies first, the recordings fed in as
explicit examples.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import logging
import math
import random
import re
import struct
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from augv.app import log as augv_log
from augv.core import families
from augv.core.protocols import cola as C
from augv.core.protocols import e2e
from augv.core.protocols import lms2xx as L
from augv.core.protocols import nmea as N
from augv.core.protocols.scan import BeamReason, Scan
from augv.core.streams.base import Withheld
from augv.core.streams.cola import ColaStream
from augv.core.streams.lms2xx import Lms2xxStream
from augv.core.streams.nmea import NmeaStream

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
CORPUS = DATA / "fuzz"
FAMILIES = (*families.byte_families(), "can")

# A piece of an input: raw bytes sent as they are, or the inside of a frame that the family's
# ``render`` frames with a good checksum (and length).
RAW, FRAMED = "raw", "framed"


@dataclass
class Piece:
    how: str  # RAW or FRAMED
    body: Any  # bytes (NMEA body between $ and *, LMS2xx addr..status, CoLa B payload),
    # list[bytes] (CoLa A tokens) or tuple[int, bytes] (CAN identifier, data)


Case = list[Piece]


# --- independent checks (not the decoders' own code) ------------------------------------------


def xor8(data: bytes) -> int:
    """The XOR of every byte: the NMEA checksum, the CoLa B check byte."""
    x = 0
    for b in data:
        x ^= b
    return x


def nmea_sentence_ok(s: str) -> bool:
    """``$body*HH`` with the XOR of body in HH."""
    m = re.fullmatch(r"\$([ -~]*)\*([0-9A-Fa-f]{2})", s)
    return m is not None and xor8(m.group(1).encode()) == int(m.group(2), 16)


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850, bit by bit (poly 0x1D, init 0xFF, xor-out 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def _finite(v: object) -> bool:
    return not isinstance(v, float) or math.isfinite(v)


def scan_problems(scan: Scan, max_range_m: float, field_rad: tuple[float, float]) -> list[str]:
    """Plausibility of one scan; ``field_rad`` bounds the angles the scanner can report."""
    out: list[str] = []
    n = scan.n_beams
    for name in ("angles", "ranges", "reasons"):
        a = getattr(scan, name)
        if a.shape != (n,):
            out.append(f"scan_shape: {name} {a.shape} for {n} beams")
    for name in ("intensities", "beam_flags"):
        a = getattr(scan, name)
        if a is not None and a.shape != (n,):
            out.append(f"scan_shape: {name} {a.shape} for {n} beams")
    if out:
        return out
    a = scan.angles
    if not np.isfinite(a).all():
        out.append("scan_angles: not finite")
    elif n > 1 and not (np.diff(a) > 0).all():
        out.append("scan_angles: not strictly increasing")
    elif n and (a[0] < field_rad[0] - 1e-9 or a[-1] > field_rad[1] + 1e-9):
        out.append(f"scan_angles: {a[0]}..{a[-1]} outside the field {field_rad}")
    elif n and a[-1] - a[0] > 2 * math.pi + 1e-9:
        out.append("scan_angles: more than a full circle")
    known = {int(r) for r in BeamReason}
    if not set(np.unique(scan.reasons).tolist()) <= known:
        out.append("scan_reasons: unknown reason code")
    nan = np.isnan(scan.ranges)
    if not (nan == (scan.reasons != BeamReason.VALID)).all():
        out.append("scan_ranges: NaN where a beam is valid, or a number where it has a reason")
    r = scan.ranges[~nan]
    if not np.isfinite(r).all():
        out.append("scan_ranges: infinite")
    elif r.size and (r.min() < 0.0 or r.max() > max_range_m):
        out.append(f"scan_ranges: {r.min()}..{r.max()} m outside 0..{max_range_m} m")
    return out


def fix_problems(f: N.GpsFix) -> list[str]:
    out: list[str] = []
    if f.mode not in (1, 2, 3):
        out.append(f"fix_mode: {f.mode}")
    if f.valid != (f.lat is not None and f.lon is not None):
        out.append("fix_valid: a position without validity or validity without a position")
    if f.valid and f.mode < 2:
        out.append("fix_valid: valid with mode 1")
    if f.valid == (f.invalid_reason is not None):
        out.append("fix_reason: invalid_reason does not match validity")
    if f.lat is not None and not -90.0 <= f.lat <= 90.0:
        out.append(f"fix_lat: {f.lat}")
    if f.lon is not None and not -180.0 <= f.lon <= 180.0:
        out.append(f"fix_lon: {f.lon}")
    if f.time_us is not None and not 0 <= f.time_us < 86_401_000_000:
        out.append(f"fix_time: {f.time_us} us")
    if f.date is not None and not dt.date(1980, 1, 6) <= f.date <= dt.date(2099, 12, 31):
        out.append(f"fix_date: {f.date}")
    for name in (
        "alt_m",
        "geoid_sep_m",
        "hdop",
        "pdop",
        "vdop",
        "speed_mps",
        "course_deg",
        "std_lat_m",
        "std_lon_m",
        "std_alt_m",
    ):
        if not _finite(getattr(f, name)):
            out.append(f"fix_number: {name} = {getattr(f, name)}")
    if f.revision < 0:
        out.append("fix_revision: negative")
    return out


def record_problems(
    recs: list[dict[str, object]], rejects: dict[str, int], outcomes: Counter[str]
) -> list[str]:
    out: list[str] = []
    outcomes.update(str(r["type"]) for r in recs)
    outcomes.update(f"reject {k}" for k in rejects)
    try:
        json.dumps(recs, allow_nan=False)
    except (ValueError, TypeError) as exc:
        out.append(f"records_json: {exc}")
    if not all(isinstance(v, int) and v > 0 for v in rejects.values()):
        out.append(f"records_rejects: {rejects}")
    if "decoder_error" in rejects:
        out.append("decoder_error: the catch-all fired (a decoder bug)")
    return out


def _chunks(data: bytes, rng: random.Random) -> Iterable[bytes]:
    """``data`` in uneven reads, as a serial port or a socket delivers it."""
    i = 0
    while i < len(data):
        n = rng.choice((1, 2, 7, 64, 512, 4096, 1 << 20))
        yield data[i : i + n]
        i += n


# --- generic mutations --------------------------------------------------------------------------


INTERESTING_U16 = (
    0, 1, 2, 0x7F, 0x80, 0xFF, 0x100, 8181, 8182, 8183, 8189, 8190, 8191, 8192, 8000, 8001,
    16000, 16373, 16374, 16375, 16383, 16384, 32000, 32758, 32759, 32767, 32768, 0xFFFE, 0xFFFF,
)
INTERESTING_U32 = (0, 1, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 3_600_000, 0xFFC92230, 65536)
INTERESTING_F32 = (
    0.0, -0.0, 1.0, 2.0, 0.5, -1.0, 3.0, 1e-45, 1e24, 9.746964420642948e24, 3.4e38, math.inf,
    -math.inf, math.nan,
)


def mutate_bytes(rng: random.Random, data: bytes, others: Sequence[bytes] = ()) -> bytes:
    b = bytearray(data)
    for _ in range(rng.choice((1, 1, 1, 2, 3, 8))):
        op = rng.randrange(10)
        n = len(b)
        if op == 0 and n:
            b[rng.randrange(n)] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            b[rng.randrange(n)] = rng.randrange(256)
        elif op == 2:
            at = rng.randrange(n + 1)
            b[at:at] = bytes(rng.randrange(256) for _ in range(rng.choice((1, 2, 4, 16))))
        elif op == 3 and n:
            at = rng.randrange(n)
            del b[at : at + rng.choice((1, 2, 4, 16, 64))]
        elif op == 4 and n:
            at = rng.randrange(n)
            k = rng.choice((1, 2, 4, 16, 64))
            b[at:at] = b[at : at + k]
        elif op == 5 and n >= 2:
            at = rng.randrange(n - 1)
            v = rng.choice(INTERESTING_U16)
            b[at : at + 2] = struct.pack(rng.choice(("<H", ">H")), v)
        elif op == 6 and n >= 4:
            at = rng.randrange(n - 3)
            b[at : at + 4] = struct.pack(rng.choice(("<I", ">I")), rng.choice(INTERESTING_U32))
        elif op == 7 and n >= 4:
            at = rng.randrange(n - 3)
            b[at : at + 4] = struct.pack(">f", rng.choice(INTERESTING_F32))
        elif op == 8 and others:
            other = rng.choice(others)
            if other:
                i = rng.randrange(len(other))
                at = rng.randrange(n + 1)
                b[at : at + rng.randrange(64)] = other[i : i + rng.randrange(1, 256)]
        elif op == 9 and n:
            del b[rng.randrange(n) :]  # cut short
    return bytes(b)


def ddmin(items: list[Any], fails: Callable[[list[Any]], bool], budget: list[int]) -> list[Any]:
    """Zeller's delta debugging: a smaller list for which ``fails`` still holds."""
    n = 2
    while len(items) >= 2 and budget[0] > 0:
        size = max(1, len(items) // n)
        reduced = False
        for start in range(0, len(items), size):
            if budget[0] <= 0:
                break
            candidate = items[:start] + items[start + size :]
            budget[0] -= 1
            if candidate and fails(candidate):
                items, n, reduced = candidate, max(n - 1, 2), True
                break
        if not reduced:
            if size == 1:
                break
            n = min(len(items), 2 * n)
    return items


def simplify(
    items: list[Any], plain: Any, fails: Callable[[list[Any]], bool], budget: list[int]
) -> list[Any]:
    """``items`` with as many runs as possible replaced by ``plain`` (a zero byte, an empty
    field), ``fails`` still holding: what is left is what the failure needs."""
    size = max(1, len(items) // 2)
    while budget[0] > 0:
        for start in range(0, len(items), size):
            if budget[0] <= 0:
                break
            run = items[start : start + size]
            if all(x == plain for x in run):
                continue
            candidate = items[:start] + [plain] * len(run) + items[start + size :]
            budget[0] -= 1
            if fails(candidate):
                items = candidate
        if size == 1:
            break
        size //= 2
    return items


# --- targets ------------------------------------------------------------------------------------


class Target:
    """One decoder family: seeds, mutations, framing, the checks, the corpus format."""

    name = ""
    ext = ".bin"

    def __init__(self) -> None:
        self.seeds: list[Case] = []
        self.outcomes: Counter[str] = Counter()  # how deep inputs got: messages, rejects

    def render(self, case: Case) -> Any:
        return b"".join(self.render_piece(p) for p in case)

    def render_piece(self, p: Piece) -> bytes:
        raise NotImplementedError

    def mutate_piece(self, rng: random.Random, p: Piece) -> Piece:
        raise NotImplementedError

    def check(self, data: Any) -> list[str]:
        """Invariant breaks of one rendered input; a decoder exception propagates."""
        raise NotImplementedError

    def shrink_units(
        self, p: Piece
    ) -> tuple[list[Any], Callable[[list[Any]], Piece], Any] | None:
        """The parts of a piece the minimiser may drop or make plain, how to rebuild the piece,
        and the plain part."""
        if isinstance(p.body, bytes):
            return list(p.body), lambda u: Piece(p.how, bytes(u)), 0
        return None

    def mutate(self, rng: random.Random) -> Case:
        case = [Piece(p.how, p.body) for p in rng.choice(self.seeds)]
        if rng.random() < 0.1:  # a splice of two seeds
            case += [Piece(p.how, p.body) for p in rng.choice(self.seeds)]
        for _ in range(rng.choice((1, 1, 2, 3))):
            op = rng.random()
            i = rng.randrange(len(case))
            if op < 0.80:
                case[i] = self.mutate_piece(rng, case[i])
            elif op < 0.88 and len(case) > 1:
                del case[i]
            elif op < 0.94:
                case.insert(rng.randrange(len(case) + 1), case[i])
            else:  # the piece's bytes as they are, checksum and all, then mutated raw
                raw = self.render_piece(case[i])
                case[i] = Piece(RAW, mutate_bytes(rng, raw) if isinstance(raw, bytes) else raw)
        return case

    def to_file(self, data: Any) -> bytes:
        return bytes(data)

    def from_file(self, blob: bytes) -> Any:
        return blob


def _raw_seed_pieces(blob: bytes) -> Case:
    return [Piece(RAW, blob)]


# NMEA -------------------------------------------------------------------------------------------

NMEA_TOKENS = (
    b"", b"0", b"-0", b"-1", b"1", b"2", b"3", b"6", b"7", b"8", b"99", b"1e9", b"1e400",
    b"nan", b"inf", b"-inf", b"0x1F", b"1_0", b" 1", b"1.", b".5", b"..", b".", b"-", b"+",
    b"235960", b"235960.999", b"240000", b"235959.9999999", b"999999", b"000000", b"9999.9999",
    b"18000.0000", b"17959.9999", b"9000.0000", b"8959.9999", b"0000.0000", b"A", b"V", b"N",
    b"S", b"E", b"W", b"U", b"M", b"T", b"K", b"010170", b"311299", b"060180", b"290200",
    b"290201", b"320199", b"2022", b"0000", b"1979", b"2100", b"10000", b"12", b"13", b"31",
    b"32",
)


class NmeaTarget(Target):
    name = "nmea"
    ext = ".nmea"

    def __init__(self) -> None:
        super().__init__()
        self.bodies: list[bytes] = []
        for path in sorted((DATA / "gps").glob("*.log")):
            lines = path.read_bytes().split(b"\n")
            pieces: Case = []
            for raw in lines:
                line = raw.rstrip(b"\r")
                m = re.fullmatch(rb"\$([ -~]*)\*([0-9A-Fa-f]{2})", line)
                if m and xor8(m.group(1)) == int(m.group(2), 16):
                    pieces.append(Piece(FRAMED, m.group(1)))
                    self.bodies.append(m.group(1))
                elif line and not line.startswith(b"#"):
                    pieces.append(Piece(RAW, raw + b"\n"))
            for start in range(0, len(pieces), 3):  # windows of one to a few cycles
                self.seeds.append(pieces[start : start + 12])
        self.seeds = [s for s in self.seeds if s]

    def render_piece(self, p: Piece) -> bytes:
        if p.how == RAW:
            return bytes(p.body)
        return b"$" + p.body + b"*%02X\r\n" % xor8(p.body)

    def mutate_piece(self, rng: random.Random, p: Piece) -> Piece:
        if p.how == RAW:
            return Piece(RAW, mutate_bytes(rng, p.body))
        fields = p.body.split(b",")
        op = rng.random()
        if op < 0.55:
            i = rng.randrange(len(fields))
            tok = rng.choice(NMEA_TOKENS)
            if rng.random() < 0.2:
                tok = b"9" * rng.randrange(1, 60)
            fields[i] = tok
        elif op < 0.65:
            i = rng.randrange(len(fields))
            del fields[i]
        elif op < 0.72:
            i = rng.randrange(len(fields) + 1)
            fields.insert(i, rng.choice(NMEA_TOKENS))
        elif op < 0.80:  # another talker or kind
            addr = fields[0]
            if len(addr) == 5:
                if rng.random() < 0.5:
                    addr = rng.choice((b"GP", b"GN", b"GL", b"BD", b"XX", b"P", b"gp")) + addr[2:]
                else:
                    kinds = (b"GGA", b"RMC", b"GLL", b"GSA", b"VTG", b"GST", b"ZDA", b"GSV")
                    addr = addr[:2] + rng.choice(kinds)
            fields[0] = addr
        elif op < 0.88:  # a field of another real sentence
            other = rng.choice(self.bodies).split(b",")
            fields[rng.randrange(len(fields))] = rng.choice(other)
        else:
            return Piece(FRAMED, mutate_bytes(rng, p.body, self.bodies))
        return Piece(FRAMED, b",".join(fields))

    def check(self, data: bytes) -> list[str]:
        out: list[str] = []
        # the driver's path: uneven reads, host time advancing, the framer's every sentence
        # checked for its checksum
        stream = NmeaStream()
        dec = stream.decoder
        framed: list[str] = []
        real_feed = dec.framer.feed

        def spy(chunk: bytes) -> list[str]:
            got = real_feed(chunk)
            framed.extend(got)
            return got

        dec.framer.feed = spy  # type: ignore[method-assign]
        rng = random.Random(len(data))
        fixes: list[N.GpsFix] = []
        for k, chunk in enumerate(_chunks(data, rng)):
            fixes += stream.feed(chunk, float(k))
        fixes += stream.flush()
        for s in framed:
            if not nmea_sentence_ok(s):
                out.append(f"nmea_frame: a sentence with a bad checksum passed: {s!r}")
        for f in fixes:
            out += fix_problems(f)
        if "decoder_error" in dec.rejects:
            out.append("decoder_error: the catch-all fired (a decoder bug)")
        recs, rejects = families.FAMILIES["nmea"].decoder()(data)
        out += record_problems(recs, rejects, self.outcomes)
        return out

    def shrink_units(
        self, p: Piece
    ) -> tuple[list[Any], Callable[[list[Any]], Piece], Any] | None:
        if p.how == FRAMED:
            return list(p.body.split(b",")), lambda u: Piece(FRAMED, b",".join(u)), b""
        return super().shrink_units(p)


# LMS2xx -----------------------------------------------------------------------------------------


class Lms2xxTarget(Target):
    name = "lms2xx"

    def __init__(self) -> None:
        super().__init__()
        self.inners: list[bytes] = []
        for path in sorted((DATA / "sick").glob("lms2xx_*.bin")):
            blob = path.read_bytes()
            f = L.Framer()
            case: Case = []
            for ev in f.feed(blob) + f.expire():
                if isinstance(ev, L.Telegram):
                    inner = ev.raw[1:2] + ev.raw[4:-2]  # addr, cmd..status
                    case.append(Piece(FRAMED, inner))
                    self.inners.append(inner)
                else:
                    case.append(Piece(RAW, bytes([L.ACK if isinstance(ev, L.Ack) else L.NAK])))
            if not case:
                case = _raw_seed_pieces(blob)
            for start in range(0, len(case), 2):  # a telegram or two, with what is around
                self.seeds.append(case[start : start + 2])
        f4 = next(i for i in self.inners if i[1] == 0xF4)
        self.config = f4

    def render_piece(self, p: Piece) -> bytes:
        if p.how == RAW:
            return bytes(p.body)
        inner = p.body
        if len(inner) < 2:
            return bytes([L.STX]) + inner
        body = inner[1:]
        head = bytes([L.STX, inner[0]]) + struct.pack("<H", len(body) & 0xFFFF)
        frame = head + body
        return frame + struct.pack("<H", L.crc(frame))

    def mutate_piece(self, rng: random.Random, p: Piece) -> Piece:
        if p.how == RAW:
            return Piece(RAW, mutate_bytes(rng, p.body))
        b = bytearray(p.body)
        op = rng.random()
        if op < 0.35 and len(b) >= 5 and b[1] == 0xB0:  # scan values
            for _ in range(rng.choice((1, 3, 20, 400))):
                at = 4 + 2 * rng.randrange(max(1, (len(b) - 5) // 2))
                b[at : at + 2] = struct.pack("<H", rng.choice(INTERESTING_U16))
        elif op < 0.50 and len(b) >= 4 and b[1] == 0xB0:  # the count word
            n = rng.choice((*L.VARIANT_BY_COUNT, 0, 1, 100, 102, 1023, (len(b) - 5) // 2))
            unit = rng.randrange(4)
            part = rng.choice((0, 0, 0, 1, 2, 3))
            b[2:4] = struct.pack("<H", (n & 0x3FF) | (part << 11) | (unit << 14))
        elif op < 0.58:  # another reply code
            if len(b) >= 2:
                b[1] = rng.choice((0xA0, 0xB0, 0xB1, 0xBA, 0xBB, 0xF4, 0xF7, 0x92, 0x00, 0xFF))
        elif op < 0.66:  # a configuration reply with another mode or unit
            cfg = bytearray(self.config)
            cfg[2 + L.CONFIG_MODE_INDEX] = rng.choice((0, 1, 2, 3, 4, 5, 6, 0x0F, 0x3F, 0xFF))
            cfg[2 + L.CONFIG_UNIT_INDEX] = rng.choice((0, 1, 2, 3, 0xFF))
            if rng.random() < 0.3:
                cfg[1] = 0xF7
                cfg[2:2] = b"\x01"
            b = cfg
        elif op < 0.70 and len(b) >= 1:  # another address
            b[0] = rng.choice((0x00, 0x80, 0x81, 0x02, 0x06))
        else:
            return Piece(FRAMED, mutate_bytes(rng, bytes(b), self.inners))
        return Piece(FRAMED, bytes(b))

    def check(self, data: bytes) -> list[str]:
        out: list[str] = []
        rng = random.Random(len(data))
        # the driver's decoder, streaming: the mode of the stream's configuration replies (the
        # recordings' before the first), a mode it cannot decode leaving scans undecoded
        dec = Lms2xxStream(L.DEFAULT_MEASURING_MODE)
        dec.state("streaming")
        telegrams = _spy_framer(dec.framer, ("feed", "expire"))
        events = []
        for chunk in _chunks(data, rng):
            events += dec.feed(chunk, 1.0)
        events += dec.expire()
        for ev in telegrams:
            if isinstance(ev, L.Telegram) and (
                L.crc_reference(ev.raw[:-2]) != ev.raw[-2] | (ev.raw[-1] << 8)
            ):
                out.append("lms2xx_frame: a telegram with a bad CRC passed")
        for ev in events:
            msg = ev.scan if isinstance(ev, Withheld) else ev
            if isinstance(msg, Scan):
                unit = {"cm": 0, "mm": 1, "dm": 2}[str(msg.extra["unit"])]
                largest = L.max_range_m(unit, int(msg.extra["measuring_mode"]))  # type: ignore[arg-type]
                if largest is None or largest > L.MAX_RANGE_M:
                    out.append(f"lms2xx_range: no or too large a bound {largest}")
                    largest = L.MAX_RANGE_M
                out += scan_problems(msg, largest, (-math.pi / 2, math.pi / 2))
        if "decoder_error" in dec.rejects:
            out.append("decoder_error: the catch-all fired (a decoder bug)")
        # as augv decode reads it: the mode from the stream, and now and then one given
        modes = (None, rng.randrange(7)) if rng.random() < 0.25 else (None,)
        for measuring_mode in modes:
            decode: Any = families.FAMILIES["lms2xx"].decoder()  # takes augv decode's mode
            recs, rejects = decode(data, measuring_mode=measuring_mode)
            out += record_problems(recs, rejects, self.outcomes)
        return out


# CoLa -------------------------------------------------------------------------------------------

COLA_TOKENS = (
    b"0", b"1", b"2", b"10", b"FF", b"FFFF", b"10000", b"FFFFFFFF", b"7FFFFFFF", b"80000000",
    b"10F", b"21D", b"3F800000", b"40000000", b"3F000000", b"69010000", b"7F800000",
    b"FF800000", b"7FC00000", b"00000001", b"7F7FFFFF", b"C0000000", b"-1", b"+1",
    b"-2147483648", b"+2147483647", b"+99999999999", b"-99999999999", b"F" * 9, b"F" * 20, b"",
    b"x", b"DIST1", b"DIST2", b"RSSI1", b"0x1", b"1_0", b"\t1", b"FFF92230", b"FFC92230",
    b"2710", b"1388", b"0000", b"36EE80",
)


def _cola_seed_scans() -> list[bytes]:
    """Simulated LMDscandata telegrams (CoLa A and B) with RSSI, a name and a time block."""
    layout = C.ScanLayout(count=31, step=10000, start_angle=-450000)
    ranges = np.linspace(0.5, 30.0, 31)
    ranges[3] = math.nan
    rssi = np.arange(31) * 7
    out = []
    for dialect in (C.COLA_A, C.COLA_B):
        out.append(
            dialect.scandata(
                layout,
                ranges,
                0xFFFF,
                7,
                0xFFFFFFF0,
                0xFFFFFFFF,
                rssi=rssi,
                time_block=(1970, 1, 1, 2, 55, 34, 889000),
                name="sim scanner",
                kind="sRA",
            )
        )
    return out


class ColaATarget(Target):
    name = "cola-a"

    def __init__(self) -> None:
        super().__init__()
        sick = DATA / "sick"
        frames = [
            (sick / "colaa_tim55x_sRA_271pts_dist_rssi.raw").read_bytes(),
            (sick / "colaa_tim55x_sSN_271pts_dist_rssi.raw").read_bytes(),
            _cola_seed_scans()[0],
            b"\x02sFA 5\x03",
            b"\x02sAN SetAccessMode 1\x03",
            b"\x02sEA LMDscandata 1\x03",
        ]
        for k, blob in enumerate(frames):
            payloads = C.FramerA().feed(blob)
            weight = 10 if k < 3 else 1  # scans are what matters most
            self.seeds += [[Piece(FRAMED, p.split(b" ")) for p in payloads]] * weight

    def render_piece(self, p: Piece) -> bytes:
        if p.how == RAW:
            return bytes(p.body)
        return b"\x02" + b" ".join(p.body) + b"\x03"

    def mutate_piece(self, rng: random.Random, p: Piece) -> Piece:
        if p.how == RAW:
            return Piece(RAW, mutate_bytes(rng, p.body))
        toks = list(p.body)
        for _ in range(rng.choice((1, 1, 2, 5))):
            op = rng.random()
            i = rng.randrange(len(toks)) if toks else 0
            if op < 0.3 and toks:
                toks[i] = rng.choice(COLA_TOKENS)
            elif op < 0.6 and toks:  # a number that parses, of the widths fields have
                v = rng.choice((*INTERESTING_U16, *INTERESTING_U32, rng.randrange(256)))
                toks[i] = format(v, "X").encode()
            elif op < 0.7 and toks:
                del toks[i]
            elif op < 0.8:
                toks.insert(i, rng.choice(COLA_TOKENS))
            elif op < 0.9 and toks:
                toks[i] = mutate_bytes(rng, toks[i])
            elif toks:  # a count that matches the values that follow, or nearly
                toks[i] = format(max(0, len(toks) - i - rng.randrange(30)), "X").encode()
        return Piece(FRAMED, toks)

    def check(self, data: bytes) -> list[str]:
        return _cola_check(data, C.COLA_A, self.outcomes)

    def shrink_units(
        self, p: Piece
    ) -> tuple[list[Any], Callable[[list[Any]], Piece], Any] | None:
        if p.how == FRAMED:
            return list(p.body), lambda u: Piece(FRAMED, list(u)), b"0"
        return super().shrink_units(p)


class ColaBTarget(Target):
    name = "cola-b"

    def __init__(self) -> None:
        super().__init__()
        sick = DATA / "sick"
        session = C.FramerB().feed((sick / "colab_lms111_session_first120frames.bin").read_bytes())
        single = C.FramerB().feed((sick / "colab_lms111_lmdscandata_single.bin").read_bytes())
        sim = C.FramerB().feed(_cola_seed_scans()[1])
        self.payloads = session + single + sim
        for start in range(0, len(session), 3):
            self.seeds.append([Piece(FRAMED, p) for p in session[start : start + 3]])
        for p in single + sim:
            self.seeds += [[Piece(FRAMED, p)]] * 30  # scans are what matters most

    def render_piece(self, p: Piece) -> bytes:
        if p.how == RAW:
            return bytes(p.body)
        return C.B_MAGIC + struct.pack(">I", len(p.body)) + p.body + bytes([xor8(p.body)])

    def mutate_piece(self, rng: random.Random, p: Piece) -> Piece:
        return Piece(p.how, mutate_bytes(rng, p.body, self.payloads))

    def check(self, data: bytes) -> list[str]:
        return _cola_check(data, C.COLA_B, self.outcomes)


def _cola_check(data: bytes, dialect: C.Dialect, outcomes: Counter[str]) -> list[str]:
    out: list[str] = []
    rng = random.Random(len(data))
    # the driver's decoder, streaming
    dec = ColaStream(dialect)
    dec.state("streaming")
    payloads = _spy_framer(dec.framer, ("feed",))
    events = []
    for chunk in _chunks(data, rng):
        events += dec.feed(chunk, 1.0)
    if dialect is C.COLA_B:
        # a payload is only passed with its XOR: find each in the input with its trailer
        for pl in payloads:
            frame = C.B_MAGIC + struct.pack(">I", len(pl)) + pl + bytes([xor8(pl)])
            if frame not in data:
                out.append("cola_frame: a payload passed without a good length and XOR")
    sd: C.ScanData | None = None
    for ev in events:
        if isinstance(ev, C.ScanData):
            sd = ev
            continue
        scan = ev.scan if isinstance(ev, Withheld) else ev
        if not isinstance(scan, Scan):
            continue
        assert sd is not None
        dist = sd.channel("DIST")
        assert dist is not None
        if dist.scale not in C.DIST_SCALES or dist.offset != 0.0:
            out.append(f"cola_scale: DIST scale {dist.scale}, offset {dist.offset} passed")
        first = math.radians(dist.start_angle / 10000.0 - 90.0)
        last = math.radians((dist.start_angle + (scan.n_beams - 1) * dist.step) / 10000.0 - 90.0)
        out += scan_problems(scan, C.MAX_RANGE_M, (first, last))
        if scan.n_beams and (scan.ranges[~np.isnan(scan.ranges)] <= 0).any():
            out.append("scan_ranges: a valid CoLa range of 0 m or less")
    if "decoder_error" in dec.rejects:
        out.append("decoder_error: the catch-all fired (a decoder bug)")
    recs, rejects = families.FAMILIES[dialect.family].decoder()(data)
    out += record_problems(recs, rejects, outcomes)
    return out


def _spy_framer(framer: Any, methods: tuple[str, ...]) -> list[Any]:
    """Everything ``framer``'s ``methods`` give from now on, in order (checked against the
    bytes independently)."""
    seen: list[Any] = []
    for name in methods:
        real = getattr(framer, name)

        def spy(*args: Any, real: Any = real) -> Any:
            got = real(*args)
            seen.extend(got)
            return got

        setattr(framer, name, spy)
    return seen


# CAN --------------------------------------------------------------------------------------------


def _dbc_ranges(path: Path) -> dict[int, dict[str, tuple[float, float]]]:
    """Signal ranges read from the DBC text itself (not through cantools)."""
    out: dict[int, dict[str, tuple[float, float]]] = {}
    frame_id = -1
    for line in path.read_text().splitlines():
        if m := re.match(r"BO_ (\d+) ", line):
            frame_id = int(m.group(1))
            out[frame_id] = {}
        elif m := re.match(r"\s*SG_ (\w+) .*\[([-\d.]+)\|([-\d.]+)\]", line):
            out[frame_id][m.group(1)] = (float(m.group(2)), float(m.group(3)))
    return out


class CanTarget(Target):
    name = "can"
    ext = ".log"

    def __init__(self) -> None:
        super().__init__()
        from augv.core.protocols.can import CanCodec
        from drivers.can_bus import CanConfig  # the bus settings (data ids, E2E) are the driver's

        self.codec = CanCodec()
        self.cfg = CanConfig()
        self.params = self.cfg.e2e_params()
        self.ids = {self.codec.frame_id(n): i for n, i in self.cfg.data_ids().items()}
        self.ranges = _dbc_ranges(Path(self.codec.path))
        frames = []
        for path in sorted((DATA / "can").glob("*.log")):
            frames += self.from_file(path.read_bytes())
        self.frames = frames
        for start in range(0, len(frames), 4):
            self.seeds.append([Piece(RAW, f) for f in frames[start : start + 16]])

    def render(self, case: Case) -> list[tuple[int, bytes]]:
        return [self.render_piece(p) for p in case]  # type: ignore[misc]

    def render_piece(self, p: Piece) -> tuple[int, bytes]:  # type: ignore[override]
        frame_id, data = p.body
        if p.how == FRAMED and frame_id in self.ids and len(data) == e2e.FRAME_LENGTH:
            did = self.ids[frame_id]
            data = bytes([crc8_j1850(bytes((did & 0xFF, did >> 8)) + data[1:])]) + data[1:]
        return frame_id, bytes(data)

    def mutate_piece(self, rng: random.Random, p: Piece) -> Piece:
        frame_id, data = p.body
        b = bytearray(data)
        op = rng.random()
        if op < 0.1:
            frame_id = rng.choice((*self.ids, 0x000, 0x7FF, rng.randrange(0x800)))
        elif op < 0.2 and b:  # the counter nibble
            b[1 % len(b)] = (b[1 % len(b)] & 0xF0) | rng.randrange(16)
        elif op < 0.3:
            b = bytearray(rng.choice(self.frames)[1])
        elif op < 0.4:
            b = b[: rng.randrange(10)] if rng.random() < 0.5 else b + bytes(rng.randrange(3))
        else:
            b = bytearray(mutate_bytes(rng, bytes(b)))
        how = FRAMED if rng.random() < 0.8 else RAW
        return Piece(how, (frame_id, bytes(b)))

    def check(self, frames: list[tuple[int, bytes]]) -> list[str]:
        out: list[str] = []
        states: dict[int, e2e.CheckState] = {}
        for frame_id, data in frames:
            if frame_id in self.ids:
                did = self.ids[frame_id]
                before = states.get(frame_id, e2e.CheckState())
                verdict, after = e2e.check(data, did, before, self.params)
                states[frame_id] = after
                self.outcomes[f"e2e {verdict.value}"] += 1
                if not isinstance(verdict, e2e.Verdict):
                    out.append(f"e2e_verdict: {verdict!r}")
                if after.counter is not None and not 0 <= after.counter < 16:
                    out.append(f"e2e_state: counter {after.counter}")
                if verdict.accepted:
                    good_crc = len(data) == 8 and data[0] == crc8_j1850(
                        bytes((did & 0xFF, did >> 8)) + data[1:]
                    )
                    step = None if before.counter is None else (data[1] - before.counter) % 16
                    if not good_crc:
                        out.append("e2e_accepted: a frame with a bad CRC")
                    if step is None or not 1 <= step <= self.params.max_delta:
                        out.append(f"e2e_accepted: counter step {step}")
                    if after.in_sequence <= self.params.sync_frames:
                        out.append("e2e_accepted: too soon after a re-synchronisation")
            decoded = self.codec.decode(frame_id, data)
            if decoded is None:
                self.outcomes["undecoded"] += 1
                continue
            self.outcomes["decoded" + (" out_of_range" if decoded.out_of_range else "")] += 1
            limits = self.ranges.get(frame_id, {})
            for sig, v in decoded.signals.items():
                if isinstance(v, str):
                    continue
                if not _finite(v):
                    out.append(f"can_signal: {decoded.name}.{sig} = {v}")
                lo, hi = limits.get(sig, (-math.inf, math.inf))
                outside = not lo <= v <= hi
                if outside != (sig in decoded.out_of_range):
                    out.append(f"can_range: {decoded.name}.{sig} = {v} vs [{lo}, {hi}]")
        return out

    def shrink_units(
        self, p: Piece
    ) -> tuple[list[Any], Callable[[list[Any]], Piece], Any] | None:
        return None

    def to_file(self, frames: list[tuple[int, bytes]]) -> bytes:
        lines = [f"({k:.6f}) vcan0 {i:03X}#{d.hex().upper()}" for k, (i, d) in enumerate(frames)]
        return ("\n".join(lines) + "\n").encode()

    def from_file(self, blob: bytes) -> list[tuple[int, bytes]]:
        out = []
        for line in blob.decode().splitlines():
            m = re.match(r"\(\S+\) \S+ ([0-9A-Fa-f]+)#([0-9A-Fa-f]*)", line)
            if m:
                out.append((int(m.group(1), 16), bytes.fromhex(m.group(2))))
        return out


TARGETS: dict[str, Callable[[], Target]] = {
    "nmea": NmeaTarget,
    "lms2xx": Lms2xxTarget,
    "cola-a": ColaATarget,
    "cola-b": ColaBTarget,
    "can": CanTarget,
}


# --- the campaign -------------------------------------------------------------------------------


def _signature(problems: list[str], exc: BaseException | None) -> str:
    if exc is not None:
        frames = traceback.extract_tb(exc.__traceback__)
        ours = [f for f in frames if "/augv/" in f.filename or "/drivers/" in f.filename]
        where = ours[-1] if ours else (frames[-1] if frames else None)
        loc = f"{Path(where.filename).name}:{where.lineno}" if where else "?"
        return f"exception {type(exc).__name__} at {loc}"
    return "invariant " + problems[0].split(":")[0]


def evaluate(target: Target, data: Any) -> tuple[str | None, str]:
    """(signature, message) of what goes wrong with ``data``, or (None, '')."""
    try:
        problems = target.check(data)
    except Exception as exc:
        return _signature([], exc), f"{type(exc).__name__}: {exc}"
    if problems:
        return _signature(problems, None), "; ".join(problems[:3])
    return None, ""


def minimise(target: Target, case: Case, signature: str, budget: int = 3000) -> Case:
    """A smaller case that fails with the same signature."""
    left = [budget]

    def fails(c: Case) -> bool:
        return evaluate(target, target.render(c))[0] == signature

    case = ddmin(case, fails, left)
    for i in range(len(case)):
        units = target.shrink_units(case[i])
        if units is None:
            continue
        parts, rebuild, plain = units

        def piece_fails(u: list[Any], i: int = i, rebuild: Any = rebuild) -> bool:
            return fails([*case[:i], rebuild(u), *case[i + 1 :]])

        parts = ddmin(parts, piece_fails, left)
        parts = simplify(parts, plain, piece_fails, left)
        case[i] = rebuild(parts)
    return case


@dataclass
class Finding:
    signature: str
    message: str
    data: Any
    count: int = 1


@dataclass
class Report:
    family: str
    inputs: int = 0
    seconds: float = 0.0
    findings: dict[str, Finding] = field(default_factory=dict)
    outcomes: Counter[str] = field(default_factory=Counter)

    @property
    def rate(self) -> float:
        return self.inputs / self.seconds if self.seconds else 0.0

    def summary(self) -> dict[str, object]:
        return {
            "family": self.family,
            "inputs": self.inputs,
            "seconds": round(self.seconds, 1),
            "inputs_per_s": round(self.rate, 1),
            "exceptions": sum(
                f.count for f in self.findings.values() if f.signature.startswith("exception")
            ),
            "invariant_breaks": sum(
                f.count for f in self.findings.values() if f.signature.startswith("invariant")
            ),
            "distinct_findings": len(self.findings),
            "outcomes": dict(self.outcomes.most_common()),
        }


def campaign(
    family: str,
    inputs: int,
    seed: int = 0,
    progress: Callable[[Report], None] | None = None,
    target: Target | None = None,
) -> Report:
    """Run ``inputs`` mutated inputs of ``family``; each distinct failure is minimised once."""
    target = target or TARGETS[family]()
    rng = random.Random(f"{family}:{seed}")
    report = Report(family)
    t0 = time.perf_counter()
    for k in range(inputs):
        case = target.mutate(rng)
        sig, msg = evaluate(target, target.render(case))
        if sig is not None:
            if sig in report.findings:
                report.findings[sig].count += 1
            else:
                small = minimise(target, case, sig)
                report.findings[sig] = Finding(sig, msg, target.render(small))
        report.inputs = k + 1
        if progress is not None and (k + 1) % 50_000 == 0:
            report.seconds = time.perf_counter() - t0
            progress(report)
    report.seconds = time.perf_counter() - t0
    report.outcomes = target.outcomes
    return report


def corpus_files(root: Path = CORPUS) -> list[tuple[str, Path]]:
    """(family, file) of every reproducer in the corpus: ``<root>/<family>/<name><ext>``."""
    out = []
    for family in FAMILIES:
        folder = root / family
        if folder.is_dir():
            out += [(family, p) for p in sorted(folder.iterdir()) if p.is_file()]
    return out


def save(report: Report, target: Target, root: Path) -> list[Path]:
    folder = root / report.family
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for f in report.findings.values():
        blob = target.to_file(f.data)
        digest = hashlib.sha256(blob).hexdigest()[:12]
        path = folder / f"found-{digest}{target.ext}"
        path.write_bytes(blob)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--family", action="append", choices=FAMILIES, help="default: every family")
    p.add_argument("--inputs", type=int, default=20_000, help="inputs per family")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save", type=Path, help="write minimised reproducers under this folder")
    p.add_argument("--json", action="store_true", help="one JSON summary line per family")
    args = p.parse_args(argv)
    augv_log.configure(level=logging.CRITICAL)  # a million rejects are not news
    families = args.family or list(FAMILIES)
    failed = False

    def progress(r: Report) -> None:
        print(
            f"  {r.family}: {r.inputs} inputs, {r.rate:.0f}/s, {len(r.findings)} findings",
            file=sys.stderr,
            flush=True,
        )

    for family in families:
        target = TARGETS[family]()
        report = campaign(family, args.inputs, args.seed, progress, target)
        summary = report.summary()
        if args.json:
            print(json.dumps(summary), flush=True)
        else:
            print(
                f"{family:7s} {report.inputs} inputs in {report.seconds:.1f} s "
                f"({report.rate:.0f}/s): {summary['exceptions']} exceptions, "
                f"{summary['invariant_breaks']} invariant breaks",
                flush=True,
            )
        for f in report.findings.values():
            failed = True
            shown = f.data if isinstance(f.data, list) else bytes(f.data)[:300]
            print(f"  {f.signature} x{f.count}: {f.message}\n    {shown!r}", flush=True)
        if args.save and report.findings:
            for path in save(report, target, args.save):
                print(f"  saved {path}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
