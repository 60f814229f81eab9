"""Cost map layers: C-space growth against scipy.ndimage, trench width rule, road raster."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.ndimage
import skimage.draw
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.config import CSpaceConfig, NavConfig
from augv.core.costmap import (
    CostMapParams,
    build_cost_map,
    cells_within,
    grow_obstacles,
    rasterise_polyline,
    trench_width,
)
from augv.core.errors import InputError
from augv.core.grid import Grid

CFG = NavConfig()  # the paper's rules: symmetric growth, no clearance band
GRID = Grid.from_config(CFG.grid)
PARAMS = CostMapParams.from_config(CFG)


@settings(max_examples=200, deadline=None)
@given(
    rows=st.integers(1, 40),
    cols=st.integers(1, 40),
    lat=st.integers(0, 12),
    lon=st.integers(0, 12),
    seed=st.integers(0, 2**32 - 1),
    density=st.sampled_from([0.0, 0.01, 0.1, 0.5]),
)
def test_growth_is_the_rectangle_dilation(rows, cols, lat, lon, seed, density) -> None:
    rng = np.random.default_rng(seed)
    obstacle = rng.random((rows, cols)) < density
    ours = grow_obstacles(obstacle, lat, lon)
    structure = np.ones((2 * lon + 1, 2 * lat + 1), dtype=bool)
    oracle = scipy.ndimage.binary_dilation(obstacle, structure=structure)
    np.testing.assert_array_equal(ours, oracle)


# Worked out by hand from the shipped configuration (0.2 m cells, 3.0 m wide vehicle, 0.3 m
# lateral margin, longitudinal 0.4 m + 0.3 s * speed up to 4.0 m), whole cells rounded down:
# lateral 1.5 + 0.3 = 1.8 m = 9 cells; longitudinal per speed below.
LATERAL_CELLS = 9
LONGITUDINAL_CELLS = {
    0.0: 2,  # 0.4 m
    2.0: 5,  # 0.4 + 0.6 = 1.0 m
    5.0: 9,  # 0.4 + 1.5 = 1.9 m: 9.5 cells, rounded down
    10.0: 17,  # 0.4 + 3.0 = 3.4 m
    50.0: 20,  # 15.4 m, capped at 4.0 m
}


@pytest.mark.parametrize(("speed", "lon"), LONGITUDINAL_CELLS.items())
def test_single_obstacle_grows_by_half_width_plus_margin_and_speed(speed: float, lon: int) -> None:
    obstacle = np.zeros(GRID.shape, bool)
    obstacle[40, 37] = True
    cm = build_cost_map(PARAMS, GRID, obstacles=obstacle, speed_mps=speed)
    rows = np.flatnonzero(cm.cspace.any(axis=1))
    cols = np.flatnonzero(cm.cspace.any(axis=0))
    assert (cols.min(), cols.max()) == (37 - LATERAL_CELLS, 37 + LATERAL_CELLS)
    assert (rows.min(), rows.max()) == (40 - lon, 40 + lon)
    # a solid rectangle: 19 columns by 2 * lon + 1 rows (95, 209, 361, 665, 779 cells)
    assert cm.cspace.sum() == {2: 95, 5: 209, 9: 361, 17: 665, 20: 779}[lon]
    assert cm.cspace[40 - lon : 41 + lon, 28:47].all()
    assert np.all(cm.cost[cm.cspace] == 9999)


def test_cells_within_rounds_down_to_whole_cells() -> None:
    assert [cells_within(d, 0.2) for d in (0.0, 0.19, 0.2, 0.39, 1.8, 1.9, 3.4, -1.0)] == [
        0, 0, 1, 1, 9, 9, 17, 0,
    ]


@pytest.mark.parametrize("width_cells", [1, 2, 3, 4, 5, 6, 7, 10])
def test_straight_trench_crossable_only_when_narrow(width_cells: int) -> None:
    trench = np.zeros(GRID.shape, bool)
    trench[30 : 30 + width_cells, :] = True  # across the whole view, axis along y
    cm = build_cost_map(PARAMS, GRID, trench=trench)
    crossable = width_cells * 0.2 <= CFG.vehicle.crossable_trench_width_m + 1e-9
    if crossable:
        assert np.all(cm.cost[trench] == CFG.costs.trench)
        assert not cm.cspace.any()
    else:
        assert np.all(cm.cost[trench] == 9999)
        assert cm.cspace[trench].all()


@pytest.mark.parametrize("width_m", [0.6, 1.0, 1.6, 2.4])
def test_diagonal_trench_width_is_measured_across_its_axis(width_m: float) -> None:
    xs, ys = GRID.cell_centres()
    # a trench along the line x - 10 = y, at 45 degrees to the grid
    dist = np.abs((xs - 10.0) - ys) / math.sqrt(2)
    trench = dist <= width_m / 2
    width = trench_width(trench, 0.2)
    middle = trench & (np.abs(xs - 10.5) < 3)
    measured = np.median(width[middle & (dist < 0.15)])
    assert abs(measured - width_m) <= 0.2 * math.sqrt(2) + 1e-9


def test_trench_crossable_where_narrow_even_if_wide_elsewhere() -> None:
    trench = np.zeros(GRID.shape, bool)
    trench[30:34, :] = True  # 0.8 m: crossable
    trench[30:45, 50:] = True  # 3.0 m wide on the right
    cm = build_cost_map(PARAMS, GRID, trench=trench)
    assert np.all(cm.cost[30:34, :20] == CFG.costs.trench)
    assert np.all(cm.cost[30:45, 55:] == 9999)


def test_road_raster_covers_the_line_cells() -> None:
    a, b = np.array([3.1, 6.0]), np.array([17.9, -5.0])
    mask = rasterise_polyline(np.array([a, b]), GRID)
    ra, ca = GRID.cell_of(*a)
    rb, cb = GRID.cell_of(*b)
    rr, cc = skimage.draw.line(ra, ca, rb, cb)
    # the exact crossing set contains an 8-connected line between the same end cells
    assert mask[rr, cc].mean() > 0.9
    assert mask[ra, ca] and mask[rb, cb]
    # and nothing far from the segment
    xs, ys = GRID.cell_centres()
    ab = b - a
    t = np.clip(((xs - a[0]) * ab[0] + (ys - a[1]) * ab[1]) / (ab @ ab), 0, 1)
    d = np.hypot(xs - (a[0] + t * ab[0]), ys - (a[1] + t * ab[1]))
    assert np.all(d[mask] <= 0.2 * math.sqrt(2) / 2 + 1e-9)


def test_road_cost_and_precedence() -> None:
    road = [np.array([[0.0, 0.0], [20.0, 0.0]])]
    trench = np.zeros(GRID.shape, bool)
    trench[20:22, :] = True
    obstacle = np.zeros(GRID.shape, bool)
    obstacle[60, 37] = True
    cm = build_cost_map(PARAMS, GRID, obstacles=obstacle, trench=trench, roads=road)
    col = GRID.cell_of(10.0, 0.0)[1]
    assert cm.cost[5, col] == CFG.costs.road
    assert cm.cost[20, col] == CFG.costs.trench  # a trench cuts the road
    assert cm.cost[60, col] == 9999  # an obstacle beats both
    assert cm.cost[5, 0] == CFG.costs.cross_country


def test_road_points_outside_grid_and_nan_are_ignored() -> None:
    mask = rasterise_polyline(np.array([[-50.0, 0.0], [np.nan, 1.0], [-40.0, 0.0]]), GRID)
    assert not mask.any()
    wide = rasterise_polyline(np.array([[0.0, 0.0], [30.0, 0.0]]), GRID, half_width_m=1.0)
    cols = np.flatnonzero(wide.any(axis=0))
    assert len(cols) == 11  # column 37 is centred on y = 0; five centres each side within 1 m


def test_terrain_classes_map_to_table_costs() -> None:
    from augv.core.costmap import Terrain

    terrain = np.full(GRID.shape, Terrain.CROSS_COUNTRY, dtype=np.uint8)
    terrain[:, 30:45] = Terrain.ROAD
    terrain[20:22, :] = Terrain.TRENCH  # 0.4 m: crossable
    terrain[60, 5] = Terrain.OBSTACLE
    cm = build_cost_map(PARAMS, GRID, terrain=terrain)
    assert cm.cost[5, 37] == CFG.costs.road
    assert cm.cost[5, 10] == CFG.costs.cross_country
    assert cm.cost[21, 10] == CFG.costs.trench and cm.cost[21, 37] == CFG.costs.trench
    assert cm.cost[60, 5] == 9999 and cm.cspace[60, 14] and not cm.cspace[60, 15]
    with pytest.raises(InputError, match="terrain classes"):
        build_cost_map(PARAMS, GRID, terrain=np.full(GRID.shape, 7))


def test_impassable_base_cells_are_grown_and_not_paved_by_a_road() -> None:
    base = np.full(GRID.shape, CFG.costs.cross_country, dtype=np.int32)
    base[40, 20] = 20000  # impassable by its cost
    road = [np.array([[3.0, GRID.cell_centre(40, 20)[1]], [18.0, GRID.cell_centre(40, 20)[1]]])]
    cm = build_cost_map(PARAMS, GRID, base=base, roads=road)
    assert cm.cost[40, 20] == 9999, "a road does not make an impassable cell passable"
    assert cm.cspace[40, 20 + 9] and not cm.cspace[40, 20 + 10], "grown like an obstacle"
    with pytest.raises(InputError, match=">= 1"):
        build_cost_map(PARAMS, GRID, base=np.zeros(GRID.shape, dtype=np.int32))


def test_with_body_behind_obstacles_grow_beyond_themselves_by_the_vehicle_length() -> None:
    cfg = dataclasses.replace(CFG, cspace=CSpaceConfig(body_behind=True))
    params = CostMapParams.from_config(cfg)
    obstacle = np.zeros(GRID.shape, bool)
    obstacle[20, 37] = True
    cm = build_cost_map(params, GRID, obstacles=obstacle, speed_mps=0.0)
    rows = np.flatnonzero(cm.cspace.any(axis=1))
    # 0.4 m (2 cells) ahead of it; beyond it 2 cells and the 5 m body (25 cells): rows 18..47
    assert (rows.min(), rows.max()) == (18, 47)
    assert cm.cspace.sum() == 19 * 30
