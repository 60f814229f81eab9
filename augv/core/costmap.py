"""The cost map T (paper §2.2, Table 1): terrain, roads, trenches, obstacles in C-space.

Layers, in increasing precedence:

1. base: cross-country cost everywhere (or a given per-cell base array);
2. roads: the cells the road-centroid polylines pass through (widened by ``road_half_width_m``)
   get the road cost;
3. trenches: trench cells whose local width is at most the vehicle's crossable trench width get
   the trench cost; wider trench cells are obstacles;
4. obstacles (laser obstacles and too-wide trench cells) grown into configuration space get the
   obstacle cost (impassable);
5. an optional soft clearance band (``[clearance]``, off when ``band_m`` is 0), the way
   costmap_2d's inflation layer keeps paths off walls: every passable cell whose centre lies
   within ``band_m`` of the nearest C-space cell centre costs
   ``round(max_cost * (1 - d / band_m))`` more, d being that Euclidean distance. The costs stay
   finite, so a path keeps its distance where the room allows and still squeezes through a gap
   that only the C-space leaves open.

Configuration-space growth (exact shape): every obstacle cell grows into the axis-aligned
rectangle of cells whose centres lie within ``lateral`` of its centre along y and within
``longitudinal`` along x, where ``lateral = vehicle width / 2 + lateral margin`` and
``longitudinal = min(base + gain * speed, max)``; both are rounded down to whole cells
(``floor(d / resolution)``). The grown region is the union of these rectangles (a Minkowski sum of
the obstacle cells with the rectangle), so a path of the vehicle's reference point that avoids it
keeps the body ``lateral margin`` clear of every obstacle cell centre to either side, and more
distance ahead and behind as speed rises. With ``[cspace] body_behind`` the rectangle reaches
``vehicle length`` further beyond the obstacle (towards the far rows): the vehicle's reference
point is the front axle and its body trails it, so after passing an obstacle the reference point
may turn back across the obstacle's line only once the whole body is past it. For that the
growth must also come from obstacles in the blind zone beside and behind the front axle; the
frame builds its cost map on a grid reaching that far back (see :mod:`augv.core.frame`).

Trench width (exact definition): a trench cell's local width is the shortest of the four straight
chords of trench cells through it (along its row, its column and both diagonals; a diagonal chord
of n cells measures n * resolution * sqrt 2). For a straight trench this is within one cell of its
width across its axis, and it lets the vehicle cross a trench where it is narrow even if the same
trench is too wide elsewhere.

Known limits: the trench rule is local and takes no direction into account (a 0.8 m wide, 3 m
long slot is crossable whichever way it is entered; the planner's costs make the path cross the
short way). C-space keeps cell centres clear; a diagonal step between two free cells whose shared
neighbours are both grown passes that corner and can lose up to half a cell of clearance (0.1 m
at 0.2 m cells), which the lateral margin (0.3 m by default) is there to cover.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from augv.core.config import NavConfig
from augv.core.errors import InputError
from augv.core.grid import Grid

_EPS = 1e-9


class Terrain(IntEnum):
    """Terrain classes of a per-cell classification (e.g. from elevation analysis)."""

    CROSS_COUNTRY = 0
    ROAD = 1
    TRENCH = 2
    OBSTACLE = 3


@dataclass(frozen=True)
class CostMapParams:
    road: int
    cross_country: int
    trench: int
    obstacle: int
    road_half_width_m: float
    lateral_m: float
    behind_m: float
    clearance_band_m: float
    clearance_max_cost: int
    longitudinal_base_m: float
    longitudinal_gain_s: float
    longitudinal_max_m: float
    crossable_trench_width_m: float

    @classmethod
    def from_config(cls, cfg: NavConfig) -> CostMapParams:
        return cls(
            road=cfg.costs.road,
            cross_country=cfg.costs.cross_country,
            trench=cfg.costs.trench,
            obstacle=cfg.costs.obstacle,
            road_half_width_m=cfg.costs.road_half_width_m,
            lateral_m=cfg.vehicle.width_m / 2 + cfg.cspace.lateral_margin_m,
            behind_m=cfg.vehicle.length_m if cfg.cspace.body_behind else 0.0,
            clearance_band_m=cfg.clearance.band_m,
            clearance_max_cost=cfg.clearance.max_cost,
            longitudinal_base_m=cfg.cspace.longitudinal_base_m,
            longitudinal_gain_s=cfg.cspace.longitudinal_gain_s,
            longitudinal_max_m=cfg.cspace.longitudinal_max_m,
            crossable_trench_width_m=cfg.vehicle.crossable_trench_width_m,
        )

    def longitudinal_m(self, speed_mps: float) -> float:
        grow = self.longitudinal_base_m + self.longitudinal_gain_s * max(0.0, speed_mps)
        return min(grow, self.longitudinal_max_m)


@dataclass(frozen=True)
class CostMap:
    cost: np.ndarray  # (rows, cols) int32 T
    road: np.ndarray  # bool: road cells
    trench: np.ndarray  # bool: crossable trench cells (trench cost)
    obstacle: np.ndarray  # bool: obstacle cells before growth (lasers + too-wide trench)
    cspace: np.ndarray  # bool: the grown, impassable region (obstacle included)
    clearance_m: np.ndarray | None = None  # distance to cspace, when the clearance band made it

    def rows_from(self, first: int) -> CostMap:
        """The same map without its first ``first`` rows (views, no copies)."""
        if first == 0:
            return self
        return CostMap(
            cost=self.cost[first:],
            road=self.road[first:],
            trench=self.trench[first:],
            obstacle=self.obstacle[first:],
            cspace=self.cspace[first:],
            clearance_m=None if self.clearance_m is None else self.clearance_m[first:],
        )


def cells_within(distance_m: float, resolution_m: float) -> int:
    return max(0, math.floor(distance_m / resolution_m + _EPS))


@njit(cache=True, boundscheck=False, nogil=True)
def _dilate_axis(src: np.ndarray, before: int, after: int, axis: int, out: np.ndarray) -> None:
    """out[i] = any src[j] for j in [i - before, i + after] along ``axis`` (a running count of
    the set cells in the window)."""
    rows, cols = src.shape
    n_lines = cols if axis == 0 else rows
    length = rows if axis == 0 else cols
    for line in range(n_lines):
        count = 0
        # prime the window with the cells [0, after)
        for j in range(min(after, length)):
            if (src[j, line] if axis == 0 else src[line, j]):
                count += 1
        for i in range(length):
            add = i + after
            if add < length and (src[add, line] if axis == 0 else src[line, add]):
                count += 1
            drop = i - before - 1
            if drop >= 0 and (src[drop, line] if axis == 0 else src[line, drop]):
                count -= 1
            if axis == 0:
                out[i, line] = count > 0
            else:
                out[line, i] = count > 0


def grow_obstacles(
    obstacle: np.ndarray, lateral_cells: int, longitudinal_cells: int, behind_cells: int = 0
) -> np.ndarray:
    """Union of rectangles on every obstacle cell: ``lateral_cells`` to either side,
    ``longitudinal_cells`` ahead (towards row 0) and ``longitudinal_cells + behind_cells``
    beyond it (towards the far rows)."""
    tmp = np.empty_like(obstacle, dtype=np.bool_)
    out = np.empty_like(obstacle, dtype=np.bool_)
    src = np.ascontiguousarray(obstacle, dtype=np.bool_)
    # out row i is blocked by an obstacle in rows [i - (lon + behind), i + lon]
    _dilate_axis(src, longitudinal_cells + behind_cells, longitudinal_cells, 0, tmp)
    _dilate_axis(tmp, lateral_cells, lateral_cells, 1, out)
    return out


@njit(cache=True, boundscheck=False, nogil=True)
def _chord_lengths(mask: np.ndarray, dr: int, dc: int, out: np.ndarray) -> None:
    """out[cell] = length in cells of the run of set cells through it along (dr, dc)."""
    rows, cols = mask.shape
    out[:] = 0
    for r in range(rows):
        for c in range(cols):
            if not mask[r, c] or out[r, c] != 0:
                continue
            # walk back to the start of this run, then forward to its end
            r0, c0 = r, c
            while 0 <= r0 - dr < rows and 0 <= c0 - dc < cols and mask[r0 - dr, c0 - dc]:
                r0 -= dr
                c0 -= dc
            n = 0
            r1, c1 = r0, c0
            while 0 <= r1 < rows and 0 <= c1 < cols and mask[r1, c1]:
                n += 1
                r1 += dr
                c1 += dc
            r1, c1 = r0, c0
            for _ in range(n):
                out[r1, c1] = n
                r1 += dr
                c1 += dc


@njit(cache=True, boundscheck=False, nogil=True)
def _edt_1d(f: np.ndarray, d: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
    """Squared distance transform of one line of sampled values ``f`` into ``d``: the lower
    envelope of parabolas (Felzenszwalb and Huttenlocher, 2012). ``v``/``z`` are scratch."""
    n = f.shape[0]
    k = 0
    v[0] = 0
    z[0] = -np.inf
    z[1] = np.inf
    for q in range(1, n):
        p = v[k]
        s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        while s <= z[k]:  # z[0] is -inf: the loop ends at k = 0 at the latest
            k -= 1
            p = v[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        d[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, boundscheck=False, nogil=True)
def _distance_cells(mask: np.ndarray, out: np.ndarray) -> None:
    """Euclidean distance, in cells, from every cell centre to the nearest set cell's centre
    (infinite where nothing is set): exact, two separable passes."""
    rows, cols = mask.shape
    big = 1e18
    n = max(rows, cols)
    f = np.empty(n)
    d = np.empty(n)
    v = np.empty(n, np.int64)
    z = np.empty(n + 1)
    tmp = np.empty((rows, cols))
    for c in range(cols):
        for r in range(rows):
            f[r] = 0.0 if mask[r, c] else big
        _edt_1d(f[:rows], d[:rows], v, z)
        for r in range(rows):
            tmp[r, c] = d[r]
    for r in range(rows):
        for c in range(cols):
            f[c] = tmp[r, c]
        _edt_1d(f[:cols], d[:cols], v, z)
        for c in range(cols):
            out[r, c] = np.sqrt(d[c]) if d[c] < big / 2 else np.inf


def distance_m(mask: np.ndarray, resolution_m: float) -> np.ndarray:
    """Euclidean distance in metres from every cell centre to the nearest cell of ``mask``."""
    out = np.empty(mask.shape, dtype=np.float64)
    _distance_cells(np.ascontiguousarray(mask, dtype=np.bool_), out)
    return out * resolution_m


def clearance_cost(d: np.ndarray, band_m: float, max_cost: int) -> np.ndarray:
    """The soft clearance band's extra cost per cell from ``d``, the distance of every cell to
    the grown obstacles (0 beyond the band and inside them)."""
    extra = np.zeros(d.shape, dtype=np.int32)
    if band_m <= 0 or max_cost <= 0:
        return extra
    near = (d > 0) & (d < band_m)
    extra[near] = np.rint(max_cost * (1.0 - d[near] / band_m)).astype(np.int32)
    return extra


def trench_width(trench: np.ndarray, resolution_m: float) -> np.ndarray:
    """Local width in metres of every trench cell (see the module docstring); 0 elsewhere."""
    mask = np.ascontiguousarray(trench, dtype=np.bool_)
    runs = np.empty(mask.shape, dtype=np.int32)
    width = np.full(mask.shape, np.inf)
    for dr, dc, scale in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))):
        _chord_lengths(mask, dr, dc, runs)
        np.minimum(width, runs * (resolution_m * scale), out=width, where=mask)
    width[~mask] = 0.0
    return width


def rasterise_polyline(points_m: np.ndarray, grid: Grid, half_width_m: float = 0.0) -> np.ndarray:
    """Cells crossed by the polyline through ``points_m`` ((N, 2) x, y metres), or whose centre
    lies within ``half_width_m`` of it. Points outside the grid are fine: only the part of the line
    inside the grid marks cells."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    mask = np.zeros(grid.shape, dtype=np.bool_)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        return mask
    res = grid.resolution_m
    if len(pts) == 1:
        samples = pts
    else:
        parts = []
        for a, b in itertools.pairwise(pts):
            n = max(2, math.ceil(float(np.hypot(*(b - a))) / (res / 4)) + 1)
            t = np.linspace(0.0, 1.0, n)[:, None]
            parts.append(a + t * (b - a))
        samples = np.concatenate(parts)
    r = np.floor((samples[:, 0] - grid.x_min_m) / res).astype(np.int64)
    c = np.floor((grid.y_max_m - samples[:, 1]) / res).astype(np.int64)
    inside = (r >= 0) & (r < grid.rows) & (c >= 0) & (c < grid.cols)
    mask[r[inside], c[inside]] = True
    if half_width_m > 0 and len(pts) >= 1:
        xs, ys = grid.cell_centres()
        near = np.zeros(grid.shape, dtype=np.bool_)
        segs = itertools.pairwise(pts) if len(pts) > 1 else [(pts[0], pts[0])]
        for a, b in segs:
            ab = b - a
            denom = float(ab @ ab)
            if denom > 0:
                t = np.clip(((xs - a[0]) * ab[0] + (ys - a[1]) * ab[1]) / denom, 0.0, 1.0)
            else:
                t = np.zeros_like(xs)
            d = np.hypot(xs - (a[0] + t * ab[0]), ys - (a[1] + t * ab[1]))
            near |= d <= half_width_m + _EPS
        mask |= near
    return mask


