"""From a target in the vehicle frame to a path, a desired heading and a desired speed.

Three pure steps of the navigation frame, in the vehicle frame (x forward, y left, metres,
origin at the front axle centre):

1. **Local goal** (paper §2.5, made safe): the paper takes the point of the local view nearest
   the global target. Here it is a *reachable* cell near the target: a distance pass from the
   start cell (the MDT field V rooted at the start) marks every cell the vehicle can reach this
   frame, and among them the one with the least ``d + goal_cost_weight * v`` wins, d being the
   distance of its centre from the target and v its V in metres of cross-country driving (off
   by default: a weight on the path's cost favours the near side of an obstacle over the way
   round it). So a target behind a wall gives a goal on the near side of the wall that a path
   reaches, not a goal the planner cannot serve. Exact ties go to the first cell in row-major
   order.

   *Hysteresis.* Round a symmetric obstacle two goals, or two ways to one goal, are about
   equally good; chosen afresh each frame they alternate, and the vehicle, steering left and
   right in turn, drives straight into the obstacle. So the last frame's goal, carried to this
   frame by dead reckoning, holds its place while it is still reachable: cells within
   ``goal_hold_radius_m`` of it score ``goal_hold_m`` less. And while the goal is held and the
   last path is still free, the path keeps to its side: every passable cell farther than
   ``path_hold_radius_m`` from the last path costs ``path_hold_cost`` more (:func:`hold_path`).
   When an obstacle appears on the last path, or the goal moves, the new path is planned
   without the hold, so it turns away as early as it likes rather than hugging the old line.
2. **Heading** by pure pursuit on the planned path: the look-ahead point is the first path cell
   whose centre is at least ``lookahead_m + lookahead_gain_s * speed`` from the origin (the last
   cell if the path is shorter), or the farthest path cell within ``lookahead_max_m`` seen in a
   straight line through cells outside the C-space if that is farther (:func:`pursue`); the
   desired heading is its bearing, positive to the left, as ``NAV_Command.Heading`` has it.
3. **Speed** from what lies under the next ``preview_m`` of path: the slowest terrain on it
   (road faster than cross-country, a trench slowest), the curvature of the pursuit arc and the
   sharpest turn of the path itself (``v <= sqrt(max_lateral_accel / curvature)``; the path's
   curvature is its change of direction over each ``turn_window_m`` of its length, measured
   between points ``turn_window_m`` apart, so a kink the vehicle must round is slowed for before
   the look-ahead point reaches it), the clearance of those path cells to the
   grown obstacles (linearly down to ``close_speed_mps`` at the C-space edge), a large heading
   error (``turn_speed_mps`` beyond ``turn_heading_deg``) and the position estimate's
   uncertainty; the result rises from the last command by at most ``accel_mps2`` per second (it
   may fall at once: braking is the VCU's to shape) and stays in ``[0, max_speed_mps]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from augv.core import mdt
from augv.core.config import spec
from augv.core.costmap import CostMap, distance_m, rasterise_polyline
from augv.core.grid import Grid
from augv.core.planner import Planner


@dataclass(frozen=True)
class GuidanceConfig:
    """``[guidance]``: look-ahead and speed limits (the DBC allows 0 to 30 m/s)."""

    lookahead_m: float = field(
        default=6.0, metadata=spec(min=0.5, max=50.0, doc="pure-pursuit look-ahead at rest")
    )
    lookahead_gain_s: float = field(
        default=0.6, metadata=spec(min=0.0, max=10.0, doc="extra look-ahead per m/s of speed")
    )
    lookahead_max_m: float = field(
        default=12.0,
        metadata=spec(min=0.5, max=100.0, doc="farthest path point aimed at in a clear line"),
    )
    max_speed_mps: float = field(default=8.0, metadata=spec(min=0.0, max=30.0))
    road_speed_mps: float = field(default=8.0, metadata=spec(min=0.0, max=30.0))
    cross_country_speed_mps: float = field(default=5.0, metadata=spec(min=0.0, max=30.0))
    trench_speed_mps: float = field(default=1.5, metadata=spec(min=0.0, max=30.0))
    preview_m: float = field(
        default=10.0, metadata=spec(min=0.2, max=50.0, doc="path length whose terrain counts")
    )
    max_lateral_accel_mps2: float = field(default=1.5, metadata=spec(min=0.1, max=10.0))
    turn_window_m: float = field(
        default=2.0, metadata=spec(min=0.4, max=20.0, doc="length over which path turns count")
    )
    close_m: float = field(
        default=1.0, metadata=spec(min=0.0, max=10.0, doc="slow down nearer the C-space edge")
    )
    close_speed_mps: float = field(default=2.0, metadata=spec(min=0.0, max=30.0))
    turn_heading_deg: float = field(
        default=45.0, metadata=spec(min=1.0, max=180.0, doc="beyond this heading: turn speed")
    )
    turn_speed_mps: float = field(default=1.5, metadata=spec(min=0.0, max=30.0))
    goal_hold_m: float = field(
        default=3.0, metadata=spec(min=0.0, max=50.0, doc="how much the last goal is preferred")
    )
    goal_hold_radius_m: float = field(
        default=2.0, metadata=spec(min=0.0, max=20.0, doc="cells this near the last goal")
    )
    path_hold_cost: int = field(
        default=1,
        metadata=spec(min=0, max=100, doc="extra cost of cells off the last path's corridor"),
    )
    path_hold_radius_m: float = field(
        default=1.0, metadata=spec(min=0.0, max=10.0, doc="half width of that corridor")
    )
    goal_cost_weight: float = field(
        default=0.0,
        metadata=spec(min=0.0, max=10.0, doc="metres of target distance one metre of path costs"),
    )
    uncertain_std_m: float = field(
        default=25.0, metadata=spec(min=0.1, max=1000.0, doc="estimate std beyond which...")
    )
    uncertain_speed_mps: float = field(
        default=3.0, metadata=spec(min=0.0, max=30.0, doc="...the speed is capped at this")
    )
    accel_mps2: float = field(
        default=1.0, metadata=spec(min=0.05, max=10.0, doc="largest rise of the command per s")
    )


def view_exit(grid: Grid, bearing_rad: float) -> tuple[float, float]:
    """Where the ray from the vehicle's origin at ``bearing_rad`` (positive left) leaves the
    grid's rectangle; for a bearing that misses the grid (behind the blind zone's edge), the
    point at the grid's far-edge distance along it."""
    c, s = math.cos(bearing_rad), math.sin(bearing_rad)
    ends = []
    if c > 1e-9:
        ends.append(grid.x_max_m / c)
    if s > 1e-9:
        ends.append(grid.y_max_m / s)
    elif s < -1e-9:
        ends.append(grid.y_min_m / s)
    t = min((e for e in ends if e > 0), default=grid.x_max_m)
    if c * t < grid.x_min_m:  # the ray leaves by a side before it reaches the grid
        t = grid.x_max_m
    return (c * t, s * t)


