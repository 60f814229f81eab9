"""The MAP object: built from a class grid and cells, decoded back by the clients."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from augv.app.vehicle.status.codec import (
    MAP_LEGEND,
    MapClass,
    classes_from_costmap,
    decode_map,
    encode,
    make_map,
)
from augv.core.costmap import CostMap
from augv.core.errors import InputError
from augv.core.grid import Grid

TINY = Grid(rows=2, cols=3, resolution_m=0.5, x_min_m=1.0, y_max_m=0.75)
# bytes 00 01 02 03 04 05, base64 by hand: 000000 000000 000100 000010 | 000000 110000 010000 000101
TINY_B64 = "AAECAwQF"


def test_a_map_is_row_major_base64_with_row_0_first() -> None:
    classes = np.array([[0, 1, 2], [3, 4, 5]], dtype=np.uint8)
    got = make_map(9, classes, TINY, path=[(0, 0), (1, 1)], goal=(1, 2), lookahead=None)
    assert got == {
        "class": "MAP",
        "seq": 9,
        "rows": 2,
        "cols": 3,
        "resolution_m": 0.5,
        "x_min_m": 1.0,
        "y_max_m": 0.75,
        "legend": {"0": "cross-country", "1": "road", "2": "trench", "3": "obstacle",
                   "4": "c-space", "5": "unknown"},
        "classes": TINY_B64,
        "path": [[0, 0], [1, 1]],
        "goal": [1, 2],
        "lookahead": None,
    }
    # and it is one JSON line on the wire
    line = encode(got)
    assert line.endswith(b"\n") and b"\n" not in line[:-1]
    assert json.loads(line) == got


def test_decode_reads_a_hand_written_map() -> None:
    obj = {"class": "MAP", "seq": 4, "rows": 2, "cols": 3, "resolution_m": 0.5, "x_min_m": 1.0,
           "y_max_m": 0.75, "classes": TINY_B64, "path": [[0, 2], [1, 2]], "goal": [1, 2],
           "lookahead": [0, 2]}
    m = decode_map(obj)
    assert m.seq == 4
    assert m.classes.tolist() == [[0, 1, 2], [3, 4, 5]]
    assert m.path.tolist() == [[0, 2], [1, 2]]
    assert (m.goal, m.lookahead) == ((1, 2), (0, 2))
    assert m.grid == TINY
    assert m.legend == MAP_LEGEND  # absent: the protocol's own


@given(
    data=st.data(),
    shape=st.tuples(st.integers(1, 24), st.integers(1, 24)),
)
def test_make_then_decode_gives_back_the_grid_and_the_cells(data: st.DataObject,
                                                            shape: tuple[int, int]) -> None:
    rows, cols = shape
    classes = data.draw(hnp.arrays(np.uint8, shape, elements=st.integers(0, 5)))
    cell = st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1))
    path = data.draw(st.lists(cell, max_size=30))
    goal = data.draw(st.none() | cell)
    look = data.draw(st.none() | cell)
    grid = Grid(rows, cols, 0.2, 3.0, 7.5)
    obj = json.loads(encode(make_map(1, classes, grid, path, goal, look)))
    m = decode_map(obj)
    np.testing.assert_array_equal(m.classes, classes)
    assert m.path.reshape(-1, 2).tolist() == [list(p) for p in path]
    assert m.goal == goal and m.lookahead == look
    assert m.grid == grid


def test_make_map_takes_a_numpy_path() -> None:
    path = np.array([[0, 0], [1, 1]], dtype=np.int32)
    assert make_map(1, np.zeros((2, 3), np.uint8), TINY, path)["path"] == [[0, 0], [1, 1]]
    assert make_map(1, np.zeros((2, 3), np.uint8), TINY, np.empty((0, 2)))["path"] == []


@pytest.mark.parametrize(
    ("classes", "kw", "needle"),
    [
        (np.full((2, 3), 6, np.uint8), {}, "0..5"),
        (np.full((2, 3), -1, np.int16), {}, "0..5"),
        (np.zeros((2, 3), np.float32), {}, "integers"),
        (np.zeros((3, 2), np.uint8), {}, "shape (3, 2)"),
        (np.zeros((2, 3), np.uint8), {"path": [(0, 0), (2, 0)]}, "path cell (2, 0) is off"),
        (np.zeros((2, 3), np.uint8), {"path": [1, 2, 3]}, "path must be"),
        (np.zeros((2, 3), np.uint8), {"goal": (0, 3)}, "goal (0, 3) is off"),
        (np.zeros((2, 3), np.uint8), {"lookahead": "x"}, "lookahead 'x' is not"),
    ],
)
def test_make_map_refuses_what_the_legend_or_the_grid_cannot_hold(
    classes: np.ndarray, kw: dict[str, object], needle: str
) -> None:
    with pytest.raises(InputError, match="MAP: ") as info:
        make_map(1, classes, TINY, **kw)  # type: ignore[arg-type]
    assert needle in str(info.value)


GOOD = {"rows": 2, "cols": 3, "resolution_m": 0.5, "x_min_m": 1.0, "y_max_m": 0.75,
        "classes": TINY_B64}


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"classes": "AAECAw=="}, "4 bytes, rows * cols is 6"),
        ({"classes": "AAEC!wQF"}, "malformed"),
        ({"classes": None}, "malformed"),
        ({"rows": 0, "classes": ""}, "rows and cols"),
        ({"path": [[0, 0], [5, 5]]}, "path cell (5, 5) is off"),
        ({"goal": [1]}, "goal [1] is not"),
        ({"rows": None}, "malformed"),
    ],
)
def test_decode_map_names_what_is_wrong(change: dict[str, object], needle: str) -> None:
    with pytest.raises(InputError) as info:
        decode_map({**GOOD, **change})
    assert needle in str(info.value)


def test_decode_map_names_a_missing_key() -> None:
    obj = dict(GOOD)
    del obj["classes"]
    with pytest.raises(InputError, match="missing key 'classes'"):
        decode_map(obj)


def test_classes_from_a_cost_map_put_obstacles_above_everything() -> None:
    def mask(*cells: tuple[int, int]) -> np.ndarray:
        m = np.zeros((3, 4), dtype=bool)
        for c in cells:
            m[c] = True
        return m

    cm = CostMap(
        cost=np.full((3, 4), 3, dtype=np.int32),
        road=mask((0, 0), (0, 1), (1, 1), (2, 3)),
        trench=mask((1, 2), (2, 2)),
        obstacle=mask((2, 0)),
        cspace=mask((2, 0), (2, 1), (1, 1)),
    )
    unknown = mask((0, 3), (2, 3), (2, 0))
    x, r, t, o, c, u = (MapClass.CROSS_COUNTRY, MapClass.ROAD, MapClass.TRENCH,
                        MapClass.OBSTACLE, MapClass.CSPACE, MapClass.UNKNOWN)
    assert classes_from_costmap(cm, unknown).tolist() == [
        [r, r, x, u],
        [x, c, t, x],
        [o, c, t, u],
    ]
    assert classes_from_costmap(cm).tolist()[2][3] == r
    assert classes_from_costmap(cm).dtype == np.uint8
