"""``augv replay-serial LOG [--rate X] [--link PATH]``: serve a recorded log on a pseudo-terminal.

Like gpsd's gpsfake: the log's bytes go out of a new pty at their recorded pace (an augv-raw
recording) or one receiver cycle per 1/epoch_hz seconds (a plain NMEA log), for a driver that
opens the slave as if it were the device. See docs/drivers.md.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path

from augv.core.errors import InputError
from augv.core.log import get_logger
from drivers import recording
from drivers.pty import PtyDevice

log = get_logger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay-serial",
        help="serve a recorded log on a pty at its recorded pace (as gpsfake does)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("log", help="an augv-raw recording or a plain log (e.g. NMEA)")
    p.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="multiple of the recorded pace: 2 twice as fast, 0 as fast as read (default 1)",
    )
    p.add_argument(
        "--epoch-hz",
        type=float,
        default=None,
        help="plain logs: receiver cycles per second (default: inferred from the time fields)",
    )
    p.add_argument("--link", help="symbolic link to create to the pty slave (like gpsfake)")
    p.add_argument(
        "--no-wait",
        action="store_true",
        help="start at once instead of waiting for a reader to open the pty",
    )
    p.add_argument(
        "--hold", type=float, default=1.0, help="seconds to keep the pty open after the end"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.rate < 0:
        raise InputError(f"--rate {args.rate}: must be >= 0")
    if args.epoch_hz is not None and args.epoch_hz <= 0:
        raise InputError(f"--epoch-hz {args.epoch_hz}: must be > 0")
    try:
        data = Path(args.log).read_bytes()
    except OSError as exc:
        raise InputError(f"{args.log}: cannot be read: {exc.strerror}") from None
    schedule, how = recording.plan(data, args.epoch_hz)
    return asyncio.run(_serve(args, schedule, how))


async def _serve(args: argparse.Namespace, schedule: recording.Schedule, how: str) -> int:
    dev = PtyDevice(link=args.link)
    try:
        span = schedule[-1][0] if schedule else 0.0
        print(
            f"serving {args.log} on {dev.slave_path}"
            + (f" (link {args.link})" if args.link else "")
            + f": {how}, {span:.1f} s recorded, rate {args.rate:g}",
            flush=True,
        )
        if not args.no_wait:
            await recording.wait_listener(dev)
        sent = await recording.replay(schedule, dev, args.rate)
        log.info("replay_done", log=args.log, bytes=sent, dropped=dev.dropped_bytes)
        await asyncio.sleep(args.hold)
    finally:
        dev.close()
        if args.link:
            Path(args.link).unlink(missing_ok=True)
    if dev.dropped_bytes:
        print(f"warning: {dev.dropped_bytes} bytes dropped (reader too slow)", file=sys.stderr)
    return 0
