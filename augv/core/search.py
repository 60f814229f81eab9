"""Finding the way through: a bounded search along an obstacle that blocks the planning window.

The planning window (``[grid]``, 15 m by 15 m) is narrower than the error of the position
estimate may be: a fence across the route fills it, and the gate the route passes through lies
outside it. The local goal then sits on the near side of the fence, and the vehicle drives up
to it and stops with ``NO_PATH``. This module steers the frame's local target along the
obstacle, first to one side and then to the other, until the window shows a way on towards the
route, and gives up with ``STOP BLOCKED`` after a bounded search. Pure: time is passed in.

**Blocked.** The route's target (the look-ahead point's bearing where it leaves the view) is
*blocked* in a frame when there is no goal, or when the goal lies more than ``blocked_m``
farther from the target than the window's own nearest point to it: no reachable cell of the
window makes progress towards the route (a gap within the window gives a goal near the target).

**Start.** Blocked for ``blocked_s`` without a break starts a search. The obstacle's line is
the principal axis of the obstacle cells of the window (odometry frame; with fewer than
:data:`MIN_CELLS` of them, or a round blob, the line across the target's bearing through the
goal). The first side is the one the laser memory shows more promising: along the line, out to
``memory_m`` each way, the share of points without an obstacle mark in the fusion's rolling
memory (:mod:`augv.core.fusion`: 256 x 256 cells of 0.2 m around the vehicle, marks kept
``[fusion] memory_s``, 20 s); it reaches past the window, so the fence seen from afar tells where
it ends or opens. Shares within ``prefer_margin`` of each other: the side towards the route's
look-ahead point along the line (the side nearer the route's line).

**Search.** The local target is the point ``standoff_m`` off the obstacle's line on the
vehicle's side, ``lead_m`` ahead of the vehicle's foot on the line in the side's direction; the
frame takes its goal as for any target. The search ends, found, when the route's target has not
been blocked for ``clear_s`` (the goal makes progress again: the way through is in the window).
A side is done when the vehicle's foot has gone ``side_m`` from where the search began, or when
it has not advanced ``stall_m`` along the side for ``stall_s`` (a corner, a cul-de-sac); then
the other side, counted from the same start. Both sides done, or ``total_s`` since the start:
**give up**: ``STOP BLOCKED``, kept until the route's target is not blocked for ``clear_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from augv.core import mdt
from augv.core.config import spec
from augv.core.costmap import Terrain, near_distance_m
from augv.core.fusion import FusionState, sample_grid
from augv.core.grid import Grid
from augv.core.log import get_logger
from augv.core.planner import Planner

log = get_logger(__name__)

MIN_CELLS = 10  # obstacle cells of the window below which no line is fitted
ELONGATION = 3.0  # the axes' spread ratio below which the obstacle has no direction


@dataclass(frozen=True)
class SearchConfig:
    """``[search]``: when the window is blocked towards the route, and how far and how long the
    way through is searched for along the obstacle (see :mod:`augv.core.search`)."""

    # off by default: on, the scenario suite's loop-1km no longer reaches every waypoint
    enabled: bool = field(default=False, metadata=spec(doc="search along a blocking obstacle"))
    blocked_m: float = field(
        default=3.0,
        metadata=spec(min=0.5, max=50.0, doc="goal this much farther from the target: blocked"),
    )
    blocked_s: float = field(
        default=0.3, metadata=spec(min=0.0, max=60.0, doc="blocked this long: a search starts")
    )
    clear_s: float = field(
        default=0.5, metadata=spec(min=0.0, max=60.0, doc="not blocked this long: way found")
    )
    standoff_m: float = field(
        default=4.5, metadata=spec(min=0.5, max=20.0, doc="the target's distance off the line")
    )
    lead_m: float = field(
        default=10.0, metadata=spec(min=1.0, max=50.0, doc="the target ahead along the line")
    )
    side_m: float = field(
        default=40.0, metadata=spec(min=1.0, max=500.0, doc="searched distance per side")
    )
    stall_m: float = field(
        default=1.0, metadata=spec(min=0.1, max=20.0, doc="advance along a side that counts")
    )
    stall_s: float = field(
        default=6.0, metadata=spec(min=0.5, max=600.0, doc="no such advance this long: side done")
    )
    total_s: float = field(
        default=120.0, metadata=spec(min=1.0, max=3600.0, doc="search time before giving up")
    )
    memory_m: float = field(
        default=20.0, metadata=spec(min=0.0, max=100.0, doc="memory consulted along each side")
    )
    far_m: float = field(
        default=23.0,
        metadata=spec(min=5.0, max=200.0, doc="the far window's reach ahead (laser memory)"),
    )
    far_half_width_m: float = field(
        default=20.0, metadata=spec(min=1.0, max=100.0, doc="the far window's half width")
    )
    far_clearance_m: float = field(
        default=1.8,
        metadata=spec(min=0.0, max=10.0, doc="far cells this near an obstacle are impassable"),
    )
    prefer_margin: float = field(
        default=0.1,
        metadata=spec(min=0.0, max=1.0, doc="memory shares this close: the route's side first"),
    )


IDLE, SEARCHING, GAVE_UP = "idle", "searching", "gave_up"


@dataclass(frozen=True)
class SearchState:
    """What one frame's search hands the next (odometry frame, metres)."""

    phase: str = IDLE
    blocked_since_s: float | None = None  # the route's target blocked since (None: it is not)
    clear_since_s: float | None = None  # not blocked since, while searching or given up
    started_s: float = 0.0
    origin: tuple[float, float] = (0.0, 0.0)  # a point of the obstacle's line
    axis: tuple[float, float] = (1.0, 0.0)  # unit, along the line
    normal: tuple[float, float] = (0.0, 1.0)  # unit, from the line towards the vehicle's side
    start_s: float = 0.0  # the vehicle's foot on the line when the search began
    side: int = 1  # +1: along ``axis``, -1: against it
    sides_done: int = 0
    side_best_m: float = 0.0  # the farthest the foot got along this side
    side_best_s: float = 0.0  # when it last advanced by stall_m
    searched_m: tuple[float, float] = (0.0, 0.0)  # by first and second side
    why: str = ""