def build_cost_map(
    params: CostMapParams,
    grid: Grid,
    *,
    obstacles: np.ndarray | None = None,
    trench: np.ndarray | None = None,
    roads: Sequence[np.ndarray] = (),
    speed_mps: float = 0.0,
    base: np.ndarray | None = None,
    terrain: np.ndarray | None = None,
) -> CostMap:
    """Build T for one frame. ``obstacles`` and ``trench`` are (rows, cols) masks; ``roads`` are
    road-centroid polylines in vehicle-frame metres; ``base`` overrides the cross-country cost
    per cell; ``terrain`` is a per-cell :class:`Terrain` classification whose road cells get the
    road cost and whose trench and obstacle cells join the two masks."""
    shape = grid.shape
    obst = np.zeros(shape, np.bool_) if obstacles is None else np.asarray(obstacles, np.bool_)
    tr = np.zeros(shape, np.bool_) if trench is None else np.asarray(trench, np.bool_)
    for name, m in (("obstacles", obst), ("trench", tr)):
        if m.shape != shape:
            raise InputError(f"{name} mask has shape {m.shape}, the grid is {shape}")
    if base is None:
        cost = np.full(shape, params.cross_country, dtype=np.int32)
    else:
        given = np.asarray(base)
        if given.shape != shape:
            raise InputError(f"base has shape {given.shape}, the grid is {shape}")
        if given.dtype.kind not in "iu" or given.min() < 1:
            raise InputError("base costs must be integers >= 1")
        cost = np.minimum(given, params.obstacle).astype(np.int32)
        # a cell impassable by its base cost is an obstacle like any other: grown into C-space
        obst = obst | (cost >= params.obstacle)
    road = np.zeros(shape, np.bool_)
    if terrain is not None:
        classes = np.asarray(terrain)
        if classes.shape != shape:
            raise InputError(f"terrain has shape {classes.shape}, the grid is {shape}")
        if classes.size and (classes.min() < 0 or classes.max() > max(Terrain)):
            raise InputError(f"terrain classes must be 0..{max(Terrain)} ({list(Terrain)})")
        road |= classes == Terrain.ROAD
        tr = tr | (classes == Terrain.TRENCH)
        obst = obst | (classes == Terrain.OBSTACLE)
    for line in roads:
        road |= rasterise_polyline(line, grid, params.road_half_width_m)
    cost[road & (cost < params.obstacle)] = params.road
    if tr.any():
        narrow = trench_width(tr, grid.resolution_m) <= params.crossable_trench_width_m + _EPS
        crossable = tr & narrow
        obst = obst | (tr & ~narrow)
    else:
        crossable = tr
    cost[crossable] = params.trench
    lat = cells_within(params.lateral_m, grid.resolution_m)
    lon = cells_within(params.longitudinal_m(speed_mps), grid.resolution_m)
    behind = cells_within(params.behind_m, grid.resolution_m)
    grown = grow_obstacles(obst, lat, lon, behind) if obst.any() else obst.copy()
    clearance = None
    if params.clearance_band_m > 0:
        clearance = distance_m(grown, grid.resolution_m)
        cost += clearance_cost(clearance, params.clearance_band_m, params.clearance_max_cost)
        np.minimum(cost, params.obstacle - 1, out=cost, where=~grown)
    cost[grown] = params.obstacle
    return CostMap(
        cost=cost,
        road=road,
        trench=crossable & ~grown,
        obstacle=obst,
        cspace=grown,
        clearance_m=clearance,
    )
