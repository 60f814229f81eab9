"""The JSON-ready records of ``augv decode``, and its decoder families.

The protocol modules (:mod:`~augv.core.protocols.nmea`, :mod:`~augv.core.protocols.lms2xx`,
:mod:`~augv.core.protocols.cola`) turn bytes into typed messages; this module turns those messages
into the records of ``augv decode`` (schema in docs/decoding.md) and decodes whole recorded
streams. Each family of :data:`FAMILIES` names a function
``decode(data: bytes) -> tuple[list[dict], dict[str, int]]`` that decodes a whole recorded byte
stream into records and counts of rejects by reason. Such a function never raises on device bytes.
Records hold no host time: a file of raw bytes has none (the drivers attach it live).
"""

from __future__ import annotations

import importlib
import math
from collections import Counter
from collections.abc import Callable

import numpy as np

from augv.core.log import get_logger
from augv.core.protocols import cola as C
from augv.core.protocols import lms2xx as L
from augv.core.protocols.nmea import GpsFix, NmeaDecoder
from augv.core.protocols.scan import Scan

log = get_logger(__name__)

DecodeStream = Callable[[bytes], tuple[list[dict[str, object]], dict[str, int]]]

FAMILIES: dict[str, str] = {
    "nmea": "augv.core.protocols.records:decode_nmea",
    "lms2xx": "augv.core.protocols.records:decode_lms2xx",
    "cola-a": "augv.core.protocols.records:decode_cola_a",
    "cola-b": "augv.core.protocols.records:decode_cola_b",
}
"""Family name -> ``module:function`` of its stream decoder (imported when asked for)."""


def decoder(family: str) -> DecodeStream:
    """The stream decoder of ``family`` (a key of :data:`FAMILIES`)."""
    module_name, func = FAMILIES[family].split(":")
    return getattr(importlib.import_module(module_name), func)


# --- scans (every laser family) -----------------------------------------------------------------


def scan_record(scan: Scan) -> dict[str, object]:
    """A scan as JSON: ``ranges`` carries ``null`` for every beam without a valid return."""
    # r != r is the NaN test, kept inline because this runs once per beam
    ranges = [None if r != r else r for r in np.round(scan.ranges, 6).tolist()]
    rec: dict[str, object] = {
        "type": "scan",
        "source": scan.source,
        "host_time": scan.host_time,
        "n_beams": scan.n_beams,
        "angle_min_rad": float(scan.angles[0]) if scan.n_beams else None,
        "angle_max_rad": float(scan.angles[-1]) if scan.n_beams else None,
        "angles": np.round(scan.angles, 9).tolist(),
        "ranges": ranges,
        "reasons": scan.reasons.tolist(),
        "status": scan.status,
        "scan_counter": scan.scan_counter,
        "telegram_counter": scan.telegram_counter,
        "device_time_us": scan.device_time_us,
        "transmit_time_us": scan.transmit_time_us,
        "scan_frequency_hz": scan.scan_frequency_hz,
    }
    if scan.intensities is not None:
        # a device scale can overflow a float: such an intensity is unknown (null)
        rec["intensities"] = [
            None if not math.isfinite(v) else v for v in scan.intensities.tolist()
        ]
    if scan.beam_flags is not None:
        rec["beam_flags"] = scan.beam_flags.tolist()
    rec.update(scan.extra)
    return rec


# --- nmea ---------------------------------------------------------------------------------------


def _round(v: float | None, nd: int) -> float | None:
    return None if v is None else round(v, nd)


def fix_to_record(fix: GpsFix, with_host_time: bool = False) -> dict[str, object]:
    """The record of one fix; absent values are left out."""
    rec: dict[str, object] = {"type": "fix", "time": fix.time_iso(), "valid": fix.valid}
    rec["mode"] = fix.mode
    if fix.valid:
        rec["lat"] = fix.lat
        rec["lon"] = fix.lon
    extra: dict[str, object | None] = {
        "alt_m": fix.alt_m,
        "quality": fix.quality,
        "satellites": fix.satellites,
        "hdop": fix.hdop,
        "pdop": fix.pdop,
        "vdop": fix.vdop,
        "speed_mps": _round(fix.speed_mps, 6),
        "course_deg": fix.course_deg,
        "std_lat_m": fix.std_lat_m,
        "std_lon_m": fix.std_lon_m,
        "std_alt_m": fix.std_alt_m,
        "invalid_reason": fix.invalid_reason,
    }
    rec.update((k, v) for k, v in extra.items() if v is not None)
    rec["talker"] = fix.talker
    rec["sentences"] = list(fix.sentences)
    if fix.revision:
        rec["revision"] = fix.revision
    if with_host_time:
        rec["host_time"] = fix.host_time
    return rec