@dataclass(frozen=True)
class SearchOutput:
    target_xy: tuple[float, float] | None  # the local target instead of the route's (vehicle)
    stop: bool  # STOP BLOCKED
    why: str


class FarWindow:
    """The far window: the laser memory ahead of the vehicle, past the planning window, out to
    ``far_m`` (a disc: the memory holds at least that far in any heading) and ``far_half_width_m``
    to each side. The memory is sampled at its own 0.2 m (a thin fence is one cell) and pooled
    2 x 2 into cells of twice that (an obstacle anywhere in a cell blocks it), and every cell
    within ``far_clearance_m`` of an obstacle is impassable (a simple C-space: half the
    vehicle's width and the margin). Scratch buffers, no state between frames."""

    def __init__(self, cfg: SearchConfig, x_min_m: float, memory_res_m: float) -> None:
        fine = memory_res_m
        rows = max(1, math.ceil((cfg.far_m - x_min_m) / (2 * fine) - 1e-9))
        cols = max(1, 2 * math.ceil(cfg.far_half_width_m / (2 * fine) - 1e-9))
        self.fine = Grid(2 * rows, 2 * cols, fine, x_min_m, cols * fine)
        self.grid = Grid(rows, cols, 2 * fine, x_min_m, cols * fine)
        self.planner = Planner(self.grid.shape, impassable=9999)
        self.start = self.grid.cell_of(x_min_m + fine, 0.0)
        self.clearance_m = cfg.far_clearance_m
        self.reach_m = cfg.far_m
        self.cost = np.full(self.grid.shape, 3, dtype=np.int32)
        xs, ys = self.grid.cell_centres()
        self.centres = (xs, ys)
        self.outside = np.hypot(xs, ys) > cfg.far_m

    def deficiency(self, fusion: FusionState, bearing_rad: float
                   ) -> tuple[tuple[float, float] | None, float]:
        """The reachable cell nearest the point ``far_m`` out at ``bearing_rad`` (vehicle
        frame, metres; None: none), and how much farther from that point it is than the
        window's nearest cell: the far window's counterpart of :func:`window_blocked`."""
        grid = self.grid
        tx, ty = self.reach_m * math.cos(bearing_rad), self.reach_m * math.sin(bearing_rad)
        fine = sample_grid(fusion, self.fine) == Terrain.OBSTACLE
        obstacle = fine.reshape(grid.rows, 2, grid.cols, 2).any(axis=(1, 3))
        cost = self.cost
        cost.fill(3)
        if obstacle.any():
            near = near_distance_m(obstacle, grid.resolution_m, self.clearance_m)
            cost[near <= self.clearance_m] = 9999
        cost[self.outside] = 9999
        xs, ys = self.centres
        d = np.hypot(xs - tx, ys - ty)
        best = float(np.min(np.where(self.outside, np.inf, d)))
        if self.start is None or cost[self.start] >= 9999:
            return None, math.inf
        self.planner.solve(cost, self.start)
        values = self.planner.padded_values()[1:-1, 1:-1]
        d[(values >= mdt.INF) | (cost >= 9999)] = np.inf
        k = int(np.argmin(d))
        if not math.isfinite(d.flat[k]):
            return None, math.inf
        r, c = divmod(k, grid.cols)
        return grid.cell_centre(r, c), float(d.flat[k]) - best


