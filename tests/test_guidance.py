"""Local goal, pure pursuit and speed, on cost maps whose answers are worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from augv.core.config import NavConfig
from augv.core.costmap import CostMapParams, build_cost_map
from augv.core.grid import Grid
from augv.core.guidance import (
    GuidanceConfig,
    choose_speed,
    leave_margin,
    pursue,
    select_goal,
    start_cell,
)
from augv.core.planner import Planner

CFG = NavConfig()
GRID = Grid.from_config(CFG.grid)
PARAMS = CostMapParams.from_config(CFG)


def _reach() -> Planner:
    return Planner(GRID.shape, diagonal="1.4")


def test_start_cell_is_straight_ahead_at_the_near_edge() -> None:
    assert start_cell(GRID) == (0, 37)  # x = 3.1 m, y = 0: the middle column of 75


def test_goal_is_the_target_cell_when_it_is_reachable() -> None:
    cm = build_cost_map(PARAMS, GRID)
    # 10 m ahead, 2 m left: x 10 -> row (10 - 3) / 0.2 = 35; y 2 -> column (7.5 - 2) / 0.2 = 27.5
    goal = select_goal(_reach(), cm.cost, (0, 37), (10.05, 2.05), GRID)
    assert goal == (35, 27)


def test_a_target_beyond_the_view_gives_the_nearest_edge_cell() -> None:
    cm = build_cost_map(PARAMS, GRID)
    goal = select_goal(_reach(), cm.cost, (0, 37), (100.0, 0.0), GRID)
    assert goal == (74, 37)
    behind_left = select_goal(_reach(), cm.cost, (0, 37), (-20.0, 30.0), GRID)
    assert behind_left == (0, 0)


def test_a_target_behind_a_wall_gives_a_reachable_goal_on_the_near_side() -> None:
    obstacles = np.zeros(GRID.shape, np.bool_)
    obstacles[40:45, :] = True  # a wall across the whole view
    cm = build_cost_map(PARAMS, GRID, obstacles=obstacles)
    goal = select_goal(_reach(), cm.cost, (0, 37), (16.0, 0.0), GRID)
    assert goal is not None
    # the wall grows 2 cells ahead and behind: row 37 is the last free row before it
    assert goal == (37, 37) and not cm.cspace[goal]
    blocked = cm.cost.copy()
    blocked[0, 37] = 9999
    assert select_goal(_reach(), blocked, (0, 37), (16.0, 0.0), GRID) is None


def test_pursuit_heading_is_the_bearing_of_the_lookahead_cell() -> None:
    path = np.array([(r, 37 - r // 2) for r in range(60)])  # drifting left
    cfg = GuidanceConfig(lookahead_m=5.0, lookahead_gain_s=0.0)
    heading, cell, dist = pursue(path, GRID, 0.0, cfg)
    x, y = GRID.cell_centre(*cell)
    assert dist >= 5.0 and math.hypot(x, y) == pytest.approx(dist)
    assert heading == pytest.approx(math.degrees(math.atan2(y, x))) and heading > 0
    # the cell before it is nearer than the look-ahead distance
    k = [tuple(p) for p in path].index(cell)
    assert math.hypot(*GRID.cell_centre(*path[k - 1])) < 5.0
    *_, far = pursue(path, GRID, 4.0, GuidanceConfig(lookahead_m=5.0, lookahead_gain_s=1.0))
    assert far >= 9.0
    short = np.array([(0, 37), (1, 37)])
    assert pursue(short, GRID, 0.0, cfg)[1] == (1, 37)  # shorter than the look-ahead: its end


def test_speed_by_terrain_clearance_turn_and_ramp() -> None:
    straight = np.array([(r, 37) for r in range(75)])
    cfg = GuidanceConfig(accel_mps2=100.0, close_m=0.0)
    road = [np.array([[0.0, 0.0], [20.0, 0.0]])]
    cm = build_cost_map(PARAMS, GRID, roads=road)
    v, limits = choose_speed(straight, cm, GRID, 0.0, 5.0, 0.0, 0.1, 5.0, cfg)
    assert v == cfg.road_speed_mps and limits["terrain"] == cfg.road_speed_mps
    cm = build_cost_map(PARAMS, GRID)
    v, _ = choose_speed(straight, cm, GRID, 0.0, 5.0, 0.0, 0.1, 5.0, cfg)
    assert v == cfg.cross_country_speed_mps
    trench = np.zeros(GRID.shape, np.bool_)
    trench[10:13, 30:45] = True  # 0.6 m wide: crossable, in the first 6 m of the path
    cm = build_cost_map(PARAMS, GRID, trench=trench)
    v, _ = choose_speed(straight, cm, GRID, 0.0, 5.0, 0.0, 0.1, 5.0, cfg)
    assert v == cfg.trench_speed_mps
    # turning hard: the turn cap and the curvature limit sqrt(1.5 / (2 sin 60 / 5))
    v, limits = choose_speed(straight, cm, GRID, 60.0, 5.0, 0.0, 0.1, 5.0, cfg)
    assert limits["curvature"] == pytest.approx(math.sqrt(1.5 / (2 * math.sin(math.pi / 3) / 5)))
    assert v == cfg.turn_speed_mps
    # the ramp: from 2 m/s at 1 m/s^2 over 0.1 s
    v, limits = choose_speed(straight, build_cost_map(PARAMS, GRID), GRID, 0.0, 5.0, 2.0, 0.1,
                             5.0, GuidanceConfig())
    assert v == pytest.approx(2.1) and limits["accel"] == pytest.approx(2.1)
    # an estimate lost in the GPS noise: capped
    v, limits = choose_speed(straight, build_cost_map(PARAMS, GRID), GRID, 0.0, 5.0, 8.0, 0.1,
                             math.inf, cfg)
    assert v == cfg.uncertain_speed_mps


def test_speed_falls_near_the_grown_obstacles() -> None:
    obstacles = np.zeros(GRID.shape, np.bool_)
    obstacles[20:25, 20:27] = True  # grown to column 35: one cell (0.2 m) beside the path
    cm = build_cost_map(PARAMS, GRID, obstacles=obstacles)
    straight = np.array([(r, 37) for r in range(75)])
    cfg = GuidanceConfig(accel_mps2=100.0, close_m=1.0, close_speed_mps=2.0, max_speed_mps=8.0)
    v, limits = choose_speed(straight, cm, GRID, 0.0, 5.0, 0.0, 0.1, 5.0, cfg)
    d = 0.4  # column 37 to 35: two cells
    assert limits["clearance"] == pytest.approx(2.0 + d / 1.0 * 6.0)
    assert v == pytest.approx(min(limits["clearance"], cfg.cross_country_speed_mps))


def _wall_left(last_col: int) -> np.ndarray:
    obstacles = np.zeros(GRID.shape, np.bool_)
    obstacles[:, : last_col + 1] = True  # a wall along the left of the whole view
    return obstacles


def test_a_start_one_cell_inside_the_margin_leaves_it_by_the_shortest_way() -> None:
    # half the width 1.5 m + the 0.3 m margin = 9 cells of growth: a wall to column 28 grows
    # to column 37, the start's; the body (1.5 m from the centre line) is still 1.6 m clear
    cm = build_cost_map(PARAMS, GRID, obstacles=_wall_left(28))
    assert cm.cspace[0, 37] and not cm.cspace[0, 38]
    assert select_goal(_reach(), cm.cost, (0, 37), (16.0, 0.0), GRID) is None  # stuck
    cost = leave_margin(cm.cost, cm.cspace, cm.obstacle, (0, 37), GRID, 0.3, 9999)
    assert cost is not None and cost is not cm.cost
    assert cost[0, 37] == 9998 and (cost[:, 38:] == cm.cost[:, 38:]).all()
    assert (cost[:, :36] == 9999).all()  # nothing deeper than the margin is relieved
    goal = select_goal(_reach(), cost, (0, 37), (16.0, 0.0), GRID)
    assert goal is not None and not cm.cspace[goal]
    planner = Planner(GRID.shape, diagonal="1.4")
    assert planner.solve(cost, goal, (0, 37)) < planner.unreachable
    path = planner.last_path()
    # out of the C-space at the first step, and never back into it
    assert tuple(path[0]) == (0, 37) and not cm.cspace[tuple(path[1])]
    assert not any(cm.cspace[tuple(c)] for c in path[1:])


def test_deeper_inside_or_on_an_obstacle_there_is_no_way_out() -> None:
    cm = build_cost_map(PARAMS, GRID, obstacles=_wall_left(30))  # 3 cells deep: past 0.3 m
    cost = leave_margin(cm.cost, cm.cspace, cm.obstacle, (0, 37), GRID, 0.3, 9999)
    assert cost is not None  # the cells within 0.3 m are relieved, but lead nowhere free
    goal = select_goal(_reach(), cost, (0, 37), (16.0, 0.0), GRID)
    assert goal is None or cm.cspace[goal]  # the frame takes a goal in C-space as none
    on_it = build_cost_map(PARAMS, GRID, obstacles=_wall_left(37))
    assert leave_margin(on_it.cost, on_it.cspace, on_it.obstacle, (0, 37), GRID, 0.3,
                        9999) is None
    free = build_cost_map(PARAMS, GRID)
    assert leave_margin(free.cost, free.cspace, free.obstacle, (0, 37), GRID, 0.3, 9999) is None
