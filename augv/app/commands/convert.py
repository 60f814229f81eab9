"""``augv convert IN.raw --out OUT.mcap --family F``: an augv-raw recording as an MCAP file.

Recordings made before MCAP (``augv record`` wrote the augv-raw v1 format, docs/drivers.md)
become MCAP files like the ones ``augv record`` writes now: the device's bytes on
``/raw/<device>`` read for read, its opens and losses on ``/session/<device>``, and the decoded
messages in Foxglove's schemas (each fix as ``foxglove.LocationFix`` on ``/gps/fix``, each scan
as ``foxglove.LaserScan`` on ``/lasers/<device>/scan``) so the file opens in Foxglove as it is.
Log times are the recording's own: nanoseconds since it started (its ``start_utc`` is in the
``device`` metadata), as the augv-raw file counts them; the decoding is ``augv decode``'s.
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Callable, Iterator
from pathlib import Path

from augv import __version__
from augv.app.commands import plain
from augv.app.files import FORCE_HELP, check_output, open_output, read_input
from augv.app.recording import channels as rc
from augv.app.recording.recorder import McapSink
from augv.core.errors import InputError
from augv.core.families import FAMILIES, byte_families
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.streams.base import StreamDecoder
from augv.core.timestamps import from_ns, to_ns
from drivers import recording
from drivers.recording import raw_topic, session_topic


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convert", help="convert an augv-raw recording into an MCAP file",
                       description=plain(__doc__).splitlines()[0])
    p.add_argument("input", help="an augv-raw v1 recording (augv record before MCAP)")
    p.add_argument("--out", required=True, help="the MCAP file to write")
    p.add_argument("--family", required=True, choices=byte_families(),
                   help="the protocol of the recorded bytes")
    p.add_argument("--device", help="the device's name in the file (default: gps for nmea, "
                   "laser for the scanners)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = check_output(args.out, "--out", force=args.force, inputs=[("IN.raw", args.input)])
    data = read_input(args.input, "recording")
    if not recording.is_recording(data):
        raise InputError(f"{args.input}: not an augv-raw v1 recording (no '#augv-raw v1' "
                         "header): nothing to convert")
    header, records = recording.parse_recording(data)
    family = FAMILIES[args.family]
    device = args.device or family.device
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", device):
        raise InputError(f"--device {device!r}: letters, digits, '_', '.' and '-' only")

    def log_ns(t: float) -> int:
        # seconds since the start on the recording host's monotonic clock: small enough that
        # whole nanoseconds survive the float seconds the decoders take (augv.core.timestamps)
        return to_ns(t)

    specs = rc.run_channels({device: args.family}, frames=False,
                            metadata={device: dict(header)})
    decoded_spec = rc.fix_channel() if family.message == "fix" else rc.scan_channel(device)
    decoded = decoded_spec.topic
    specs[decoded] = decoded_spec
    meta = {"device": dict(header), "augv": {
        "version": __version__, "converted_from": Path(args.input).name, "format": "augv-raw v1",
        "clock": "log times are nanoseconds since the recording started (device start_utc)",
    }}
    sink = McapSink(open_output(out, "--out", force=args.force), metadata=meta, close_file=True)
    sink.open(specs)
    seq = n_raw = n_decoded = 0
    for r in records:
        seq += 1
        if r.kind == recording.DATA:
            sink.write(raw_topic(device), log_ns(r.t), seq, r.data)
            n_raw += 1
        else:
            text = r.data.decode("utf-8", "replace")
            kind, value = ("open", "1") if text == "open" else ("error", text)
            sink.write(session_topic(device), log_ns(r.t), seq, rc.session_json(kind, value))
            if text.startswith("gone"):
                sink.write(session_topic(device), log_ns(r.t), seq,
                           rc.session_json("state", "closed"))
    for msg in _published(family.stream(file=True), records, log_ns):
        seq += 1
        if isinstance(msg, GpsFix):
            body = rc.location_fix(msg)
            if body is None:
                continue
            sink.write(rc.GPS_FIX, to_ns(msg.host_time), seq, body)
        elif isinstance(msg, Scan):
            sink.write(decoded, to_ns(msg.host_time), seq, rc.laser_scan(device, msg))
        n_decoded += 1
    sink.close({"items": str(seq), "dropped": "0", "drops": ""})
    print(json.dumps({"file": str(out), "device": device, "family": args.family,
                      "chunks": n_raw, "bytes": sum(len(r.data) for r in records
                                                    if r.kind == recording.DATA),
                      "decoded": n_decoded, "topic": decoded}))
    return 0


def _published(
    dec: StreamDecoder, records: list[recording.Record], log_ns: Callable[[float], int]
) -> Iterator[object]:
    """What the device published, read by its family's stream decoder as a file: each chunk at
    its receive time (as the decoders take it, whole nanoseconds), a new session at each
    ``open`` note and its end at each ``gone`` one (a GPS cycle still open is given then)."""
    kind = dec.message
    for r in records:
        if r.kind == recording.DATA:
            got = dec.feed(r.data, from_ns(log_ns(r.t)))
        elif r.data == b"open":
            got = dec.open()
        elif r.data.startswith(b"gone"):
            got = dec.state("closed")
        else:
            continue
        yield from (e for e in got if type(e) is kind)
    yield from (e for e in dec.flush() if type(e) is kind)
