"""``augv watch [--socket PATH]``: a live view of the running process in the terminal.

It subscribes to the FRAME stream and asks for the MAP after every FRAME, one request at a time:
the map changes every frame (at 4.5 m/s the vehicle moves more than two cells in 100 ms), so a
map only as old as the frame on screen keeps the grid, the path and the command shown together
consistent. The cost is small, because the server encodes the map once per frame whatever the
number of clients, and one outstanding request at most means a slow terminal skips maps instead
of queueing them. When the process goes away the view says it is waiting and reconnects calmly.
"""

from __future__ import annotations

import argparse
import signal
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType

from rich.console import Console
from rich.live import Live

from augv.app.vehicle.status.client import StatusClient
from augv.app.vehicle.status.codec import decode_map
from augv.app.vehicle.status.paths import find_socket_path
from augv.app.views import watch as view
from augv.core.errors import AugvError, InputError

CONNECT_TIMEOUT_S = 2.0
# the longest the loop blocks: the screen is redrawn (the "no frame for" age) and Ctrl-C is
# seen at least this often
TICK_S = 0.25
RETRY_S = 1.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "watch",
        help="live terminal view of the running process: grid, path, command, inputs",
        description="Show the running process's grid, path, command, input health and frame "
        "timings, refreshed with every frame. Waits for the process if it is not running. "
        "Ctrl-C quits.",
    )
    p.add_argument("--socket", type=Path, metavar="PATH",
                   help="the status socket (default: where the process serves it)")
    p.set_defaults(func=run)


class _CtrlC:
    """Ctrl-C as a flag the loop reads, not an exception thrown wherever the interpreter is:
    rich renders through generators, and a KeyboardInterrupt raised while one of them is being
    finalised is printed and ignored, so the view would not quit. A second Ctrl-C raises."""

    def __init__(self) -> None:
        self.pressed = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if self.pressed:
            raise KeyboardInterrupt
        self.pressed = True


def run(args: argparse.Namespace) -> int:
    path = args.socket or find_socket_path()
    console = Console()
    state = view.WatchState(path=str(path))
    ctrl_c = _CtrlC()
    previous = signal.signal(signal.SIGINT, ctrl_c)
    try:
        with Live(console=console, screen=True, auto_refresh=False) as live:

            def show() -> None:
                live.update(view.render(state, console.size.width, console.size.height),
                            refresh=True)

            show()
            while not ctrl_c.pressed:
                try:
                    _session(path, state, show, lambda: ctrl_c.pressed)
                except AugvError as exc:  # StatusUnavailable and any refusal: wait, retry
                    state.reason = str(exc)
                state.connected = False
                if ctrl_c.pressed:
                    break
                show()
                end = time.monotonic() + RETRY_S
                while not ctrl_c.pressed and time.monotonic() < end:
                    time.sleep(TICK_S / 2)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGINT, previous)
    return 0


def _session(path: Path, state: view.WatchState, show: Callable[[], None],
             stop: Callable[[], bool]) -> None:
    """One connection: returns when ``stop()`` says so, raises when the connection is lost."""
    with StatusClient(path, timeout_s=CONNECT_TIMEOUT_S) as client:
        state.version = client.connect()
        state.connected, state.reason, state.error = True, "", ""
        state.frame, state.map, state.frame_age_s = None, None, None
        client.send('?WATCH={"enable":true};')
        map_pending = False
        last_frame = time.monotonic()
        show()
        while not stop():
            try:
                obj = client.receive(timeout_s=TICK_S)
            except TimeoutError:
                state.frame_age_s = time.monotonic() - last_frame
                show()
                continue
            kind = obj["class"]
            if kind == "FRAME":
                state.frame, state.frame_age_s = obj, 0.0
                last_frame = time.monotonic()
                if not map_pending:
                    client.send("?MAP;")
                    map_pending = True
            elif kind == "MAP":
                map_pending = False
                try:
                    state.map, state.error = decode_map(obj), ""
                except InputError as exc:
                    state.error = str(exc)
            elif kind == "ERROR":
                # "no map yet" before the first plan: ask again with the next frame
                map_pending = False
                state.error = str(obj.get("message", ""))
            show()