def start_cell(grid: Grid) -> tuple[int, int] | None:
    """The cell straight ahead of the vehicle at the grid's near edge (y = 0, first row)."""
    return grid.cell_of(grid.x_min_m + grid.resolution_m / 2, 0.0)


def select_goal(
    reach: Planner,
    cost: np.ndarray,
    start: tuple[int, int],
    target_xy: tuple[float, float],
    grid: Grid,
    *,
    cost_weight: float = 0.0,
    metres_per_value: float = 0.0,
    held: tuple[float, float] | None = None,
    hold_m: float = 0.0,
    hold_radius_m: float = 0.0,
) -> tuple[int, int] | None:
    """The reachable cell of least ``distance to target_xy + cost_weight * V * metres_per_value``
    (vehicle frame, metres; see the module docstring); None if the start is blocked. ``reach``
    is a planner kept for this pass (its field is rooted at the start); ``metres_per_value``
    turns V into metres of cross-country driving (:func:`metres_per_value`); ``held`` is the
    last goal in this frame's vehicle frame, whose neighbourhood scores ``hold_m`` less."""
    if cost[start] >= reach.impassable:
        return None
    reach.solve(cost, start)
    padded = reach.padded_values()
    held_cell = grid.cell_of(*held) if held is not None else None
    hold = (
        held is not None and held_cell is not None and hold_m > 0
        and padded[held_cell[0] + 1, held_cell[1] + 1] < mdt.INF
    )  # only while the last goal is still reachable: one an obstacle now covers must move
    hx, hy = held if held is not None else (0.0, 0.0)
    rc = _best_goal(
        padded, mdt.INF, grid.x_min_m, grid.y_max_m, grid.resolution_m,
        float(target_xy[0]), float(target_xy[1]), cost_weight * metres_per_value,
        hold, hx, hy, hold_m, hold_radius_m,
    )
    return None if rc[0] < 0 else (int(rc[0]), int(rc[1]))