def decode_nmea(data: bytes) -> tuple[list[dict[str, object]], dict[str, int]]:
    """A whole recorded NMEA byte stream -> fix records and reject counts."""
    dec = NmeaDecoder(comments=True)
    fixes = dec.feed(data, 0.0)
    fixes.extend(dec.flush())
    return [fix_to_record(f) for f in fixes], dict(dec.rejects)


# --- lms2xx -------------------------------------------------------------------------------------


def lms2xx_record(msg: L.Reply) -> dict[str, object]:
    """The record of one decoded LMS2xx reply (a scan, a reply, or a rejected telegram)."""
    if isinstance(msg, Scan):
        return scan_record(msg)
    if isinstance(msg, L.ModeReply):
        return {"type": "mode_reply", "ok": msg.ok, "result": msg.result, "status": msg.status}
    if isinstance(msg, L.StatusReply):
        return {
            "type": "status_reply",
            "version": msg.version,
            "status": msg.status,
            "length": len(msg.data),
        }
    if isinstance(msg, L.TypeReply):
        return {"type": "type_reply", "text": msg.text, "status": msg.status}
    if isinstance(msg, L.VariantReply):
        return {
            "type": "variant_reply",
            "ok": msg.ok,
            "angle_deg": msg.angle_deg,
            "resolution_cdeg": msg.resolution_cdeg,
            "status": msg.status,
        }
    if isinstance(msg, L.ConfigReply):
        return {
            "type": "config_reply",
            "ok": msg.ok,
            "unit": msg.unit,
            "measuring_mode": msg.measuring_mode,
            "block": msg.block.hex(),
            "status": msg.status,
        }
    if isinstance(msg, L.OtherReply):
        return {"type": "reply", "cmd": msg.cmd, "data": msg.data.hex(), "status": msg.status}
    return {"type": "rejected", "reason": msg.reason, "cmd": msg.cmd}


_CONFIG_REPLIES = (L.CMD_CONFIG_READ + 0x80, L.CMD_CONFIG_WRITE + 0x80)


def decode_lms2xx(
    data: bytes, measuring_mode: int | None = None
) -> tuple[list[dict[str, object]], dict[str, int]]:
    """Decode a recorded scanner -> host byte stream into records and reject counts.

    Scans need the scanner's measuring mode (how many bits of a value are range). Given
    ``measuring_mode`` is used throughout. Otherwise the mode comes from the 0xF4/0xF7
    configuration replies in the stream itself: the first one applies from the start of the
    file, each later one from where it appears; a file without any uses
    :data:`~augv.core.protocols.lms2xx.DEFAULT_MEASURING_MODE` (the mode of the shared real
    recordings)."""
    framer = L.Framer(L.REPLY_ADDR)
    events: list[L.FramerEvent] = []
    chunk = 4096
    for start in range(0, len(data), chunk):
        events += framer.feed(data[start : start + chunk])
    events += framer.expire()
    mode = measuring_mode
    if mode is None:
        mode = L.DEFAULT_MEASURING_MODE
        for ev in events:
            if isinstance(ev, L.Telegram) and ev.cmd in _CONFIG_REPLIES:
                conf = L.decode_reply(ev, 0.0)
                if isinstance(conf, L.ConfigReply):
                    mode = conf.measuring_mode
                    break
    records: list[dict[str, object]] = []
    rejects: Counter[str] = Counter()
    for ev in events:
        if isinstance(ev, L.Ack):
            records.append({"type": "ack"})
            continue
        if isinstance(ev, L.Nak):
            records.append({"type": "nak"})
            continue
        msg = L.decode_reply(ev, 0.0, mode)
        if isinstance(msg, L.ConfigReply) and measuring_mode is None:
            mode = msg.measuring_mode
        if isinstance(msg, L.Rejected):
            rejects[msg.reason] += 1
        rec = lms2xx_record(msg)
        rec.pop("host_time", None)
        records.append(rec)
    rejects.update(framer.rejects)
    if rejects:
        log.info("lms2xx_rejects", **dict(rejects))
    return records, dict(rejects)


