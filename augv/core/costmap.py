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

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from augv.core.config import NavConfig

# the distance transform lives on its own (the world certificate uses it too); it is still
# found here by those who import it from the cost map
from augv.core.distance import distance_m as distance_m
from augv.core.errors import InputError
from augv.core.grid import Grid

_EPS = 1e-9


class Terrain(IntEnum):
    """Terrain classes of a per-cell classification (e.g. from elevation analysis)."""

    CROSS_COUNTRY = 0
    ROAD = 1
    TRENCH = 2
    OBSTACLE = 3


# the classes as plain ints: an enum member's attribute lookup costs more than the compare
_ROAD, _TRENCH, _OBSTACLE = int(Terrain.ROAD), int(Terrain.TRENCH), int(Terrain.OBSTACLE)
_LAST_CLASS = int(max(Terrain))


class CellClass(IntEnum):
    """What a cell of a frame's cost map is, as shown to people: the one table of classes of
    the status ``MAP`` (``legend``), the recording's ``/grid/classes``, the pictures and
    docs/status.md. The terrain classes keep :class:`Terrain`'s numbers; the cost map adds the
    grown region (C-space), and a view may mark the cells no laser saw."""

    CROSS_COUNTRY = int(Terrain.CROSS_COUNTRY)
    ROAD = int(Terrain.ROAD)
    TRENCH = int(Terrain.TRENCH)
    OBSTACLE = int(Terrain.OBSTACLE)
    CSPACE = 4
    UNKNOWN = 5


CELL_CLASS_NAMES: dict[int, str] = {
    CellClass.CROSS_COUNTRY: "cross-country",
    CellClass.ROAD: "road",
    CellClass.TRENCH: "trench",
    CellClass.OBSTACLE: "obstacle",
    CellClass.CSPACE: "c-space",
    CellClass.UNKNOWN: "unknown",
}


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
    # distance to cspace where it is at most clearance_reach_m (the band's width; infinite
    # beyond), when the clearance band is on
    clearance_m: np.ndarray | None = None
    clearance_reach_m: float = 0.0


def cell_classes(cm: CostMap, unknown: np.ndarray | None = None) -> np.ndarray:
    """:class:`CellClass` per cell of a cost map, (rows, cols) uint8. What matters most to a
    driver wins: obstacle, then c-space, trench, road (from the road detection and the terrain's
    road cells alike); ``unknown`` (cells no laser saw) shows where nothing else is known but
    stays under every obstacle class."""
    out = np.full(cm.cost.shape, CellClass.CROSS_COUNTRY, dtype=np.uint8)
    out[cm.road] = CellClass.ROAD
    if unknown is not None:
        out[np.asarray(unknown, dtype=bool)] = CellClass.UNKNOWN
    out[cm.trench] = CellClass.TRENCH
    out[cm.cspace] = CellClass.CSPACE
    out[cm.obstacle] = CellClass.OBSTACLE
    return out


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
def _near_distance_cells(mask: np.ndarray, radius: int, out: np.ndarray) -> None:
    """Euclidean distance in cells from every cell centre to the nearest set cell's centre,
    exact up to ``radius`` cells and infinite beyond: every set cell with an unset neighbour
    (the nearest set cell to an unset one is always such a cell) stamps the disk around it."""
    rows, cols = mask.shape
    out[:] = np.inf
    r2max = radius * radius
    # the disk's distances once (inf outside it), not a square root for every stamped cell
    disk = np.full((2 * radius + 1, 2 * radius + 1), np.inf)
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            d2 = dr * dr + dc * dc
            if d2 <= r2max:
                disk[dr + radius, dc + radius] = math.sqrt(d2)
    for r in range(rows):
        for c in range(cols):
            if not mask[r, c]:
                continue
            out[r, c] = 0.0
            edge = False
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < rows and 0 <= cc < cols and not mask[rr, cc]:
                        edge = True
            if not edge:
                continue
            for dr in range(-radius, radius + 1):
                rr = r + dr
                if rr < 0 or rr >= rows:
                    continue
                for dc in range(-radius, radius + 1):
                    cc = c + dc
                    if cc < 0 or cc >= cols:
                        continue
                    d = disk[dr + radius, dc + radius]
                    if d < out[rr, cc]:
                        out[rr, cc] = d


