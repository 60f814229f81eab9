"""LMDscandata written, in either dialect: the simulated scanner's and the benchmarks' scans.

The same fields the decoder (:mod:`.scandata`) reads, in order: a DIST1 channel in millimetres
(0 = no return), optionally an 8-bit RSSI1 channel, the device status, and the name, comment and
time blocks (the name and comment with a u8 length in CoLa B, as the telegram listing gives
them). Each dialect's writer is reached through its :class:`~.dialect.Dialect`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from augv.core.protocols.cola.b import encode_b

TimeBlock = tuple[int, int, int, int, int, int, int]  # year, month, day, h, min, s, µs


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


def _millimetres(ranges_m: np.ndarray, dtype: str = "<i8") -> np.ndarray:
    """DIST1's values: whole millimetres, 1..65535, 0 for a beam without a return (NaN, not
    positive, infinite), as ``dtype``."""
    r = np.asarray(ranges_m, np.float64)
    mm = np.rint(r * 1000.0)  # NaN stays NaN: replaced below
    np.clip(mm, 1, 65535, out=mm)
    return np.where(np.isfinite(r) & (r > 0), mm, 0).astype(dtype)


def _hex_i32(v: int) -> str:
    return format(v & 0xFFFFFFFF, "X")


@dataclass(frozen=True, slots=True)
class ScanContent:
    """What one LMDscandata telegram says, in either dialect: ``kind`` ``sSN`` (streamed) or
    ``sRA`` (polled); counters and times as the device counts them (they wrap); ``rssi`` the
    RSSI1 channel's values (8-bit) or None; the device ``status`` bytes."""

    layout: ScanLayout
    ranges_m: np.ndarray
    telegram_counter: int
    scan_counter: int
    t_start_us: int
    t_tx_us: int
    rssi: np.ndarray | None = None
    time_block: TimeBlock | None = None
    name: str | None = None
    kind: str = "sSN"
    status: tuple[int, int] = (0, 0)
    comment: str | None = None


def encode_scandata_a(c: ScanContent) -> bytes:
    """One CoLa A LMDscandata telegram (framed)."""
    layout, status, rssi, kind = c.layout, c.status, c.rssi, c.kind
    dist = _millimetres(c.ranges_m)
    tc, sc = c.telegram_counter & 0xFFFF, c.scan_counter & 0xFFFF
    ts, tt = c.t_start_us & 0xFFFFFFFF, c.t_tx_us & 0xFFFFFFFF
    channel = [_hex_i32(layout.start_angle), format(layout.step, "X"), format(layout.count, "X")]
    toks = [
        "1", "1", format(layout.serial, "X"), format(status[0], "X"), format(status[1], "X"),
        format(tc, "X"), format(sc, "X"), format(ts, "X"), format(tt, "X"),
        "0", "0", "0", "0", "0",
        format(layout.scan_frequency, "X"), format(layout.measurement_frequency, "X"),
        "0",  # encoders
        "1", "DIST1", "3F800000", "00000000", *channel,
    ]
    toks += [format(v, "X") for v in dist.tolist()]
    if rssi is None:
        toks.append("0")
    else:
        toks += ["1", "RSSI1", "3F800000", "00000000", *channel]
        toks += [format(v & 0xFF, "X") for v in np.asarray(rssi, np.int64).tolist()]
    toks.append("0")  # position
    for text in (c.name, c.comment):
        if text is None:
            toks.append("0")
        else:
            toks += ["1", format(len(text.encode("latin-1")), "X"), text]
    if c.time_block is None:
        toks.append("0")
    else:
        toks += ["1"] + [format(v, "X") for v in c.time_block]
    toks.append("0")  # event
    return b"\x02" + f"{kind} LMDscandata ".encode() + " ".join(toks).encode("latin-1") + b"\x03"


_HEAD = struct.Struct(">HHIBBHHIIBBBBHII")
_CHANNEL = struct.Struct(">ffiHH")


def encode_scandata_b(c: ScanContent) -> bytes:
    """One CoLa B LMDscandata telegram (framed)."""
    layout, status, rssi = c.layout, c.status, c.rssi
    dist = _millimetres(c.ranges_m, ">u2")
    channel = _CHANNEL.pack(1.0, 0.0, layout.start_angle, layout.step, layout.count)
    parts = [
        _HEAD.pack(
            1, 1, layout.serial, status[0], status[1], c.telegram_counter & 0xFFFF,
            c.scan_counter & 0xFFFF, c.t_start_us & 0xFFFFFFFF, c.t_tx_us & 0xFFFFFFFF,
            0, 0, 0, 0, 0, layout.scan_frequency, layout.measurement_frequency,
        ),
        b"\x00\x00\x00\x01DIST1",  # no encoders, one 16-bit channel
        channel,
        dist.tobytes(),
    ]
    if rssi is None:
        parts.append(b"\x00\x00")
    else:
        parts += [b"\x00\x01RSSI1", channel,
                  (np.asarray(rssi, np.int64) & 0xFF).astype(np.uint8).tobytes()]
    parts.append(b"\x00\x00")  # position
    for text in (c.name, c.comment):
        if text is None:
            parts.append(b"\x00\x00")
        else:
            raw = text.encode("latin-1")
            parts.append(struct.pack(">HB", 1, len(raw)) + raw)  # u8 length, as the listing
    if c.time_block is None:
        parts.append(b"\x00\x00")
    else:
        parts.append(b"\x00\x01" + struct.pack(">HBBBBBI", *c.time_block))
    parts.append(b"\x00\x00")  # event
    return encode_b(c.kind, "LMDscandata", b"".join(parts))
