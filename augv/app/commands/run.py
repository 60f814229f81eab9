"""``augv run [--config FILE]``: the vehicle process (see :mod:`augv.app.vehicle.process`).

Runs until SIGTERM or SIGINT (then: one STOP with reason SHUTDOWN on the bus, the devices closed,
exit 0). Log events are JSON lines on standard output (the journal under systemd) or, with
``--log-format console``, lines for a person. A bad configuration or route file is exit 2 with
the key or line named; a device that is missing is not: the process runs, keeps the vehicle
stopped and retries the device.

``--record FILE.mcap`` records the run (every device's bytes, the bus, the decoded inputs, every
frame: docs/recording.md), for ``augv replay`` and the Foxglove app. ``--foxglove [HOST:PORT]``
serves the same channels live to the Foxglove app (127.0.0.1:8765 unless given; read-only). Both
are off unless asked for, and neither ever makes the frame loop wait. ``--record-meta
scenario=NAME`` and ``--record-meta seed=N`` name a simulated run in the recording's metadata.
"""

from __future__ import annotations

import argparse
import asyncio
import shlex
import sys
from pathlib import Path

from augv.app import log
from augv.app.args import add_field_option
from augv.app.commands import plain
from augv.app.config import DEFAULT_CONFIG_PATH, AugvConfig, load_vehicle_config
from augv.app.files import check_output, check_socket_folder, open_output
from augv.app.recording.live import LiveSink, parse_address
from augv.app.recording.recorder import (
    McapSink,
    RecorderOptions,
    RunRecorder,
    Sink,
    device_families,
    route_attachment,
    run_metadata,
)
from augv.app.vehicle.notify import Notifier
from augv.app.vehicle.process import Process
from augv.app.vehicle.status.server import StatusServer
from augv.core.errors import InputError
from augv.core.protocols.can import DEFAULT_DBC_PATH
from augv.core.route import load_route, to_local


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the vehicle process (the systemd service's command)",
                       description=plain(__doc__).splitlines()[0])
    p.add_argument("--config", help=f"configuration file (default {DEFAULT_CONFIG_PATH})")
    p.add_argument("--route", help="route file (GPX or CSV); default: [process] route_file")
    p.add_argument("--log-format", choices=("json", "console"),
                   help="json: lines for the journal (default); console: for a person")
    p.add_argument("--status-socket", help="status socket path; default: [status] socket_path")
    p.add_argument("--no-status", action="store_true", help="no status socket")
    p.add_argument("--record", metavar="FILE.mcap",
                   help="record the run to an MCAP file (docs/recording.md)")
    p.add_argument("--force", action="store_true", help="replace an existing --record file")
    p.add_argument("--foxglove", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                   help="serve the run live to the Foxglove app (default 127.0.0.1:8765)")
    add_field_option(p, "--record-queue", RecorderOptions, "queue_items",
                     default=RecorderOptions.queue_items)
    p.add_argument("--record-meta", action="append", default=[], metavar="KEY=VALUE",
                   help="the recording's scenario=NAME or seed=N (augv sim names its run)")
    p.set_defaults(func=run)


RECORD_META_KEYS = ("scenario", "seed")


def record_meta(pairs: list[str], recording: bool) -> dict[str, str]:
    """``--record-meta KEY=VALUE`` options as a mapping (a key named twice: the last value)."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not recording:
            raise InputError(f"--record-meta {pair}: allowed only with --record")
        if not sep or key not in RECORD_META_KEYS:
            raise InputError(f"--record-meta {pair}: allowed is KEY=VALUE with KEY one of "
                             f"{', '.join(RECORD_META_KEYS)}")
        out[key] = value
    return out


def recorder_for(
    args: argparse.Namespace, cfg: AugvConfig, config_path: str | Path, route_file: str | None,
) -> RunRecorder | None:
    """The run recorder ``--record`` and ``--foxglove`` ask for, or None."""
    meta_args = record_meta(getattr(args, "record_meta", None) or [],
                            bool(getattr(args, "record", None)))
    sinks: list[Sink] = []
    opts = RecorderOptions(queue_items=getattr(args, "queue_items", None)
                           or RecorderOptions.queue_items)
    if getattr(args, "record", None):
        force = bool(getattr(args, "force", False))
        out = check_output(args.record, "--record", force=force,
                           inputs=[("--config", config_path), ("--route", route_file)])
        meta, files = run_metadata(
            command=shlex.join(sys.argv), cfg=cfg, config_path=config_path,
            route=route_attachment(route_file) if route_file else None,
            dbc_path=cfg.can.dbc or DEFAULT_DBC_PATH, **meta_args,
        )
        fh = open_output(out, "--record", force=force)
        sinks.append(McapSink(fh, metadata=meta, attachments=files, options=opts,
                              close_file=True))
    if getattr(args, "foxglove", None):
        sinks.append(LiveSink(*parse_address(args.foxglove)))
    if not sinks:
        return None
    return RunRecorder(cfg, device_families(cfg), sinks, opts)


def run(args: argparse.Namespace) -> int:
    cfg = load_vehicle_config(args.config)
    route_file = args.route or cfg.process.route_file
    route = to_local(load_route(route_file), cfg.nav.route) if route_file else None
    log.configure(
        log.stdout(),
        fmt=args.log_format or cfg.process.log_format,
        rate_limit_s=cfg.process.log_rate_limit_s,
        cache=True,  # configured once, before the frame loop
        capture=True,  # libraries' logging, warnings, uncaught exceptions: JSON lines too
    )
    status = None
    if not args.no_status:
        if cfg.status.socket_path and not args.status_socket:
            where = f"{args.config or DEFAULT_CONFIG_PATH} [status] socket_path"
            check_socket_folder(cfg.status.socket_path, where)
        status = StatusServer.from_config(cfg.status)
        if args.status_socket:
            check_socket_folder(args.status_socket, "--status-socket")
            status = StatusServer(
                args.status_socket,
                max_clients=cfg.status.max_clients,
                queue_lines=cfg.status.queue_lines,
                max_request_bytes=cfg.status.max_request_bytes,
            )
    recorder = recorder_for(args, cfg, args.config or DEFAULT_CONFIG_PATH, route_file or None)
    process = Process(cfg, route, notifier=Notifier(), status=status, recorder=recorder)
    code = asyncio.run(process.run())
    sys.stdout.flush()
    return code