# --- cola ---------------------------------------------------------------------------------------


def scandata_record(sd: C.ScanData) -> dict[str, object]:
    """The record of one LMDscandata telegram: the scan of its DIST1 channel and every header
    field."""
    scan = sd.to_scan(0.0)
    rec: dict[str, object] = {"type": "scan"} if scan is None else scan_record(scan)
    rec.pop("host_time", None)
    rec.update(
        {
            "command": "LMDscandata",
            "version": sd.version,
            "device_number": sd.device_number,
            "serial": sd.serial,
            "status": list(sd.status),
            "inputs": list(sd.inputs),
            "outputs": list(sd.outputs),
            "measurement_frequency": sd.measurement_frequency,
            "encoders": [list(e) for e in sd.encoders],
            "channels": [
                {
                    "name": c.name,
                    "bits": bits,
                    "scale": c.scale,
                    "offset": c.offset,
                    "start_angle_deg": c.start_angle / 10000.0,
                    "step_deg": c.step / 10000.0,
                    "count": int(c.values.shape[0]),
                }
                for bits, chans in ((16, sd.channels16), (8, sd.channels8))
                for c in chans
            ],
            "name": sd.name,
            "comment": sd.comment,
            "time": None
            if sd.time is None
            else {
                "year": sd.time.year,
                "month": sd.time.month,
                "day": sd.time.day,
                "hour": sd.time.hour,
                "minute": sd.time.minute,
                "second": sd.time.second,
                "microsecond": sd.time.microsecond,
                "clock_unset": sd.time.clock_unset,
            },
        }
    )
    return rec


def _args_json(args: tuple[bytes, ...] | bytes) -> object:
    if isinstance(args, bytes):
        return args.hex()
    return [a.decode("latin-1") for a in args]


def _decode_payloads(
    payloads: list[bytes],
    parse: Callable[[bytes], C.Telegram | C.ColaError | None],
    rejects: Counter[str],
) -> list[dict[str, object]]:
    records: list[dict[str, object]] = []
    last_scan: bytes | None = None
    for payload in payloads:
        tg = parse(payload)
        if tg is None:
            rejects["syntax"] += 1
            continue
        if isinstance(tg, C.ColaError):
            records.append({"type": "error", "code": tg.code, "meaning": tg.meaning})
            continue
        if C.is_scandata(tg):
            if payload == last_scan:
                # TCP captures carry retransmitted segments: the same scan twice
                rejects["duplicate"] += 1
                continue
            try:
                sd = C.decode_telegram(tg)
            except C.BadScan as exc:
                rejects[str(exc.args[0])] += 1
                continue
            except Exception as exc:  # a decoder bug must cost one telegram, not the stream
                rejects["decoder_error"] += 1
                log.exception("cola_decoder_error", error=repr(exc))
                continue
            last_scan = payload
            if sd.channel("DIST") is None:
                # well-formed but without distances (or a corrupted channel name): no scan
                rejects["no_distance"] += 1
                continue
            try:
                records.append(scandata_record(sd))
            except Exception as exc:  # as above: a record bug costs one telegram
                rejects["decoder_error"] += 1
                log.exception("cola_record_error", error=repr(exc))
            continue
        records.append(
            {"type": "telegram", "kind": tg.kind, "name": tg.name, "args": _args_json(tg.args)}
        )
    return records


def decode_cola_a(data: bytes) -> tuple[list[dict[str, object]], dict[str, int]]:
    """A recorded CoLa A byte stream -> records and reject counts."""
    framer = C.FramerA()
    payloads = framer.feed(data)
    framer.flush()
    rejects: Counter[str] = Counter(framer.rejects)
    records = _decode_payloads(payloads, C.parse_a, rejects)
    if rejects:
        log.info("cola_a_rejects", **dict(rejects))
    return records, dict(rejects)


def decode_cola_b(data: bytes) -> tuple[list[dict[str, object]], dict[str, int]]:
    """A recorded CoLa B byte stream (one direction or a capture of both) -> records, rejects."""
    framer = C.FramerB()
    payloads = framer.feed(data)
    framer.flush()
    rejects: Counter[str] = Counter(framer.rejects)
    records = _decode_payloads(payloads, C.parse_b, rejects)
    if rejects:
        log.info("cola_b_rejects", **dict(rejects))
    return records, dict(rejects)
