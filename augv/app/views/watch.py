"""What the status clients show: text for ``augv status`` and the ``rich`` screen of ``augv watch``.

The grid is drawn one character per screen cell, row 0 (nearest the vehicle) at the bottom and
column 0 (leftmost) on the left, so the vehicle sits under the bottom edge looking up. A grid larger
than the space it gets is downsampled by whole blocks of cells, and a block shows the class that
matters most to a driver among its cells (obstacle, then c-space, trench, unknown, road,
cross-country): an obstacle never vanishes from the screen by being averaged away. The path, the
goal and the look-ahead point are drawn over the classes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from augv.app.vehicle.status.codec import MAP_LEGEND, MapClass, MapView

CHARS: dict[int, str] = {
    MapClass.CROSS_COUNTRY: ".",
    MapClass.ROAD: "=",
    MapClass.TRENCH: "~",
    MapClass.OBSTACLE: "#",
    MapClass.CSPACE: "+",
    MapClass.UNKNOWN: " ",
}
PATH_CHAR, GOAL_CHAR, LOOKAHEAD_CHAR = "*", "G", "L"
VEHICLE_CHAR = "^"
STYLES: dict[str, str] = {
    ".": "color(137)",
    "=": "bright_white on grey30",
    "~": "bright_blue",
    "#": "bold bright_white on red",
    "+": "red",
    " ": "on grey11",
    PATH_CHAR: "bold bright_green",
    GOAL_CHAR: "bold black on bright_yellow",
    LOOKAHEAD_CHAR: "bold black on bright_cyan",
    VEHICLE_CHAR: "bold bright_yellow",
}
# most important first: what a block of cells shows when it is drawn as one character
PRIORITY = (
    MapClass.OBSTACLE,
    MapClass.CSPACE,
    MapClass.TRENCH,
    MapClass.UNKNOWN,
    MapClass.ROAD,
    MapClass.CROSS_COUNTRY,
)
HEALTH_STYLES = {"OK": "green", "STALE": "yellow", "FAULT": "bold red", "ABSENT": "dim"}
UNKNOWN_TEXT = "—"


# --- values ---------------------------------------------------------------------------------------


def num(value: object, fmt: str = ".1f", unit: str = "") -> str:
    """A number with its unit, or a dash for null (unknown)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return UNKNOWN_TEXT
    return f"{value:{fmt}}{unit}"


def _get(obj: Mapping[str, Any] | None, *keys: str) -> Any:
    for key in keys:
        if not isinstance(obj, Mapping):
            return None
        obj = obj.get(key)
    return obj


def command_text(frame: Mapping[str, Any]) -> str:
    cmd = frame.get("command") or {}
    return (
        f"{cmd.get('mode') or frame.get('mode') or UNKNOWN_TEXT}  "
        f"heading {num(cmd.get('heading_deg'), '+.1f', '°')}  "
        f"speed {num(cmd.get('speed_mps'), '.2f', ' m/s')}  "
        f"stop {cmd.get('stop_reason') or frame.get('stop_reason') or UNKNOWN_TEXT}"
    )


def pose_text(frame: Mapping[str, Any]) -> str:
    p = frame.get("pose") or {}
    return (
        f"east {num(p.get('east_m'), '.1f', ' m')}  north {num(p.get('north_m'), '.1f', ' m')}  "
        f"heading {num(p.get('heading_deg'), '.1f', '°')}  "
        f"speed {num(p.get('speed_mps'), '.2f', ' m/s')}  ±{num(p.get('std_m'), '.1f', ' m')}"
    )


def fix_text(frame: Mapping[str, Any]) -> str:
    f = frame.get("fix") or {}
    valid = f.get("valid")
    state = "valid" if valid is True else "invalid" if valid is False else UNKNOWN_TEXT
    return (
        f"{state}  lat {num(f.get('lat'), '.6f')}  lon {num(f.get('lon'), '.6f')}  "
        f"hdop {num(f.get('hdop'), '.1f')}  age {num(f.get('age_s'), '.2f', ' s')}"
    )