def near_distance_m(mask: np.ndarray, resolution_m: float, reach_m: float) -> np.ndarray:
    """:func:`distance_m` where it is at most ``reach_m`` (exactly the same values), infinite
    farther: what the clearance band needs, at a fraction of the full transform's cost."""
    out = np.empty(mask.shape, dtype=np.float64)
    radius = math.ceil(reach_m / resolution_m + 1e-9)
    _near_distance_cells(np.ascontiguousarray(mask, dtype=np.bool_), radius, out)
    out *= resolution_m
    out[out > reach_m + 1e-9] = np.inf
    return out


@njit(cache=True, boundscheck=False, nogil=True)
def _add_clearance(
    cost: np.ndarray, d: np.ndarray, grown: np.ndarray, band_m: float, max_cost: int,
    obstacle: int,
) -> None:
    """In place, in one pass: the soft clearance band's extra cost,
    ``rint(max_cost * (1 - d / band_m))`` where ``0 < d < band_m`` (``d`` the distance to the
    grown obstacles), added to every cell outside C-space and held below ``obstacle``; C-space
    cells become ``obstacle``."""
    rows, cols = cost.shape
    for r in range(rows):
        for c in range(cols):
            if grown[r, c]:
                cost[r, c] = obstacle
                continue
            v = cost[r, c]
            dv = d[r, c]
            if max_cost > 0 and 0.0 < dv < band_m:
                v += np.int32(np.rint(max_cost * (1.0 - dv / band_m)))
            cost[r, c] = min(v, obstacle - 1)


@njit(cache=True, boundscheck=False, nogil=True)
def _trench_width(mask: np.ndarray, resolution_m: float, runs: np.ndarray, out: np.ndarray) -> None:
    rows, cols = mask.shape
    for r in range(rows):
        for c in range(cols):
            out[r, c] = np.inf if mask[r, c] else 0.0
    diagonal = math.sqrt(2.0)
    for k in range(4):
        dr, dc, scale = (0, 1, 1.0) if k == 0 else (1, 0, 1.0) if k == 1 else (
            (1, 1, diagonal) if k == 2 else (1, -1, diagonal)
        )
        _chord_lengths(mask, dr, dc, runs)
        for r in range(rows):
            for c in range(cols):
                if mask[r, c]:
                    w = runs[r, c] * resolution_m * scale
                    if w < out[r, c]:
                        out[r, c] = w


# the kernel itself, for a caller that works out widths inside its own kernel (the safety layer,
# on a box of its map each frame: the array function's set-up would cost more than the widths)
trench_width_kernel = _trench_width


