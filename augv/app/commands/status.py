"""``augv status [--socket PATH] [--json] [--map]``: one snapshot of the running process."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from augv.app.vehicle.status.client import StatusClient
from augv.app.vehicle.status.codec import decode_map
from augv.app.vehicle.status.paths import find_socket_path
from augv.app.views import watch as view
from augv.core.errors import AugvError, InputError

TIMEOUT_S = 2.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "status",
        help="show the running process's state once (mode, command, pose, inputs, timings)",
        description="Connect to the status socket of the running process, ask for its latest "
        "frame and print it. Exit 1 with a one-line reason if no process answers.",
    )
    p.add_argument("--socket", type=Path, metavar="PATH",
                   help="the status socket (default: where the process serves it, see "
                        "docs/status.md)")
    p.add_argument("--json", action="store_true", help="print the POLL (and MAP) object as JSON")
    p.add_argument("--map", action="store_true", help="also ask for the grid and path (?MAP;)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path = args.socket or find_socket_path()
    with StatusClient(path, timeout_s=TIMEOUT_S) as client:
        try:
            version = client.connect()
            poll = client.request("?POLL;", "POLL")
            map_obj = client.request("?MAP;", "MAP") if args.map else None
        except TimeoutError:
            raise AugvError(f"{path}: no answer within {TIMEOUT_S:g} s") from None
    if args.json:
        print(json.dumps(poll))
        if map_obj is not None:
            print(json.dumps(map_obj))
        return 0
    try:
        map_view = decode_map(map_obj) if map_obj is not None else None
    except InputError as exc:
        raise AugvError(f"{path}: {exc}") from None
    print(view.summary(version, str(path), poll, map_view))
    return 0