def window_blocked(
    goal_xy: tuple[float, float] | None, target_xy: tuple[float, float], grid: Grid,
    blocked_m: float,
) -> bool:
    """No goal, or a goal ``blocked_m`` farther from the target than the window's nearest point
    to it (see the module docstring)."""
    if goal_xy is None:
        return True
    tx, ty = target_xy
    nx = min(max(tx, grid.x_min_m), grid.x_max_m)
    ny = min(max(ty, grid.y_min_m), grid.y_max_m)
    best = math.hypot(tx - nx, ty - ny)
    return math.hypot(goal_xy[0] - tx, goal_xy[1] - ty) - best > blocked_m


def memory_obstacles(fusion: FusionState, xy: np.ndarray) -> np.ndarray:
    """Whether each (N, 2) odometry point lies in a cell of the laser memory with a live
    obstacle mark (a point outside the memory's window: False)."""
    n = fusion.obstacle_time.shape[0]
    if fusion.time_s is None or len(xy) == 0:
        return np.zeros(len(xy), dtype=bool)
    res = fusion.resolution_m
    cx = np.floor((xy[:, 0] - fusion.lattice_x_m) / res).astype(np.int64)
    cy = np.floor((xy[:, 1] - fusion.lattice_y_m) / res).astype(np.int64)
    inside = ((cx >= fusion.window_x0) & (cx < fusion.window_x0 + n)
              & (cy >= fusion.window_y0) & (cy < fusion.window_y0 + n))
    out = np.zeros(len(xy), dtype=bool)
    horizon = fusion.time_s - fusion.memory_s
    out[inside] = fusion.obstacle_time[cx[inside] & (n - 1), cy[inside] & (n - 1)] >= horizon
    return out


def _free_share(fusion: FusionState, origin: np.ndarray, axis: np.ndarray, normal: np.ndarray,
                s0: float, sign: int, length_m: float) -> float:
    """The share of points along the line (a band of three points across it, 0.4 m apart)
    from ``s0`` out to ``length_m`` in direction ``sign`` that hold no obstacle mark."""
    if length_m <= 0:
        return 1.0
    step = fusion.resolution_m
    s = s0 + sign * np.arange(step, length_m + 1e-9, step)
    pts = [origin + np.outer(s, axis) + k * np.outer(np.ones_like(s), normal)
           for k in (-0.4, 0.0, 0.4)]
    hit = np.zeros(len(s), dtype=bool)
    for p in pts:
        hit |= memory_obstacles(fusion, p)
    return float(np.mean(~hit))


def _line(
    obstacle_xy: np.ndarray, vehicle: np.ndarray, goal: np.ndarray, bearing: float
) -> tuple[np.ndarray, np.ndarray]:
    """A point of the obstacle's line and its unit direction (odometry frame)."""
    if len(obstacle_xy) >= MIN_CELLS:
        centre = obstacle_xy.mean(axis=0)
        cov = np.cov((obstacle_xy - centre).T)
        vals, vecs = np.linalg.eigh(cov)
        if vals[1] > ELONGATION * max(vals[0], 1e-9):
            return centre, vecs[:, 1] / np.linalg.norm(vecs[:, 1])
    del vehicle
    return goal, np.array([-math.sin(bearing), math.cos(bearing)])