def _bounding_box(mask: np.ndarray) -> tuple[slice, slice] | None:
    """The set cells' bounding box, or None when no cell is set: a trench covers a fraction of
    the grid, and the width kernel's time goes with the area it is given."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)


def trench_width(trench: np.ndarray, resolution_m: float) -> np.ndarray:
    """Local width in metres of every trench cell (see the module docstring); 0 elsewhere."""
    mask = np.asarray(trench, dtype=np.bool_)
    width = np.zeros(mask.shape, dtype=np.float64)
    box = _bounding_box(mask)
    if box is None:
        return width
    # a run of trench cells never leaves the box: the widths inside it are the whole grid's
    sub = np.ascontiguousarray(mask[box])
    out = np.empty(sub.shape, dtype=np.float64)
    _trench_width(sub, resolution_m, np.empty(sub.shape, dtype=np.int32), out)
    width[box] = out
    return width


@njit(cache=True, boundscheck=False, nogil=True)
def _mark_polyline(
    pts: np.ndarray, x_min: float, y_max: float, res: float, half_width: float, out: np.ndarray
) -> None:
    """Mark in ``out`` the cells each segment of ``pts`` crosses (sampled every quarter cell)
    and, with ``half_width`` > 0, every cell whose centre lies within it of the segment (over
    the segment's bounding box only)."""
    rows, cols = out.shape
    n = pts.shape[0]
    for k in range(max(1, n - 1)):
        ax, ay = pts[k, 0], pts[k, 1]
        bx, by = (pts[k + 1, 0], pts[k + 1, 1]) if n > 1 else (ax, ay)
        dx, dy = bx - ax, by - ay
        length = math.sqrt(dx * dx + dy * dy)
        steps = max(1, math.ceil(length / (res / 4)))
        for i in range(steps + 1):
            t = i / steps
            r = math.floor((ax + t * dx - x_min) / res)
            c = math.floor((y_max - (ay + t * dy)) / res)
            if 0 <= r < rows and 0 <= c < cols:
                out[r, c] = True
        if half_width <= 0:
            continue
        denom = dx * dx + dy * dy
        r0 = max(0, math.floor((min(ax, bx) - half_width - x_min) / res))
        r1 = min(rows - 1, math.floor((max(ax, bx) + half_width - x_min) / res))
        c0 = max(0, math.floor((y_max - max(ay, by) - half_width) / res))
        c1 = min(cols - 1, math.floor((y_max - min(ay, by) + half_width) / res))
        for r in range(r0, r1 + 1):
            x = x_min + (r + 0.5) * res
            for c in range(c0, c1 + 1):
                y = y_max - (c + 0.5) * res
                t = 0.0
                if denom > 0:
                    t = ((x - ax) * dx + (y - ay) * dy) / denom
                    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                ex, ey = x - (ax + t * dx), y - (ay + t * dy)
                if math.sqrt(ex * ex + ey * ey) <= half_width + 1e-9:
                    out[r, c] = True


def rasterise_polyline(points_m: np.ndarray, grid: Grid, half_width_m: float = 0.0) -> np.ndarray:
    """Cells crossed by the polyline through ``points_m`` ((N, 2) x, y metres), or whose centre
    lies within ``half_width_m`` of it. Points outside the grid are fine: only the part of the line
    inside the grid marks cells."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    mask = np.zeros(grid.shape, dtype=np.bool_)
    pts = np.ascontiguousarray(pts[np.all(np.isfinite(pts), axis=1)])
    if len(pts) == 0:
        return mask
    _mark_polyline(pts, grid.x_min_m, grid.y_max_m, grid.resolution_m, half_width_m, mask)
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
    first_row: int = 0,
) -> CostMap:
    """Build T for one frame. ``obstacles`` and ``trench`` are (rows, cols) masks; ``roads`` are
    road-centroid polylines in vehicle-frame metres; ``base`` overrides the cross-country cost
    per cell; ``terrain`` is a per-cell :class:`Terrain` classification whose road cells get the
    road cost and whose trench and obstacle cells join the two masks. With ``first_row`` the
    rows before it only lend their obstacles' growth: the map returned starts at that row (the
    clearance band is computed from there, with as many rows before it as the band is wide)."""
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
        if classes.size and (classes.min() < 0 or classes.max() > _LAST_CLASS):
            raise InputError(f"terrain classes must be 0..{_LAST_CLASS} ({list(Terrain)})")
        road |= classes == _ROAD
        tr = tr | (classes == _TRENCH)
        obst = obst | (classes == _OBSTACLE)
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
    if first_row:
        # the rows before the view lent their growth; what follows needs the view only (and the
        # band's width before it: C-space there is what the band of the first rows measures to)
        margin = math.ceil(params.clearance_band_m / grid.resolution_m) + 1
        keep = max(0, first_row - margin) if params.clearance_band_m > 0 else first_row
        cost, road, crossable, obst, grown = (
            a[keep:] for a in (cost, road, crossable, obst, grown)
        )
        first_row -= keep
    clearance = None
    if params.clearance_band_m > 0:
        clearance = near_distance_m(grown, grid.resolution_m, params.clearance_band_m)
        _add_clearance(cost, clearance, grown, params.clearance_band_m,
                       params.clearance_max_cost, params.obstacle)
    else:
        cost[grown] = params.obstacle
    if first_row:
        cost, road, crossable, obst, grown = (
            a[first_row:] for a in (cost, road, crossable, obst, grown)
        )
        clearance = None if clearance is None else clearance[first_row:]
    return CostMap(
        cost=cost,
        road=road,
        trench=crossable & ~grown,
        obstacle=obst,
        cspace=grown,
        clearance_m=clearance,
        clearance_reach_m=params.clearance_band_m if clearance is not None else 0.0,
    )
