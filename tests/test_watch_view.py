"""The watch screen without a terminal: the character grid, its downsampling, the layout."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from augv.app.commands.watch import _CtrlC
from augv.app.vehicle.status.codec import MapClass, decode_map, make_map
from augv.app.views import watch as view
from augv.core.grid import Grid
from tests.status_fakes import frame

X, R, T, OB, C, U = (MapClass.CROSS_COUNTRY, MapClass.ROAD, MapClass.TRENCH, MapClass.OBSTACLE,
                    MapClass.CSPACE, MapClass.UNKNOWN)


def map_view(classes: list[list[int]], path=(), goal=None, lookahead=None,  # type: ignore[no-untyped-def]
             y_max_m: float = 0.4):
    a = np.array(classes, dtype=np.uint8)
    grid = Grid(a.shape[0], a.shape[1], 0.2, 3.0, y_max_m)
    return decode_map(make_map(1, a, grid, list(path), goal, lookahead))


def test_one_character_per_cell_row_0_at_the_bottom() -> None:
    m = map_view(
        [[X, R, T, OB],
         [C, U, X, X],
         [X, X, X, X]],
        path=[(0, 0), (1, 0)], goal=(2, 0),
    )
    assert view.char_grid(m, 10, 10) == [
        "G...",
        "* ..",
        "*=~#",
    ]


def test_a_block_shows_the_class_that_matters_most() -> None:
    m = map_view(
        [[R, R, X, OB],
         [R, U, X, X],
         [T, X, C, X],
         [X, X, X, R]],
    )
    # 2 x 2 blocks: (rows 0-1, cols 0-1) road + unknown -> unknown; (0-1, 2-3) obstacle;
    # (2-3, 0-1) trench; (2-3, 2-3) c-space over road and cross-country
    assert view.char_grid(m, 2, 2) == [
        "~+",
        " #",
    ]


def test_a_partial_block_at_the_edge_shows_only_its_own_cells() -> None:
    rows = [[X] * 5 for _ in range(5)]
    rows[4][4] = R
    m = map_view(rows, path=[(4, 0)], lookahead=(0, 4))
    # steps of 3: blocks rows 0-2 / 3-4, cols 0-2 / 3-4; the padding beyond 5 counts as nothing
    assert view.grid_steps(5, 5, 2, 2) == (3, 3)
    assert view.char_grid(m, 2, 2) == [
        "*=",
        ".L",
    ]


def test_the_path_goal_and_lookahead_are_drawn_over_an_obstacle_block() -> None:
    m = map_view([[OB, OB], [OB, OB]], path=[(0, 0)], goal=(1, 1), lookahead=(1, 0))
    assert view.char_grid(m, 5, 5) == ["LG", "*#"]
    assert view.char_grid(m, 1, 1) == ["L"]  # the look-ahead is drawn last


def test_the_vehicle_column_is_where_y_is_0() -> None:
    m = map_view([[X] * 75], y_max_m=7.5)
    assert view.vehicle_column(m, 100) == 37  # cell 37 spans y in (-0.1, 0.1]
    assert view.vehicle_column(m, 30) == 37 // 3
    off = map_view([[X] * 4], y_max_m=-1.0)  # the grid lies right of the vehicle
    assert view.vehicle_column(off, 100) is None


def screen(state: view.WatchState, width: int = 120, height: int = 50) -> list[str]:
    console = Console(file=io.StringIO(), width=width, height=height, record=True,
                      color_system=None, legacy_windows=False)
    console.print(view.render(state, width, height))
    return console.export_text().splitlines()


def test_the_screen_of_a_75_by_75_map_downsampled_to_120_by_50() -> None:
    classes = np.zeros((75, 75), dtype=np.uint8)
    classes[60:62, 10:12] = MapClass.OBSTACLE  # one 2 x 2 block of the screen
    path = [(r, 37) for r in range(75)]
    grid = Grid(75, 75, 0.2, 3.0, 7.5)
    m = decode_map(make_map(5, classes, grid, path, (74, 37), (10, 37)))
    state = view.WatchState(path="/run/augv/status.sock", version={"release": "0.1.0"},
                            frame=frame(5), map=m, connected=True, frame_age_s=0.0)
    lines = screen(state)
    assert len(lines) <= 50
    assert lines[0].startswith("augv 0.1.0 at /run/augv/status.sock")
    top = next(i for i, line in enumerate(lines) if line.startswith("╭─ map 5"))
    assert "a char is 0.4 m wide, 0.4 m deep" in lines[top]
    grid_lines = [line[2:2 + 38] for line in lines[top + 1 : top + 1 + 38]]
    # 75 rows in steps of 2: 38 lines; rows 60-61 are line 30 from the bottom, cols 10-11 are
    # character 5
    assert grid_lines[37 - 30][5] == "#"
    assert sum(line.count("#") for line in grid_lines) == 1
    assert [line[18] for line in grid_lines] == ["G"] + ["*"] * 31 + ["L"] + ["*"] * 5
    assert lines[top + 39][2 + 18] == "^"
    text = "\n".join(lines)
    assert "DRIVE  heading -3.2°  speed 4.50 m/s" in text
    assert "lasers.terrain  STALE   0.61 s" in text


def test_the_waiting_screen_names_the_path_and_the_reason() -> None:
    state = view.WatchState(path="/tmp/x/status.sock", reason="no status socket at /tmp/x")
    text = "\n".join(screen(state))
    assert "waiting for augv at /tmp/x/status.sock" in text
    assert "no status socket at /tmp/x" in text


def test_a_stale_stream_is_said_on_the_header() -> None:
    state = view.WatchState(path="p", version={"release": "0.1.0"}, frame=frame(1),
                            connected=True, frame_age_s=3.25)
    lines = screen(state)
    assert "no frame for 3.2 s" in lines[0]
    assert any("no map yet" in line for line in lines)


def test_unknown_values_are_dashes_not_errors() -> None:
    f = {"seq": 1, "command": {"heading_deg": None, "speed_mps": float("nan")},
         "inputs": {"gps": {"health": "ABSENT", "age_s": None}}, "waypoint": None}
    assert view.command_text(f) == "—  heading —  speed —  stop —"
    assert view.inputs_rows(f) == [("gps", "ABSENT", "—")]
    assert view.waypoint_text(f) == "—"
    assert view.timing_rows(f)[0] == ("compute", "—", "—", "—", "—")


def test_ctrl_c_is_a_flag_first_and_an_interrupt_the_second_time() -> None:
    c = _CtrlC()
    c(2, None)
    assert c.pressed
    with pytest.raises(KeyboardInterrupt):
        c(2, None)


def test_the_legend_names_each_class_by_its_own_character() -> None:
    """Each class's character in brackets before its name, as in docs/status.md: the blank of
    an unknown cell reads as a character, so no name runs into the next one's character."""
    from augv.app.vehicle.status.codec import MAP_LEGEND

    text = view.legend_text().plain
    pairs = dict((name, ch) for ch, name in re.findall(r"\[(.)\] ([a-z-]+)", text))
    for cls in MapClass:
        assert pairs[MAP_LEGEND[cls]] == view.CHARS[cls], (cls, text)
    assert "unknown = road" not in text and "[ ] unknown" in text
    # the class numbers are those docs/status.md gives
    doc = (Path(__file__).parent.parent / "docs" / "status.md").read_text()
    table = dict(re.findall(r"^\| (\d) \| ([a-z-]+) \|", doc, re.M))
    assert {int(k): v for k, v in table.items()} == {int(c): MAP_LEGEND[c] for c in MapClass}
