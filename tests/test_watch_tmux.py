"""``augv watch`` in a real terminal (a private tmux server, 120 x 50), against the real status
server publishing known frames and a known map."""

from __future__ import annotations

import os
import shlex
import shutil
import sys
import time
from pathlib import Path

import pytest

from tests.status_fakes import (
    GOAL,
    LOOKAHEAD,
    OBSTACLE_COLS,
    OBSTACLE_ROWS,
    PATH,
    ROAD_COLS,
    SMALL_GRID,
    ServerThread,
)
from tests.terminal import WAIT_S, Tmux

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")


def expected_grid() -> list[str]:
    """The small map as it must be drawn, built from its description, far row first."""
    rows, cols = SMALL_GRID.shape
    g = [["."] * cols for _ in range(rows)]
    for r in range(rows):
        for c in ROAD_COLS:
            g[r][c] = "="
    for r in range(14, 20):
        for c in range(4, 11):
            g[r][c] = "+"
    for r in OBSTACLE_ROWS:
        for c in OBSTACLE_COLS:
            g[r][c] = "#"
    for r in range(5, 7):
        for c in range(30, 38):
            g[r][c] = "~"
    for r in range(26, 30):
        for c in range(0, 6):
            g[r][c] = " "
    for r, c in PATH:
        g[r][c] = "*"
    g[GOAL[0]][GOAL[1]] = "G"
    g[LOOKAHEAD[0]][LOOKAHEAD[1]] = "L"
    return ["".join(row) for row in reversed(g)]


def drawn_grid(lines: list[str]) -> tuple[list[str], str]:
    """The grid's lines inside the map panel (after its border and padding) and the line under
    them (the vehicle's)."""
    top = next(i for i, line in enumerate(lines) if has_map([line]))
    rows, cols = SMALL_GRID.shape
    body = [line[2 : 2 + cols] for line in lines[top + 1 : top + 1 + rows]]
    return body, lines[top + 1 + rows]


def has_map(lines: list[str]) -> bool:
    """The map panel's title once a map has arrived: its seq and the scale."""
    return any(line.startswith("╭─ map ") and " a char is " in line for line in lines)


def has_command(lines: list[str]) -> bool:
    return any("DRIVE  heading -3.2°  speed 4.50 m/s" in line for line in lines)


def shows_everything(lines: list[str]) -> bool:
    return has_command(lines) and has_map(lines) and drawn_grid(lines)[0] == expected_grid()


def test_watch_draws_the_grid_and_the_command_reconnects_and_quits_on_ctrl_c(
    tmp_path: Path, tmux: Tmux
) -> None:
    path = tmp_path / "status.sock"
    server = ServerThread(path, period_s=0.05)
    server.start()
    try:
        # COLUMNS and LINES of the test's environment would fix rich's size at theirs. The exit
        # status goes to a file: tmux, which also learns it, at times leaves its child unreaped.
        # bash waits out a child that handles Ctrl-C itself and goes on to write it.
        exit_file = tmp_path / "exit_status"
        watch = " ".join([
            "env", "-u", "COLUMNS", "-u", "LINES", f"PYTHONPATH={ROOT}", "LC_ALL=C.UTF-8",
            "TERM=xterm-256color",
            f"NUMBA_CACHE_DIR={os.environ.get('NUMBA_CACHE_DIR', ROOT / '.numba_cache')}",
            sys.executable, "-m", "augv", "watch", "--socket", str(path),
        ])
        cmd = shlex.join(["bash", "-c", f"{watch}; echo $? > {shlex.quote(str(exit_file))}"])
        tmux("new-session", "-d", "-s", "watch", "-x", "120", "-y", "50", cmd)
        # a capture can fall between two writes of one redraw: wait for a whole screen
        lines = tmux.wait_for("the grid and the command", shows_everything)
        body, under = drawn_grid(lines)
        assert body == expected_grid()
        assert under.index("^") == 2 + 20  # y = 0 is column 20 of a grid whose left edge is 4 m
        text = "\n".join(lines)
        assert f"augv 0.1.0 at {path}" in text
        assert "lasers.terrain  STALE   0.61 s" in text
        assert "compute   0.61    0.55  1.20  2.00" in text
        assert "waypoint 4/12 wp3  41.2 m" in text

        # the process goes away: the view says so and waits
        server.stop()
        tmux.wait_for("the waiting screen",
                      lambda ls: any(f"waiting for augv at {path}" in x for x in ls))
        assert not path.exists()
        # and comes back: frames and the map again
        server = ServerThread(path, period_s=0.05)
        server.start()
        lines = tmux.wait_for("frames and the map after the restart", shows_everything)
        assert drawn_grid(lines)[0] == expected_grid()

        tmux("send-keys", "-t", "watch", "C-c")
        end = time.monotonic() + WAIT_S
        while not exit_file.exists() or not exit_file.read_text().strip():
            assert time.monotonic() < end, "augv watch did not exit on Ctrl-C; screen:\n" + (
                "\n".join(tmux.screen()))
            time.sleep(0.1)
        assert exit_file.read_text() == "0\n"
    finally:
        server.stop()
