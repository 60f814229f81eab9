"""From a target in the vehicle frame to a path, a desired heading and a desired speed.

Three pure steps of the navigation frame, in the vehicle frame (x forward, y left, metres,
origin at the front axle centre):

1. **Local goal** (paper §2.5, made safe): the paper takes the point of the local view nearest
   the global target. Here it is the *reachable* cell nearest the target: a distance pass from
   the start cell (the MDT field rooted at the start) marks every cell the vehicle can reach this
   frame; among them the one whose centre is nearest the target wins, ties going to the cheaper
   one. So a target behind a wall gives a goal on the near side of the wall that a path reaches,
   not a goal the planner cannot serve.
2. **Heading** by pure pursuit on the planned path: the look-ahead point is the first path cell
   whose centre is at least ``lookahead_m + lookahead_gain_s * speed`` from the origin (the last
   cell if the path is shorter); the desired heading is its bearing, positive to the left, as
   ``NAV_Command.Heading`` has it.
3. **Speed** from what lies under the next ``preview_m`` of path: the slowest terrain on it
   (road faster than cross-country, a trench slowest), the curvature of the pursuit arc
   (``v <= sqrt(max_lateral_accel / curvature)``), the clearance of those path cells to the
   grown obstacles (linearly down to ``close_speed_mps`` at the C-space edge), a large heading
   error (``turn_speed_mps`` beyond ``turn_heading_deg``) and the position estimate's
   uncertainty; the result rises from the last command by at most ``accel_mps2`` per second (it
   may fall at once: braking is the VCU's to shape) and stays in ``[0, max_speed_mps]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from augv.core.config import spec
from augv.core.costmap import CostMap, distance_m
from augv.core.grid import Grid
from augv.core.planner import Planner


@dataclass(frozen=True)
class GuidanceConfig:
    """``[guidance]``: look-ahead and speed limits (the DBC allows 0 to 30 m/s)."""

    lookahead_m: float = field(
        default=5.0, metadata=spec(min=0.5, max=50.0, doc="pure-pursuit look-ahead at rest")
    )
    lookahead_gain_s: float = field(
        default=0.5, metadata=spec(min=0.0, max=10.0, doc="extra look-ahead per m/s of speed")
    )
    max_speed_mps: float = field(default=8.0, metadata=spec(min=0.0, max=30.0))
    road_speed_mps: float = field(default=8.0, metadata=spec(min=0.0, max=30.0))
    cross_country_speed_mps: float = field(default=5.0, metadata=spec(min=0.0, max=30.0))
    trench_speed_mps: float = field(default=1.5, metadata=spec(min=0.0, max=30.0))
    preview_m: float = field(
        default=6.0, metadata=spec(min=0.2, max=50.0, doc="path length whose terrain counts")
    )
    max_lateral_accel_mps2: float = field(default=1.5, metadata=spec(min=0.1, max=10.0))
    close_m: float = field(
        default=1.0, metadata=spec(min=0.0, max=10.0, doc="slow down nearer the C-space edge")
    )
    close_speed_mps: float = field(default=2.0, metadata=spec(min=0.0, max=30.0))
    turn_heading_deg: float = field(
        default=45.0, metadata=spec(min=1.0, max=180.0, doc="beyond this heading: turn speed")
    )
    turn_speed_mps: float = field(default=1.5, metadata=spec(min=0.0, max=30.0))
    uncertain_std_m: float = field(
        default=25.0, metadata=spec(min=0.1, max=1000.0, doc="estimate std beyond which...")
    )
    uncertain_speed_mps: float = field(
        default=3.0, metadata=spec(min=0.0, max=30.0, doc="...the speed is capped at this")
    )
    accel_mps2: float = field(
        default=1.0, metadata=spec(min=0.05, max=10.0, doc="largest rise of the command per s")
    )


@dataclass(frozen=True)
class Guidance:
    """What the frame decided: the heading and speed, and why that speed."""

    heading_deg: float
    speed_mps: float
    lookahead_cell: tuple[int, int]
    limits: dict[str, float]  # each limit on the speed this frame, m/s


def start_cell(grid: Grid) -> tuple[int, int] | None:
    """The cell straight ahead of the vehicle at the grid's near edge (y = 0, first row)."""
    return grid.cell_of(grid.x_min_m + grid.resolution_m / 2, 0.0)


def select_goal(
    reach: Planner,
    cost: np.ndarray,
    start: tuple[int, int],
    target_xy: tuple[float, float],
    grid: Grid,
    centres: tuple[np.ndarray, np.ndarray],
) -> tuple[int, int] | None:
    """The reachable cell nearest ``target_xy`` (vehicle frame, metres); None if the start is
    blocked. ``reach`` is a planner kept for this pass (its field is rooted at the start);
    ``centres`` are the grid's cell centres (:meth:`Grid.cell_centres`, computed once)."""
    if cost[start] >= reach.impassable:
        return None
    reach.compute(cost, start)
    values = reach.values()
    reachable = values < reach.unreachable
    xs, ys = centres
    d2 = (xs - target_xy[0]) ** 2 + (ys - target_xy[1]) ** 2
    d2 = np.where(reachable, d2, np.inf)
    best = float(d2.min())
    # ties (within a millimetre) go to the cheaper cell, then to the first in row-major order
    ties = d2 <= best + 1e-6
    pick = np.where(ties, values, np.iinfo(np.int64).max)
    r, c = np.unravel_index(int(np.argmin(pick)), grid.shape)
    return (int(r), int(c))


def pursue(
    path: np.ndarray,
    grid: Grid,
    speed_mps: float,
    cfg: GuidanceConfig,
) -> tuple[float, tuple[int, int], float]:
    """(heading in degrees, positive left; the look-ahead cell; its distance) along ``path``
    ((N, 2) cells from the start), by pure pursuit."""
    pts = grid.cells_to_metres(path)
    dist = np.hypot(pts[:, 0], pts[:, 1])
    want = cfg.lookahead_m + cfg.lookahead_gain_s * max(0.0, speed_mps)
    beyond = np.nonzero(dist >= want)[0]
    i = int(beyond[0]) if len(beyond) else len(path) - 1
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
    if curvature > 1e-6:
        limits["curvature"] = math.sqrt(cfg.max_lateral_accel_mps2 / curvature)
    if cfg.close_m > 0 and costmap.cspace.any():
        to_cspace = costmap.clearance_m
        if to_cspace is None:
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