@njit(cache=True, boundscheck=False, nogil=True)
def _best_goal(
    padded: np.ndarray, inf: int, x_min: float, y_max: float, res: float, tx: float, ty: float,
    per_value: float, hold: bool, hx: float, hy: float, hold_m: float, hold_radius: float,
) -> tuple[int, int]:
    """The reachable cell of least score (see :func:`select_goal`), in one pass over the
    field; (-1, -1) if none is reachable. The first of equal scores in row-major order wins."""
    rows, cols = padded.shape[0] - 2, padded.shape[1] - 2
    best = np.inf
    br, bc = -1, -1
    for r in range(rows):
        x = x_min + (r + 0.5) * res
        for c in range(cols):
            v = padded[r + 1, c + 1]
            if v >= inf:
                continue
            y = y_max - (c + 0.5) * res
            score = math.sqrt((x - tx) ** 2 + (y - ty) ** 2) + per_value * v
            if hold and math.sqrt((x - hx) ** 2 + (y - hy) ** 2) <= hold_radius:
                score -= hold_m
            if score < best:
                best = score
                br, bc = r, c
    return br, bc


def hold_path(
    cost: np.ndarray,
    last_path_xy: np.ndarray | None,
    grid: Grid,
    impassable: int,
    extra: int,
    radius_m: float,
) -> None:
    """Add ``extra`` to the passable cells of ``cost`` (in place) farther than ``radius_m`` from
    the polyline ``last_path_xy`` (the last frame's path in this frame's vehicle frame)."""
    if last_path_xy is None or len(last_path_xy) < 2 or extra <= 0:
        return
    on_path = rasterise_polyline(last_path_xy, grid)
    if (cost[on_path] >= impassable).any():
        return  # an obstacle on the last path: no reason left to keep to it
    corridor = rasterise_polyline(last_path_xy, grid, radius_m)
    _raise_outside(cost, corridor, impassable, extra)


@njit(cache=True, boundscheck=False, nogil=True)
def _raise_outside(cost: np.ndarray, corridor: np.ndarray, impassable: int, extra: int) -> None:
    """``extra`` on every passable cell outside ``corridor`` (held below ``impassable``); no
    change at all when the corridor has no cell on the grid."""
    rows, cols = cost.shape
    inside = False
    for r in range(rows):
        for c in range(cols):
            if corridor[r, c]:
                inside = True
                break
        if inside:
            break
    if not inside:
        return
    for r in range(rows):
        for c in range(cols):
            v = cost[r, c]
            if not corridor[r, c] and v < impassable:
                cost[r, c] = min(v + extra, impassable - 1)


def leave_margin(
    cost: np.ndarray,
    cspace: np.ndarray,
    obstacle: np.ndarray,
    start: tuple[int, int],
    grid: Grid,
    radius_m: float,
    impassable: int,
) -> np.ndarray | None:
    """A cost map in which a start inside the C-space may leave it, or None if the start is not
    inside (or cannot leave this way).

    The C-space is the obstacles grown by half the vehicle's width *plus a margin*. Driving
    along its edge, the start cell can come to lie inside it by a cell (the growth follows the
    speed, the memory gains a return) while the body is still clear of every obstacle by nearly
    the margin; with the start impassable there is no path at all, and a vehicle that cannot
    reverse would stay stopped for good. So the C-space cells (never an obstacle cell) within
    ``radius_m`` of the start — the lateral margin: only as deep as the margin the vehicle may
    have come into, never into the body's own reach — become passable at the highest cost, and
    the planner leaves them by the shortest way out."""
    if cost[start] < impassable or not cspace[start] or obstacle[start]:
        return None
    r = radius_m / grid.resolution_m + 1e-9
    reach = math.floor(r)
    r0, c0 = start
    rows = slice(max(0, r0 - reach), min(grid.rows, r0 + reach + 1))
    cols = slice(max(0, c0 - reach), min(grid.cols, c0 + reach + 1))
    rr, cc = np.mgrid[rows, cols]
    near = (rr - r0) ** 2 + (cc - c0) ** 2 <= r * r
    window = cspace[rows, cols] & ~obstacle[rows, cols] & near
    if not window.any():
        return None
    out = cost.copy()
    out[rows, cols][window] = impassable - 1
    return out