def waypoint_text(frame: Mapping[str, Any]) -> str:
    """``4/12 wp3  41.2 m``: the waypoint's place in the route (from 1) of its count."""
    w = frame.get("waypoint")
    if not isinstance(w, Mapping):
        return UNKNOWN_TEXT
    index, count = w.get("index"), w.get("count")
    k = str(index + 1) if isinstance(index, int) and not isinstance(index, bool) else UNKNOWN_TEXT
    n = str(count) if isinstance(count, int) and not isinstance(count, bool) else UNKNOWN_TEXT
    name = w.get("name")
    return f"{k}/{n}" + (f" {name}" if name else "") + f"  {num(w.get('distance_m'), '.1f', ' m')}"


def inputs_rows(frame: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(name, health, age) of every input, in the order the process sent them."""
    inputs = frame.get("inputs")
    if not isinstance(inputs, Mapping):
        return []
    return [
        (str(name), str(_get(v, "health") or UNKNOWN_TEXT), num(_get(v, "age_s"), ".2f", " s"))
        for name, v in inputs.items()
    ]


def timing_rows(frame: Mapping[str, Any]) -> list[tuple[str, str, str, str, str]]:
    """(what, last, median, p99, max) in ms for compute time and wake lateness."""
    t = frame.get("timings") or {}
    rows = []
    for key, label in (("compute_ms", "compute"), ("lateness_ms", "lateness")):
        s = t.get(key) or {}
        rows.append((label, *(num(s.get(k), ".2f") for k in ("last", "median", "p99", "max"))))
    return rows


def counts_text(frame: Mapping[str, Any]) -> str:
    t = frame.get("timings") or {}
    return "  ".join(
        f"{k} {t.get(k) if t.get(k) is not None else UNKNOWN_TEXT}"
        for k in ("frames", "overruns", "skipped")
    )


def summary(version: Mapping[str, Any], path: str, poll: Mapping[str, Any],
            map_view: MapView | None = None) -> str:
    """The text of ``augv status``."""
    head = (
        f"augv {version.get('release', UNKNOWN_TEXT)} at {path} "
        f"(protocol {version.get('proto_major')}.{version.get('proto_minor')})"
    )
    frame = poll.get("frame")
    if not isinstance(frame, Mapping):
        return head + "\nno frame yet: the process is starting"
    lines = [
        head,
        f"frame      {frame.get('seq', UNKNOWN_TEXT)}  time {num(frame.get('time'), '.3f', ' s')}"
        f"  utc {frame.get('utc') or UNKNOWN_TEXT}",
        f"mode       {frame.get('mode') or UNKNOWN_TEXT}  stop reason "
        f"{frame.get('stop_reason') or UNKNOWN_TEXT}",
        f"command    {command_text(frame)}",
        f"pose       {pose_text(frame)}",
        f"fix        {fix_text(frame)}",
        f"waypoint   {waypoint_text(frame)}",
        "inputs",
    ]
    rows = inputs_rows(frame)
    width = max((len(r[0]) for r in rows), default=0)
    lines += [f"  {name.ljust(width)}  {health.ljust(6)}  {age}" for name, health, age in rows]
    lines.append("timings" + " " * 5 + "".join(h.rjust(10) for h in ("last", "median", "p99",
                                                                    "max")) + "  ms")
    for label, *vals in timing_rows(frame):
        lines.append(f"  {label:<10}" + "".join(v.rjust(10) for v in vals))
    lines.append(f"  {counts_text(frame)}")
    if map_view is not None:
        lines.append(map_summary(map_view))
    return "\n".join(lines)


def map_summary(m: MapView) -> str:
    counts = np.bincount(m.classes.ravel(), minlength=len(MapClass))
    classes = ", ".join(
        f"{m.legend.get(int(k), str(int(k)))} {int(counts[k])}" for k in range(len(counts))
        if counts[k]
    )
    goal = UNKNOWN_TEXT if m.goal is None else f"({m.goal[0]}, {m.goal[1]})"
    look = UNKNOWN_TEXT if m.lookahead is None else f"({m.lookahead[0]}, {m.lookahead[1]})"
    return (
        f"map        seq {m.seq}  {m.grid.rows}x{m.grid.cols} cells of {m.grid.resolution_m:g} m"
        f"  path {len(m.path)} cells  goal {goal}  look-ahead {look}\n"
        f"  cells    {classes}"
    )


# --- the grid -------------------------------------------------------------------------------------


def grid_steps(rows: int, cols: int, max_rows: int, max_cols: int) -> tuple[int, int]:
    """Cells per character along rows and columns for the grid to fit the space given."""
    return max(1, math.ceil(rows / max(1, max_rows))), max(1, math.ceil(cols / max(1, max_cols)))


def char_grid(m: MapView, max_rows: int, max_cols: int) -> list[str]:
    """The map as lines of characters, the farthest row first (top of the screen)."""
    rows, cols = m.classes.shape
    sr, sc = grid_steps(rows, cols, max_rows, max_cols)
    out_r, out_c = math.ceil(rows / sr), math.ceil(cols / sc)
    # rank of each class: higher is more important; padding ranks below every class
    rank_of = np.zeros(256, dtype=np.int8)
    for i, cls in enumerate(reversed(PRIORITY)):
        rank_of[cls] = i + 1
    rank = np.zeros((out_r * sr, out_c * sc), dtype=np.int8)
    rank[:rows, :cols] = rank_of[m.classes]
    blocks = rank.reshape(out_r, sr, out_c, sc).max(axis=(1, 3))
    by_rank = np.array([" "] + [CHARS[c] for c in reversed(PRIORITY)])
    chars = by_rank[blocks]
    for cells, ch in ((m.path, PATH_CHAR),):
        if len(cells):
            chars[cells[:, 0] // sr, cells[:, 1] // sc] = ch
    if m.goal is not None:
        chars[m.goal[0] // sr, m.goal[1] // sc] = GOAL_CHAR
    if m.lookahead is not None:
        chars[m.lookahead[0] // sr, m.lookahead[1] // sc] = LOOKAHEAD_CHAR
    return ["".join(row) for row in chars[::-1]]


def vehicle_column(m: MapView, max_cols: int) -> int | None:
    """The character column under which the vehicle's centre line (y = 0) runs, if on the grid."""
    c = math.floor(m.grid.y_max_m / m.grid.resolution_m)
    if not 0 <= c < m.grid.cols:
        return None
    return c // grid_steps(m.grid.rows, m.grid.cols, 1, max_cols)[1]


def _styled(lines: list[str]) -> Text:
    text = Text(no_wrap=True, overflow="crop")
    for i, line in enumerate(lines):
        if i:
            text.append("\n")
        run_start = 0
        for j in range(1, len(line) + 1):
            if j == len(line) or line[j] != line[run_start]:
                text.append(line[run_start:j], style=STYLES.get(line[run_start], ""))
                run_start = j
    return text


def legend_text() -> Text:
    """Each class's character in brackets, then its name: ``[=] road  [ ] unknown``. The
    brackets show the blank of an unknown cell as a character of its own (without them the
    legend read "... unknown = road")."""
    text = Text()
    items = [(CHARS[c], MAP_LEGEND[c]) for c in PRIORITY]
    items += [(PATH_CHAR, "path"), (GOAL_CHAR, "goal"), (LOOKAHEAD_CHAR, "look-ahead"),
              (VEHICLE_CHAR, "vehicle")]
    for i, (ch, name) in enumerate(items):
        text.append("  " if i else "")
        text.append("[")
        text.append(ch, style=STYLES.get(ch, ""))
        text.append(f"] {name}")
    return text


# --- the watch screen -----------------------------------------------------------------------------


@dataclass
class WatchState:
    """What ``augv watch`` knows: set by the command as objects arrive."""

    path: str
    version: Mapping[str, Any] | None = None
    frame: Mapping[str, Any] | None = None
    map: MapView | None = None
    connected: bool = False
    reason: str = ""  # why there is no connection
    frame_age_s: float | None = None  # since the last FRAME arrived
    error: str = ""  # the last ERROR the server sent


SIDE_WIDTH = 46


def _side(state: WatchState) -> RenderableType:
    frame = state.frame or {}
    cmd = Text(command_text(frame) if frame else UNKNOWN_TEXT, style="bold")
    info = Table.grid(padding=(0, 1))
    info.add_column(style="dim")
    info.add_column()
    info.add_row("frame", f"{frame.get('seq', UNKNOWN_TEXT)}  {frame.get('utc') or ''}")
    info.add_row("pose", pose_text(frame).replace("  heading", "\nheading"))
    info.add_row("fix", fix_text(frame).replace("  hdop", "\nhdop"))
    info.add_row("waypoint", waypoint_text(frame))
    inputs = Table(box=None, padding=(0, 1), show_edge=False, header_style="dim")
    inputs.add_column("input")
    inputs.add_column("health")
    inputs.add_column("age", justify="right")
    for name, health, age in inputs_rows(frame):
        inputs.add_row(name, Text(health, style=HEALTH_STYLES.get(health, "")), age)
    timings = Table(box=None, padding=(0, 1), show_edge=False, header_style="dim")
    for col in ("ms", "last", "median", "p99", "max"):
        timings.add_column(col, justify="left" if col == "ms" else "right")
    for row in timing_rows(frame):
        timings.add_row(*row)
    parts: list[RenderableType] = [
        Panel(cmd, title="command", title_align="left"),
        Panel(info, title="state", title_align="left"),
        Panel(inputs, title="inputs", title_align="left"),
        Panel(Group(timings, Text(counts_text(frame), style="dim")), title="timings",
              title_align="left"),
    ]
    if state.map is not None:
        parts.append(Panel(legend_text(), title="legend", title_align="left"))
    if state.error:
        parts.append(Text(f"server: {state.error}", style="yellow"))
    return Group(*parts)


def render(state: WatchState, width: int, height: int) -> RenderableType:
    """The whole screen for a terminal of ``width`` x ``height`` characters."""
    release = (state.version or {}).get("release", "")
    if not state.connected:
        msg = Text(f"waiting for augv at {state.path}", style="bold yellow")
        if state.reason:
            msg.append(f"\n{state.reason}", style="dim")
        msg.append("\nCtrl-C to quit", style="dim")
        return Panel(msg, title="augv watch", title_align="left")
    stale = ""
    if state.frame_age_s is not None and state.frame_age_s > 1.0:
        stale = f"  no frame for {state.frame_age_s:.1f} s"
    header = Text(f"augv {release} at {state.path}", style="bold")
    header.append(stale, style="bold red")
    header.append("   Ctrl-C to quit", style="dim")
    # the grid's panel gets what the side column and the header leave: 2 for its border, 1 for
    # the vehicle's line under it
    grid_w = max(8, width - SIDE_WIDTH - 2)
    grid_h = max(4, height - 1 - 2 - 1)
    if state.map is None:
        grid_body: RenderableType = Text("no map yet", style="dim")
        title = "map"
    else:
        m = state.map
        lines = char_grid(m, grid_h, grid_w)
        sr, sc = grid_steps(m.grid.rows, m.grid.cols, grid_h, grid_w)
        vc = vehicle_column(m, grid_w)
        width_chars = len(lines[0]) if lines else 0
        vehicle = Text(no_wrap=True, overflow="crop")
        if vc is not None:
            vehicle.append(" " * vc)
            vehicle.append(VEHICLE_CHAR, style=STYLES[VEHICLE_CHAR])
            note = f" {m.grid.x_min_m:g} m behind"
            if vc + 1 + len(note) <= width_chars:
                vehicle.append(note, style="dim")
        grid_body = Group(_styled(lines), vehicle)
        res = m.grid.resolution_m
        title = f"map {m.seq} · a char is {sc * res:g} m wide, {sr * res:g} m deep"
    grid_panel = Panel(grid_body, title=title, title_align="left", expand=False)
    body = Table.grid(padding=(0, 1))
    body.add_column(no_wrap=True)
    body.add_column(width=SIDE_WIDTH - 1)
    body.add_row(grid_panel, _side(state))
    return Group(header, body)