def search_step(
    state: SearchState,
    cfg: SearchConfig,
    *,
    now_s: float,
    blocked: bool,
    vehicle_odom: tuple[float, float, float],
    lookahead_odom: tuple[float, float],
    goal_odom: tuple[float, float] | None,
    obstacle_odom: np.ndarray,
    fusion: FusionState,
) -> tuple[SearchState, SearchOutput]:
    """One frame of the search (see the module docstring). ``blocked``: this frame's verdict on
    the route's target (:func:`window_blocked`); ``vehicle_odom``: x, y, yaw of the vehicle;
    ``lookahead_odom``: the route's look-ahead point; ``goal_odom``: the goal the route's target
    gave (None: none); ``obstacle_odom``: (N, 2) the window's obstacle cells."""
    none = SearchOutput(None, False, "")
    if not cfg.enabled:
        return SearchState(), none
    since = state.blocked_since_s if blocked else None
    if blocked and since is None:
        since = now_s
    clear = None if blocked else (state.clear_since_s if state.clear_since_s is not None
                                  else now_s)
    st = replace(state, blocked_since_s=since, clear_since_s=clear)
    vx, vy, yaw = vehicle_odom
    v = np.array([vx, vy])
    if st.phase != IDLE and clear is not None and now_s - clear >= cfg.clear_s - 1e-9:
        log.info("search_found", t_s=now_s, phase=st.phase, side=st.side,
                 sides_done=st.sides_done)
        return SearchState(), none  # the window shows a way on: found (or freed)
    if st.phase == GAVE_UP:
        return st, SearchOutput(None, True, st.why)
    if st.phase == IDLE:
        if since is None or now_s - since < cfg.blocked_s - 1e-9:
            return st, none
        st = _start(st, cfg, now_s, v, yaw, lookahead_odom, goal_odom, obstacle_odom, fusion)
        log.info("search_start", t_s=now_s, side=st.side, origin=st.origin, axis=st.axis,
                 normal=st.normal)
    origin, axis, normal = (np.array(st.origin), np.array(st.axis), np.array(st.normal))
    foot = float((v - origin) @ axis)
    along = st.side * (foot - st.start_s)  # how far this side has been searched
    if along >= st.side_best_m + cfg.stall_m:
        st = replace(st, side_best_m=along, side_best_s=now_s)
    done = ""
    if along >= cfg.side_m:
        done = f"{cfg.side_m:g} m searched"
    elif now_s - st.side_best_s >= cfg.stall_s:
        done = f"no way on for {cfg.stall_s:g} s"
    if done:
        searched = list(st.searched_m)
        searched[st.sides_done] = max(0.0, along)
        if st.sides_done == 0:
            st = replace(st, side=-st.side, sides_done=1, side_best_m=-along,
                         side_best_s=now_s, searched_m=(searched[0], 0.0),
                         why=f"first side: {done}")
            log.info("search_other_side", t_s=now_s, why=st.why, searched_m=searched[0])
        else:
            why = (f"no way through: {st.why}; second side: {done} "
                   f"(searched {searched[0]:.1f} m and {searched[1]:.1f} m)")
            log.warning("search_gave_up", t_s=now_s, why=why)
            return replace(st, phase=GAVE_UP, searched_m=(searched[0], searched[1]), why=why), \
                SearchOutput(None, True, why)
    if now_s - st.started_s >= cfg.total_s:
        why = f"no way through within {cfg.total_s:g} s of searching"
        log.warning("search_gave_up", t_s=now_s, why=why)
        return replace(st, phase=GAVE_UP, why=why), SearchOutput(None, True, why)
    point = origin + axis * (foot + st.side * cfg.lead_m) + normal * cfg.standoff_m
    dx, dy = point[0] - vx, point[1] - vy
    c, s = math.cos(yaw), math.sin(yaw)
    target = (c * dx + s * dy, -s * dx + c * dy)
    return st, SearchOutput((float(target[0]), float(target[1])), False, "")


def _start(
    st: SearchState, cfg: SearchConfig, now_s: float, v: np.ndarray, yaw: float,
    lookahead: tuple[float, float], goal: tuple[float, float] | None, obstacles: np.ndarray,
    fusion: FusionState,
) -> SearchState:
    look = np.array(lookahead)
    bearing = math.atan2(look[1] - v[1], look[0] - v[0])
    g = np.array(goal) if goal is not None else v + 5.0 * np.array([math.cos(yaw),
                                                                      math.sin(yaw)])
    origin, axis = _line(obstacles, v, g, bearing)
    normal = np.array([-axis[1], axis[0]])
    if (v - origin) @ normal < 0:
        normal = -normal
    foot = float((v - origin) @ axis)
    on_line = origin + axis * foot
    shares = [_free_share(fusion, on_line, axis, normal, 0.0, sign, cfg.memory_m)
              for sign in (1, -1)]
    if abs(shares[0] - shares[1]) > cfg.prefer_margin:
        side = 1 if shares[0] > shares[1] else -1
    else:
        side = 1 if (look - v) @ axis >= 0 else -1
    return replace(
        st, phase=SEARCHING, started_s=now_s, origin=(float(origin[0]), float(origin[1])),
        axis=(float(axis[0]), float(axis[1])), normal=(float(normal[0]), float(normal[1])),
        start_s=foot, side=side, sides_done=0, side_best_m=0.0, side_best_s=now_s,
        searched_m=(0.0, 0.0), why="",
    )