def metres_per_value(cross_country_cost: int, planner_scale: int, resolution_m: float) -> float:
    """Metres of straight cross-country driving per unit of V (a straight step of one cell
    costs ``cross_country_cost * planner_scale``)."""
    return resolution_m / (cross_country_cost * planner_scale)


def _visible(pts: np.ndarray, blocked: np.ndarray, grid: Grid) -> np.ndarray:
    """For each point (N, 2), whether the straight line from the vehicle's origin to it crosses
    no blocked cell of the grid (the part of the line in the blind zone is not seen)."""
    if len(pts) == 0:
        return np.zeros(0, dtype=np.bool_)
    res = grid.resolution_m
    length = np.hypot(pts[:, 0], pts[:, 1])
    n = math.ceil(float(length.max()) / (res / 2)) + 1
    out = np.empty(len(pts), dtype=np.bool_)
    _sight_lines(np.ascontiguousarray(pts, dtype=np.float64), np.linspace(0.0, 1.0, n),
                 np.ascontiguousarray(blocked, dtype=np.bool_), grid.x_min_m, grid.y_max_m,
                 res, out)
    return out


@njit(cache=True, boundscheck=False, nogil=True)
def _sight_lines(
    pts: np.ndarray, t: np.ndarray, blocked: np.ndarray, x_min: float, y_max: float,
    res: float, out: np.ndarray,
) -> None:
    """out[i]: no sample ``pts[i] * t[k]`` of the line to point i falls on a blocked cell (off
    the grid is not blocked); each line stops at its first blocked sample."""
    rows, cols = blocked.shape
    for i in range(pts.shape[0]):
        seen = True
        for k in range(t.shape[0]):
            r = math.floor((pts[i, 0] * t[k] - x_min) / res)
            c = math.floor((y_max - pts[i, 1] * t[k]) / res)
            if 0 <= r < rows and 0 <= c < cols and blocked[r, c]:
                seen = False
                break
        out[i] = seen


def pursue(
    path: np.ndarray,
    grid: Grid,
    speed_mps: float,
    cfg: GuidanceConfig,
    blocked: np.ndarray | None = None,
) -> tuple[float, tuple[int, int], float]:
    """(heading in degrees, positive left; the look-ahead cell; its distance) along ``path``
    ((N, 2) cells from the start), by pure pursuit: the first path cell at least the look-ahead
    distance from the origin, or, with ``blocked`` (the C-space), the farthest path cell within
    ``lookahead_max_m`` that the vehicle sees in a straight line through free cells, if that is
    farther. The MDT's path runs straight and turns at the last moment (of the equally short
    ways round an obstacle, the one that cuts its corner pays least clearance band); a vehicle
    that aims at the farthest point it can see turns away in time and rounds the corner
    smoothly, while the straight line keeps its body out of the grown obstacles."""
    pts = grid.cells_to_metres(path)
    dist = np.hypot(pts[:, 0], pts[:, 1])
    want = cfg.lookahead_m + cfg.lookahead_gain_s * max(0.0, speed_mps)
    beyond = np.nonzero(dist >= want)[0]
    i = int(beyond[0]) if len(beyond) else len(path) - 1
    if blocked is not None and cfg.lookahead_max_m > dist[i]:
        ahead = np.arange(i, len(path))
        ahead = ahead[dist[ahead] <= cfg.lookahead_max_m]
        seen = ahead[_visible(pts[ahead], blocked, grid)]
        if len(seen):
            i = max(i, int(seen.max()))
    x, y = float(pts[i, 0]), float(pts[i, 1])
    heading = math.degrees(math.atan2(y, x))
    return heading, (int(path[i, 0]), int(path[i, 1])), float(dist[i])


