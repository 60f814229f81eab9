"""``augv record --serial DEV --baud N | --tcp HOST:PORT --out FILE``: record raw device bytes.

Every read is written with its host arrival time in the augv-raw v1 format (docs/drivers.md),
which ``augv replay-serial`` and ``augv decode`` read. The device is reopened with backoff when
it goes away; opens and losses are recorded as notes. Stops after ``--duration`` or on Ctrl-C.
Exits 1 with the reason when the device never opened or delivered no byte at all: the file then
holds only the notes of the attempts.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import math
from pathlib import Path

from augv.core.errors import AugvError, InputError
from drivers import recording
from drivers.transport import TransportConfig, open_transport


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "record",
        help="record timestamped raw bytes from a serial or TCP device",
        description=__doc__.splitlines()[0],
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--serial", metavar="DEV", help="serial device, e.g. /dev/ttyUSB0")
    src.add_argument("--tcp", metavar="HOST:PORT", help="TCP device, e.g. 192.168.0.1:2111")
    p.add_argument("--baud", type=int, default=9600, help="serial line speed (default 9600)")
    p.add_argument("--out", required=True, help="recording file to write")
    p.add_argument("--duration", type=float, default=None, help="seconds to record")
    p.set_defaults(func=run)


def _config(args: argparse.Namespace) -> TransportConfig:
    if args.serial:
        if args.baud <= 0:
            raise InputError(f"--baud {args.baud}: must be > 0")
        return TransportConfig(kind="serial", port=args.serial, baudrate=args.baud)
    host, sep, port = str(args.tcp).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--tcp {args.tcp!r}: expected HOST:PORT")
    return TransportConfig(kind="tcp", host=host, tcp_port=int(port))


def run(args: argparse.Namespace) -> int:
    cfg = _config(args)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration}: allowed is a number of seconds > 0")
    source = cfg.port if cfg.kind == "serial" else f"{cfg.host}:{cfg.tcp_port}"
    try:
        fh = Path(args.out).open("wb")  # noqa: SIM115 - closed by the with below
    except OSError as exc:
        raise InputError(f"{args.out}: cannot be written: {exc.strerror}") from None
    with fh:
        writer = recording.RecordingWriter(
            fh,
            kind=cfg.kind,
            source=source,
            baud=str(cfg.baudrate) if cfg.kind == "serial" else "",
            start_utc=dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds"),
        )
        recorder = recording.Recorder(open_transport(cfg), writer)
        with contextlib.suppress(KeyboardInterrupt):
            asyncio.run(recording.record_for(recorder, args.duration))
    print(f"{args.out}: {writer.records} records, {writer.bytes} bytes from {source}")
    health = recorder.health
    if health.connects == 0:
        raise AugvError(f"{source} never opened: {health.last_error}")
    if writer.bytes == 0:
        raise AugvError(f"{source} opened but sent no byte (last error: {health.last_error})")
    return 0

