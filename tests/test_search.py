"""The search along a blocking obstacle (augv.core.search) on synthetic grids and a point
vehicle: a wall across the window with a gap outside it on one side is found; without a gap the
search gives up with STOP BLOCKED within its bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.core.fusion import FusionConfig, new_fusion_state
from augv.core.grid import Grid
from augv.core.guidance import select_goal, start_cell, view_exit
from augv.core.planner import Planner
from augv.core.search import (
    GAVE_UP,
    IDLE,
    SEARCHING,
    SearchConfig,
    SearchState,
    search_step,
    window_blocked,
)

GRID = Grid(75, 75, 0.2, 3.0, 7.5)
CFG = SearchConfig(enabled=True, blocked_s=0.3, clear_s=0.3, side_m=30.0, stall_s=4.0, total_s=60.0)
WALL_X = 12.0  # a wall across y at x = 12 m (odometry frame), the vehicle heading +x


def _goal(cost: np.ndarray) -> tuple[float, float] | None:
    start = start_cell(GRID)
    assert start is not None
    goal = select_goal(Planner(GRID.shape, impassable=9999), cost, start, view_exit(GRID, 0.0),
                       GRID)
    return None if goal is None else GRID.cell_centre(*goal)


def test_a_wall_across_the_window_blocks_and_a_gap_within_it_does_not() -> None:
    xs, ys = GRID.cell_centres()
    cost = np.full(GRID.shape, 3, dtype=np.int32)
    cost[(xs > 11.0) & (xs < 12.0)] = 9999  # across the whole window
    target = view_exit(GRID, 0.0)
    assert window_blocked(_goal(cost), target, GRID, CFG.blocked_m)
    cost[(xs > 11.0) & (xs < 12.0) & (np.abs(ys - 4.0) < 1.5)] = 3  # a gap inside the window
    assert not window_blocked(_goal(cost), target, GRID, CFG.blocked_m)
    assert window_blocked(None, target, GRID, CFG.blocked_m)  # no goal at all


def _drive(gap_y: float | None, steps: int = 2000) -> tuple[list[SearchState], list[bool]]:
    """A point vehicle 8 m before the wall, moving 0.3 m a frame (0.1 s) towards the search's
    target (or straight on), blocked while no gap lies within 7.5 m to its side."""
    fusion = new_fusion_state(FusionConfig())
    x, y, yaw = 0.0, 0.0, 0.0
    wall = np.array([[WALL_X, v] for v in np.arange(-7.4, 7.5, 0.2)])
    state = SearchState()
    states, stops = [], []
    for k in range(steps):
        t = 0.1 * k
        blocked = gap_y is None or abs(gap_y - y) > 7.5
        obstacles = wall + np.array([0.0, y])
        state, out = search_step(
            state, CFG, now_s=t, blocked=blocked, vehicle_odom=(x, y, yaw),
            lookahead_odom=(x + 30.0, 0.0), goal_odom=(WALL_X - 2.0, y),
            obstacle_odom=obstacles, fusion=fusion,
        )
        states.append(state)
        stops.append(out.stop)
        if out.target_xy is not None:
            tx, ty = out.target_xy
            yaw += math.atan2(ty, tx) * 0.3  # turn towards it, no faster than that
        if out.stop:
            continue
        nx = x + 0.3 * math.cos(yaw)
        x, y = min(nx, WALL_X - 2.0), y + 0.3 * math.sin(yaw)  # the wall holds it back
        if state.phase == IDLE and not blocked and k > 0 and states[-2].phase == SEARCHING:
            break
    return states, stops


@pytest.mark.parametrize("gap_y", [20.0, -20.0])
def test_the_search_finds_a_gap_outside_the_window_on_either_side(gap_y: float) -> None:
    states, stops = _drive(gap_y)
    phases = [s.phase for s in states]
    assert SEARCHING in phases
    first = phases.index(SEARCHING)
    assert phases[-1] == IDLE and first < len(phases) - 1  # found: back to the route
    assert not any(stops)
    assert GAVE_UP not in phases


def test_without_a_gap_the_search_ends_in_stop_blocked_within_its_bounds() -> None:
    states, stops = _drive(None, steps=1500)
    phases = [s.phase for s in states]
    assert GAVE_UP in phases
    k = phases.index(GAVE_UP)
    first = phases.index(SEARCHING)
    # both sides: each at most side_m at 3 m/s, or stall_s without advance; never past total_s
    assert (k - first) * 0.1 <= CFG.total_s + 1e-6
    assert all(stops[k:])  # and it stays stopped
    assert "no way through" in states[k].why
    assert states[k].sides_done == 1


def test_the_search_section_is_strict() -> None:
    with pytest.raises(ConfigError, match="side_m"):
        load_section(SearchConfig, {"side_m": -1.0}, "augv.toml [search]")
    with pytest.raises(ConfigError, match="sidem"):
        load_section(SearchConfig, {"sidem": 3.0}, "augv.toml [search]")
