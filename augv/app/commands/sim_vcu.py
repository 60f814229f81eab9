"""``augv sim-vcu``: the simulated vehicle control unit as its own process.

Prints one JSON line ``{"event": "ready", ...}`` on stdout once its bus is open, and
``{"event": "stopped", ...}`` with its counters on SIGTERM/SIGINT or after ``--duration``.
SIGUSR1 presses the emergency stop, SIGUSR2 releases it. Exits 1 when its bus never opened (the
reason in the message) or its task died; 2 for a bad option or configuration value. Options and
the configuration file's ``[can]`` table are checked by the same rules.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import signal
import sys
from pathlib import Path
from typing import Any

from augv.app.config import anchor_paths
from augv.app.files import FORCE_HELP, check_output
from augv.core.config import load_section, read_toml
from augv.core.errors import AugvError, InputError
from augv.world.vcu import SimVcu, VcuConfig
from drivers.can_bus import CanConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim-vcu", help="run the simulated vehicle control unit on a CAN bus")
    p.add_argument("--config", help="TOML file with [can] and [sim_vcu] tables")
    p.add_argument("--interface", choices=("socketcan", "virtual", "udp_multicast"))
    p.add_argument("--channel", help="can0 / vcan0, or the IPv4 multicast group")
    p.add_argument("--port", type=int, help="UDP port (udp_multicast)")
    p.add_argument("--log", help="write all bus traffic to this candump .log file")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.set_defaults(func=run)


def _configs(args: argparse.Namespace) -> tuple[CanConfig, VcuConfig]:
    tables: dict[str, Any] = (anchor_paths(read_toml(args.config), Path(args.config).parent)
                              if args.config else {})
    where = args.config or "defaults"
    options = {k: getattr(args, k) for k in ("interface", "channel", "port")}
    options = {k: v for k, v in options.items() if v is not None}
    # the options join the file's table, so both are checked by the same rules
    can_table = {**tables.get("can", {}), **options}
    can_where = f"{where} [can]" + (f" with --{' --'.join(options)}" if options else "")
    can_cfg = load_section(CanConfig, can_table, can_where)
    vcu_cfg = load_section(VcuConfig, tables.get("sim_vcu", {}), f"{where} [sim_vcu]")
    return can_cfg, vcu_cfg


def _check_args(args: argparse.Namespace) -> None:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration}: allowed is a number of seconds > 0")
    if args.log is not None:
        check_output(args.log, "--log", force=args.force, inputs=[("--config", args.config)])


def _emit(record: dict[str, object]) -> None:
    print(json.dumps(record), flush=True)


async def _main(
    can_cfg: CanConfig, vcu_cfg: VcuConfig, log: str | None, duration: float | None
) -> int:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    async with SimVcu(vcu_cfg, can_cfg, log_path=log) as vcu:
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        loop.add_signal_handler(signal.SIGUSR1, vcu.trigger_estop)
        loop.add_signal_handler(signal.SIGUSR2, vcu.release_estop)
        # A stop (signal or --duration) must work even while the bus will not open.
        deadline = None if duration is None else loop.time() + duration
        opened = asyncio.ensure_future(vcu.session.opened.wait())
        stopping = asyncio.ensure_future(stop.wait())
        assert vcu.task is not None
        vcu.task.add_done_callback(lambda _: stop.set())  # a dead VCU ends the process
        try:
            await asyncio.wait({opened, stopping}, timeout=duration,
                               return_when=asyncio.FIRST_COMPLETED)
        finally:
            opened.cancel()
        if vcu.session.opened.is_set() and not stop.is_set():
            _emit({"event": "ready", "interface": can_cfg.interface, "channel": can_cfg.channel})
            remaining = None if deadline is None else max(0.0, deadline - loop.time())
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(remaining):
                    await stopping
        stopping.cancel()
        never_opened = vcu.session.health.connects == 0
        failed = vcu.failure is not None or never_opened
        counts = dict(vcu.state.counts)
        counts.update({f"bus_{k}": v for k, v in vcu.session.counts.items()})
        _emit(
            {
                "event": "stopped",
                "supervision": vcu.state.supervision,
                "speed_mps": vcu.state.vehicle.speed_mps,
                "ticks": vcu.ticks,
                "overruns": vcu.overruns,
                "counts": counts,
                **({"error": repr(vcu.failure)} if vcu.failure is not None else {}),
            }
        )
    if never_opened:
        raise AugvError(
            f"the {can_cfg.interface} bus {can_cfg.channel} never opened: "
            f"{vcu.session.health.last_error}"
        )
    return 1 if failed else 0


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    can_cfg, vcu_cfg = _configs(args)
    # Events go to stderr: stdout carries the ready/stopped lines a supervisor waits for.
    from augv.app import log
    log.configure(sys.stderr)
    return asyncio.run(_main(can_cfg, vcu_cfg, args.log, args.duration))
