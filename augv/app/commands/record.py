"""``augv record --serial DEV --baud N | --tcp HOST:PORT --out FILE``: record raw device bytes.

Every read is written with its host arrival time: an MCAP file (docs/recording.md) with the
device's bytes on ``/raw/<device>`` (the log time the receive time) and its session events on
``/session/<device>``, which ``augv decode``, ``augv replay-serial`` and any MCAP tool read;
``--format augv-raw`` writes the earlier augv-raw v1 format (docs/drivers.md) instead. The
device is reopened with backoff when it goes away; opens and losses are recorded. Stops after
``--duration`` or on Ctrl-C. The device is opened before the file: one that cannot be opened
is exit status 1 with the reason, and no file is written (an existing one is left as it was; it
is replaced only with ``--force``). Exits 1 too when the device opened but delivered no byte at
all: the file then holds only the record of the session.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import math
import re
import shlex
import sys
from pathlib import Path
from typing import BinaryIO

from augv import __version__
from augv.app.commands import plain
from augv.app.files import FORCE_HELP, check_output, open_output
from augv.app.recording.recorder import McapSink, RecorderOptions, RunRecorder
from augv.core.errors import AugvError, DeviceError, InputError
from augv.core.families import byte_families
from drivers import recording
from drivers.transport import Transport, TransportConfig, open_transport

FAMILIES = ("", *byte_families())  # "": not said


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "record",
        help="record timestamped raw bytes from a serial or TCP device",
        description=plain(__doc__).splitlines()[0],
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--serial", metavar="DEV", help="serial device, e.g. /dev/ttyUSB0")
    src.add_argument("--tcp", metavar="HOST:PORT", help="TCP device, e.g. 192.168.0.1:2111")
    p.add_argument("--baud", type=int, default=9600, help="serial line speed (default 9600)")
    p.add_argument("--out", required=True, help="recording file to write")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--duration", type=float, default=None, help="seconds to record")
    p.add_argument("--format", choices=("mcap", "augv-raw"), default="mcap",
                   help="mcap (default) or the earlier augv-raw v1")
    p.add_argument("--device", default="device",
                   help="the device's name in the MCAP file (/raw/NAME; default 'device')")
    p.add_argument("--family", choices=FAMILIES, default="",
                   metavar="{" + ",".join(FAMILIES[1:]) + "}",
                   help="the protocol of its bytes, noted in the MCAP file for readers")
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
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", args.device):
        raise InputError(f"--device {args.device!r}: letters, digits, '_', '.' and '-' only")
    out = check_output(args.out, "--out", force=args.force, inputs=[("--serial", args.serial)])
    source = cfg.port if cfg.kind == "serial" else f"{cfg.host}:{cfg.tcp_port}"
    header = {
        "kind": cfg.kind, "source": source,
        "baud": str(cfg.baudrate) if cfg.kind == "serial" else "",
        "start_utc": dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds"),
    }
    session = _Session(args, cfg, header, out)
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(session.run())
    if session.recorder is None:  # the output was never opened: nothing written, nothing lost
        raise AugvError(f"{source} never opened: {session.open_error}; nothing was written "
                        f"to {args.out}")
    records, nbytes = session.counts()
    print(f"{args.out}: {records} records, {nbytes} bytes from {source}")
    health = session.recorder.health
    if nbytes == 0:
        raise AugvError(f"{source} opened but sent no byte (last error: {health.last_error})")
    return 0


class _Session:
    """One recording: the device opened first, the output only once it has (a device that is
    not there leaves no file, and an existing one untouched), then bytes until the end."""

    def __init__(self, args: argparse.Namespace, cfg: TransportConfig, header: dict[str, str],
                 out: Path) -> None:
        self.args, self.cfg, self.header, self.out = args, cfg, header, out
        self.recorder: recording.Recorder | None = None
        self.writer: recording.RecordingWriter | None = None
        self.open_error = "interrupted before it opened"

    async def run(self) -> None:
        transport = open_transport(self.cfg)
        try:
            await transport.open()  # the recorder's lifecycle then finds it open
        except DeviceError as exc:
            self.open_error = str(exc)
            await transport.close()
            return
        args = self.args
        with open_output(self.out, "--out", force=args.force) as fh:
            if args.format == "augv-raw":
                self.writer = recording.RecordingWriter(fh, **self.header)
                self.recorder = recording.Recorder(transport, self.writer)
                await recording.record_for(self.recorder, args.duration)
            else:
                await self._record_mcap(transport, fh)

    def counts(self) -> tuple[int, int]:
        assert self.recorder is not None
        if self.writer is not None:
            return self.writer.records, self.writer.bytes
        return self.recorder.health.messages, self.recorder.bytes

    async def _record_mcap(self, transport: Transport, fh: BinaryIO) -> None:
        args, header = self.args, self.header
        meta = {"device": header, "augv": {
            "version": __version__, "command": shlex.join(sys.argv),
            "clock": "log times are host CLOCK_MONOTONIC nanoseconds"}}
        # small chunks: a recorder killed mid-run loses at most one chunk of bytes
        opts = RecorderOptions(chunk_bytes=64 * 1024)
        sink = McapSink(fh, metadata=meta, options=opts)
        rec = RunRecorder(None, {args.device: args.family}, [sink], opts,
                          channel_metadata={args.device: header})
        self.recorder = recording.Recorder(transport)
        self.recorder.tap = rec.device_tap(args.device)
        rec.start()
        try:
            await recording.record_for(self.recorder, args.duration)
        finally:
            rec.close()
