"""``augv run [--config FILE]``: the vehicle process (see :mod:`augv.app.process`).

Runs until SIGTERM or SIGINT (then: one STOP with reason SHUTDOWN on the bus, the devices closed,
exit 0). Log events are JSON lines on standard output (the journal under systemd) or, with
``--log-format console``, lines for a person. A bad configuration or route file is exit 2 with
the key or line named; a device that is missing is not: the process runs, keeps the vehicle
stopped and retries the device.
"""

from __future__ import annotations

import argparse
import asyncio
import sys

from augv.app import log
from augv.app.config import DEFAULT_CONFIG_PATH, load_config
from augv.app.notify import Notifier
from augv.app.process import Process
from augv.app.status import StatusServer
from augv.core.route import load_route, to_local


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the vehicle process (the systemd service's command)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--config", help=f"configuration file (default {DEFAULT_CONFIG_PATH})")
    p.add_argument("--route", help="route file (GPX or CSV); default: [process] route_file")
    p.add_argument("--log-format", choices=("json", "console"),
                   help="json: lines for the journal (default); console: for a person")
    p.add_argument("--status-socket", help="status socket path; default: [status] socket_path")
    p.add_argument("--no-status", action="store_true", help="no status socket")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    route_file = args.route or cfg.process.route_file
    route = to_local(load_route(route_file), cfg.route) if route_file else None
    log.configure(
        log.stdout(),
        fmt=args.log_format or cfg.process.log_format,
        rate_limit_s=cfg.process.log_rate_limit_s,
    )
    status = None
    if not args.no_status:
        status = StatusServer.from_config(cfg.status)
        if args.status_socket:
            status = StatusServer(
                args.status_socket,
                max_clients=cfg.status.max_clients,
                queue_lines=cfg.status.queue_lines,
                max_request_bytes=cfg.status.max_request_bytes,
            )
    process = Process(cfg, route, notifier=Notifier(), status=status)
    code = asyncio.run(process.run())
    sys.stdout.flush()
    return code
