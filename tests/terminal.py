"""A real terminal for the terminal programs' tests: a private tmux server, read with
``capture-pane`` (what the screen shows, not the bytes drawn to it)."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable
from pathlib import Path

WAIT_S = 30.0  # a bound on a hang, not a measurement


class Tmux:
    """One private tmux server: its socket in the test's own directory, no user configuration;
    the program runs in the session ``session``."""

    def __init__(self, folder: Path, session: str = "watch") -> None:
        self.socket = folder / "tmux.sock"
        self.session = session

    def __call__(self, *args: str) -> str:
        r = subprocess.run(["tmux", "-S", str(self.socket), "-f", "/dev/null", *args],
                           capture_output=True, text=True, timeout=10)
        assert r.returncode == 0, r.stderr
        return r.stdout

    def screen(self) -> list[str]:
        return self("capture-pane", "-p", "-t", self.session).splitlines()

    def wait_for(self, what: str, cond: Callable[[list[str]], bool]) -> list[str]:
        end = time.monotonic() + WAIT_S
        while True:
            lines = self.screen()
            if cond(lines):
                return lines
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {what}; screen:\n" +
                                     "\n".join(lines))
            time.sleep(0.1)

    def kill(self) -> None:
        subprocess.run(["tmux", "-S", str(self.socket), "kill-server"], capture_output=True,
                       timeout=10)
        self.socket.unlink(missing_ok=True)
