"""The cost map's soft clearance band: exact distances (scipy as the oracle), the costs it adds,
and paths that keep their distance where there is room and still squeeze through a gap."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.ndimage import distance_transform_edt

from augv.core.config import ClearanceConfig, NavConfig
from augv.core.costmap import CostMapParams, build_cost_map, distance_m, near_distance_m
from augv.core.grid import Grid
from augv.core.planner import plan

GRID = Grid.from_config(NavConfig().grid)


@settings(max_examples=200, deadline=None)
@given(hnp.arrays(np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, max_side=60)))
def test_distances_are_exact_euclidean(mask: np.ndarray) -> None:
    d = distance_m(mask, 0.2)
    if not mask.any():
        assert np.isinf(d).all()
        return
    assert np.allclose(d, distance_transform_edt(~mask) * 0.2)


def _params(band_m: float, max_cost: int = 6) -> CostMapParams:
    band = ClearanceConfig(band_m=band_m, max_cost=max_cost)
    cfg = dataclasses.replace(NavConfig(), clearance=band)
    return CostMapParams.from_config(cfg)


def test_band_off_adds_nothing_and_on_adds_the_documented_ramp() -> None:
    obstacles = np.zeros(GRID.shape, np.bool_)
    obstacles[40, 10] = True
    off = build_cost_map(_params(0.0), GRID, obstacles=obstacles)
    assert set(np.unique(off.cost)) == {3, 9999}
    on = build_cost_map(_params(1.0, 6), GRID, obstacles=obstacles)
    assert (on.cspace == off.cspace).all() and (on.cost[on.cspace] == 9999).all()
    # C-space of one cell: 1.8 m (9 cells) to either side, 0.4 m (2 cells) ahead and behind
    assert off.cspace[40, 1:20].all() and not off.cspace[40, 20]
    assert off.cspace[38:43, 10].all() and not off.cspace[43, 10]
    # one cell beyond the grown edge (d = 0.2 m): 3 + round(6 * (1 - 0.2 / 1.0)) = 3 + 5
    assert on.cost[40, 20] == 8 and on.cost[43, 10] == 8
    # two cells (0.4 m): 3 + round(3.6) = 7; four (0.8 m): 3 + round(1.2); five (1.0 m): the end
    assert on.cost[40, 21] == 7 and on.cost[40, 23] == 3 + 1 and on.cost[40, 24] == 3
    assert (on.cost >= off.cost).all()


def _clearance_along(cells: np.ndarray, cspace: np.ndarray) -> float:
    d = distance_m(cspace, GRID.resolution_m)
    return float(d[cells[:, 0], cells[:, 1]].min())


def test_paths_keep_their_distance_where_there_is_room_and_squeeze_where_not() -> None:
    # a wall on the left leaving a wide corridor: the band moves the path off the grown edge
    obstacles = np.zeros(GRID.shape, np.bool_)
    obstacles[10:60, 0:20] = True  # grown to column 28; the straight line runs at column 30
    start, goal = (0, 30), (74, 30)
    grazing = []
    for band in (0.0, 1.5):
        cm = build_cost_map(_params(band), GRID, obstacles=obstacles)
        res = plan(cm.cost, goal=goal, start=start)
        assert res.reachable
        grazing.append(_clearance_along(np.asarray(res.cells), cm.cspace))
    assert grazing[0] <= 0.4 and grazing[1] >= 1.0
    # a gap only just wide enough for the vehicle's reference point: still planned through it
    obstacles = np.zeros(GRID.shape, np.bool_)
    obstacles[35:40, :] = True
    obstacles[35:40, 27:48] = False  # 21 cells open: one cell left after 9 + 1 + 9 cells growth
    cm = build_cost_map(_params(1.5), GRID, obstacles=obstacles)
    assert (~cm.cspace[37]).sum() >= 1
    assert plan(cm.cost, goal=(74, 37), start=(0, 37)).reachable


@settings(max_examples=200, deadline=None)
@given(
    hnp.arrays(np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, max_side=50)),
    st.floats(0.2, 3.0),
)
def test_near_distances_equal_the_full_transform_within_their_reach(
    mask: np.ndarray, reach: float
) -> None:
    full = distance_transform_edt(~mask) * 0.2 if mask.any() else np.full(mask.shape, np.inf)
    near = near_distance_m(mask, 0.2, reach)
    inside = full <= reach + 1e-9
    assert np.allclose(near[inside], full[inside])
    assert np.isinf(near[~inside]).all()
