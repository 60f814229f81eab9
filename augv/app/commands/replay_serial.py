"""``augv replay-serial LOG [--rate X] [--link PATH]``: serve a recorded log on a pseudo-terminal.

Like gpsd's gpsfake: the log's bytes go out of a new pty at their recorded pace (an augv-raw
recording) or one receiver cycle per 1/epoch_hz seconds (a plain NMEA log), for a driver that
opens the slave as if it were the device. ``--link`` creates a symbolic link to the slave; it
replaces only a link to a pseudo-terminal (an earlier run's), never a file or a directory, and
is removed at the end if it still points at this run's pty. See docs/drivers.md.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from dataclasses import dataclass, field

from augv.app.args import add_field_option
from augv.app.commands import plain
from augv.app.files import read_input
from augv.core.config import spec
from augv.core.errors import InputError
from augv.core.log import get_logger
from drivers import recording
from drivers.pty import LinkRefused, PtyDevice

log = get_logger(__name__)


@dataclass(frozen=True)
class ReplayOptions:
    """The pacing options, checked as configuration values are."""

    rate: float = field(
        default=1.0,
        metadata=spec(
            min=0.0, max=1e6,
            doc="multiple of the recorded pace: 2 twice as fast, 0 as fast as read",
        ),
    )
    epoch_hz: float | None = field(
        default=None,
        metadata=spec(
            min=0.01, max=1000.0,
            doc="plain logs: receiver cycles per second, else inferred from the time fields",
        ),
    )
    hold_s: float = field(
        default=1.0,
        metadata=spec(min=0.0, max=86400.0, doc="seconds to keep the pty open after the end"),
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay-serial",
        help="serve a recorded log on a pty at its recorded pace (as gpsfake does)",
        description=plain(__doc__).split("\n\n")[0],
    )
    p.add_argument("log", help="an augv-raw recording or a plain log (e.g. NMEA)")
    add_field_option(p, "--rate", ReplayOptions, "rate", default=ReplayOptions.rate)
    add_field_option(p, "--epoch-hz", ReplayOptions, "epoch_hz", metavar="HZ")
    p.add_argument(
        "--link",
        help="symbolic link to create to the pty slave (like gpsfake); an existing link to a "
        "pty is replaced, anything else at that path is refused",
    )
    p.add_argument(
        "--no-wait",
        action="store_true",
        help="start at once instead of waiting for a reader to open the pty",
    )
    add_field_option(p, "--hold", ReplayOptions, "hold_s", default=ReplayOptions.hold_s,
                     metavar="S")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    data = read_input(args.log, "log")
    if not data:
        raise InputError(f"{args.log}: empty file, nothing to replay")
    schedule, how = recording.plan(data, args.epoch_hz)
    if not schedule:
        raise InputError(f"{args.log}: no device bytes to replay ({how})")
    return asyncio.run(_serve(args, schedule, how))


def _open(link: str | None) -> PtyDevice:
    try:
        return PtyDevice(link=link)
    except LinkRefused as exc:
        raise InputError(f"--link {link}: {exc.strerror}") from None
    except OSError as exc:
        if link is None:
            raise  # no pty to be had: a failure of the machine, not of the arguments
        raise InputError(f"--link {link}: cannot be created: {exc.strerror}") from None


async def _serve(args: argparse.Namespace, schedule: recording.Schedule, how: str) -> int:
    # SIGTERM (systemctl stop, a test harness) ends the replay like Ctrl-C: through the finally
    # below, so the link does not outlive the pty it points at.
    task = asyncio.current_task()
    assert task is not None
    loop = asyncio.get_running_loop()
    terminated = False

    def on_sigterm() -> None:
        nonlocal terminated
        terminated = True
        task.cancel()

    loop.add_signal_handler(signal.SIGTERM, on_sigterm)
    dev = _open(args.link)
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
        await asyncio.sleep(args.hold_s)
    except asyncio.CancelledError:
        log.info("replay_stopped", log=args.log, signal="SIGTERM" if terminated else "SIGINT")
        return 143 if terminated else 130  # 128 + the signal, as a shell reports it
    finally:
        dev.close()
        dev.remove_link()
        with contextlib.suppress(RuntimeError):
            loop.remove_signal_handler(signal.SIGTERM)
    if dev.dropped_bytes:
        print(f"warning: {dev.dropped_bytes} bytes dropped (reader too slow)", file=sys.stderr)
    return 0
