"""The JSON-ready records of ``augv decode``: every family's messages as the documented records.

The stream decoders (:mod:`augv.core.streams`) read bytes as the drivers do; this module turns
what they give into the records of ``augv decode`` (schema in docs/decoding.md), reading a whole
recorded stream as a file (no session known). Each function ``decode(data: bytes) ->
tuple[list[dict], dict[str, int]]`` gives the records and the counts of rejects by reason, and
never raises on device bytes; the registry of families names it
(:data:`augv.core.families.FAMILIES`). Records hold no host time: a file of raw bytes has none
(the drivers attach it live).
"""

from __future__ import annotations

import math

import numpy as np

from augv.core.log import get_logger
from augv.core.protocols import cola as C
from augv.core.protocols import lms2xx as L
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.streams import cola as cola_stream
from augv.core.streams import lms2xx as lms2xx_stream
from augv.core.streams.base import Withheld
from augv.core.streams.cola import ColaStream
from augv.core.streams.lms2xx import Lms2xxStream
from augv.core.streams.nmea import NmeaStream

log = get_logger(__name__)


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
    dec = NmeaStream(file=True)
    fixes = dec.feed(data, 0.0) + dec.flush()
    return [fix_to_record(f) for f in fixes], dec.rejects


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


def decode_lms2xx(
    data: bytes, measuring_mode: int | None = None
) -> tuple[list[dict[str, object]], dict[str, int]]:
    """Decode a recorded scanner -> host byte stream into records and reject counts.

    Scans need the scanner's measuring mode (how many bits of a value are range). Given
    ``measuring_mode`` is used throughout. Otherwise the mode comes from the 0xF4/0xF7
    configuration replies in the stream itself: the first one applies from the start of the
    file, each later one from where it appears; a file without any uses
    :data:`~augv.core.protocols.lms2xx.DEFAULT_MEASURING_MODE` (the mode of the shared real
    recordings). Every scan is a record, a withheld one (its status byte a fault) too."""
    dec = Lms2xxStream(measuring_mode, file=True)
    events = []
    chunk = 4096
    for start in range(0, len(data), chunk):
        events += dec.feed(data[start : start + chunk], 0.0)
    events += dec.flush()
    records: list[dict[str, object]] = []
    for ev in events:
        kind = type(ev)
        if kind is L.Ack:
            records.append({"type": "ack"})
        elif kind is L.Nak:
            records.append({"type": "nak"})
        elif kind is Scan or kind is Withheld or kind is lms2xx_stream.Reply:
            msg = ev.scan if kind is Withheld else ev.reply if kind is lms2xx_stream.Reply else ev
            rec = lms2xx_record(msg)
            rec.pop("host_time", None)
            records.append(rec)
    rejects = dec.rejects
    if rejects:
        log.info("lms2xx_rejects", **rejects)
    return records, rejects


# --- cola ---------------------------------------------------------------------------------------


_UNWRAPPED = ("telegram_counter_unwrapped", "device_time_us_unwrapped")


def scandata_record(sd: C.ScanData, scan: Scan) -> dict[str, object]:
    """The record of one LMDscandata telegram: its scan (of the DIST1 channel, as the stream
    decoder gave it; the counters as the telegram has them) and every header field."""
    rec = scan_record(scan)
    for key in ("host_time", *_UNWRAPPED):
        rec.pop(key, None)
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


def _decode_cola(dialect: C.Dialect, data: bytes) -> tuple[list[dict[str, object]], dict[str, int]]:
    """A recorded CoLa byte stream (one direction or a capture of both) -> records, rejects."""
    dec = ColaStream(dialect, file=True)
    events = dec.feed(data, 0.0) + dec.flush()
    records: list[dict[str, object]] = []
    sd: C.ScanData | None = None
    for ev in events:
        kind = type(ev)
        if kind is C.ScanData:
            sd = ev
        elif kind is Scan or kind is Withheld:
            assert sd is not None
            try:
                records.append(scandata_record(sd, ev.scan if kind is Withheld else ev))
            except Exception as exc:  # a record bug costs one telegram, not the stream
                dec.reject("decoder_error")
                log.exception("cola_record_error", error=repr(exc))
        elif kind is cola_stream.Reply:
            tg = ev.telegram
            if isinstance(tg, C.ColaError):
                records.append({"type": "error", "code": tg.code, "meaning": tg.meaning})
            else:
                records.append({"type": "telegram", "kind": tg.kind, "name": tg.name,
                                "args": _args_json(tg.args)})
    rejects = dec.rejects
    if rejects:
        log.info(f"cola_{dialect.name}_rejects", **rejects)
    return records, rejects


def decode_cola_a(data: bytes) -> tuple[list[dict[str, object]], dict[str, int]]:
    """A recorded CoLa A byte stream -> records and reject counts."""
    return _decode_cola(C.COLA_A, data)


def decode_cola_b(data: bytes) -> tuple[list[dict[str, object]], dict[str, int]]:
    """A recorded CoLa B byte stream (one direction or a capture of both) -> records, rejects."""
    return _decode_cola(C.COLA_B, data)