def path_length_index(pts: np.ndarray, length_m: float) -> int:
    """How many leading points of a polyline lie within ``length_m`` of its start."""
    if len(pts) < 2:
        return len(pts)
    steps = np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1]))
    along = np.concatenate(([0.0], np.cumsum(steps)))
    return int(np.searchsorted(along, length_m, side="right"))


def path_curvature(pts: np.ndarray, window_m: float) -> float:
    """The sharpest turn of a polyline in 1/m: the change of direction between the chords over
    successive ``window_m`` of it, divided by ``window_m`` (0 for a straight or short one)."""
    if len(pts) < 3:
        return 0.0
    steps = np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1]))
    along = np.concatenate(([0.0], np.cumsum(steps)))
    if along[-1] < 2 * window_m:
        return 0.0
    marks = np.arange(0.0, along[-1] + 1e-9, window_m / 2)
    xs = np.interp(marks, along, pts[:, 0])
    ys = np.interp(marks, along, pts[:, 1])
    # chords of one window, every half window: their directions, and how fast they turn
    k = 2
    dirs = np.arctan2(ys[k:] - ys[:-k], xs[k:] - xs[:-k])
    if len(dirs) < 3:
        return 0.0
    turn = np.abs((dirs[k:] - dirs[:-k] + np.pi) % (2 * np.pi) - np.pi)
    return float(turn.max() / window_m)


def choose_speed(
    path: np.ndarray,
    costmap: CostMap,
    grid: Grid,
    heading_deg: float,
    lookahead_dist_m: float,
    last_speed_mps: float,
    dt_s: float,
    estimate_std_m: float,
    cfg: GuidanceConfig,
) -> tuple[float, dict[str, float]]:
    """The desired speed and every limit that shaped it (see the module docstring)."""
    pts = grid.cells_to_metres(path)
    n = max(1, path_length_index(pts, cfg.preview_m))
    cells = path[:n]
    rr, cc = cells[:, 0], cells[:, 1]
    limits: dict[str, float] = {"max": cfg.max_speed_mps}
    on_road = costmap.road[rr, cc]
    on_trench = costmap.trench[rr, cc]
    terrain = cfg.cross_country_speed_mps
    if on_trench.any():
        terrain = cfg.trench_speed_mps
    elif on_road.all():
        terrain = cfg.road_speed_mps
    limits["terrain"] = terrain
    alpha = math.radians(heading_deg)
    curvature = 2.0 * abs(math.sin(alpha)) / max(lookahead_dist_m, 1e-3)
    curvature = max(curvature, path_curvature(pts[:n], cfg.turn_window_m))
    if curvature > 1e-6:
        limits["curvature"] = math.sqrt(cfg.max_lateral_accel_mps2 / curvature)
    if cfg.close_m > 0 and costmap.cspace.any():
        to_cspace = costmap.clearance_m  # exact up to clearance_reach_m, infinite beyond
        if to_cspace is None or costmap.clearance_reach_m < cfg.close_m:
            to_cspace = distance_m(costmap.cspace, grid.resolution_m)
        clearance = float(to_cspace[rr, cc].min())
        if clearance < cfg.close_m:
            share = max(0.0, clearance) / cfg.close_m
            span = cfg.max_speed_mps - cfg.close_speed_mps
            limits["clearance"] = cfg.close_speed_mps + share * span
    if abs(heading_deg) > cfg.turn_heading_deg:
        limits["turn"] = cfg.turn_speed_mps
    if not math.isfinite(estimate_std_m) or estimate_std_m > cfg.uncertain_std_m:
        limits["uncertainty"] = cfg.uncertain_speed_mps
    target = min(limits.values())
    ramp = max(0.0, last_speed_mps) + cfg.accel_mps2 * max(0.0, dt_s)
    limits["accel"] = ramp
    speed = min(target, ramp)
    return max(0.0, min(speed, 30.0)), limits
