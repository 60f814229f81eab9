"""The certificate: does a way exist through a world for the real vehicle, on the truth?

A way is a motion of the **real footprint** (``width`` by ``length`` behind the front axle) that
keeps the **margin** from every obstacle and every trench too wide to cross, for a vehicle that
**drives forward only** and turns **no tighter than its minimum radius** (``wheelbase /
tan(max steer)``, of the rear axle: the bicycle model), from the start pose past every waypoint
in turn **by the tracker's rule** (``augv.core.waypoints``: within the acceptance radius, passed
along the leg, the corner cut; the last by the arrival radius or passed along the last leg) with
the front axle. It takes the true polygons, nothing the vehicle senses, and nothing of the
navigation (no cost map, MDT, planner, guidance or fusion: the import contract in
``pyproject.toml`` holds this module and its kernels to that).

:func:`certify` decides, in this order:

1. **enclosed** (``stop``): the disc inscribed in the body cannot reach some waypoint's region.
   On exact polygons (:func:`_enclosed`): the free space of the disc's centre is the box less
   the blocking outlines grown by the disc's radius and the margin (less
   :data:`PROOF_SLACK_M`), a waypoint's region every point where the front axle could pass it,
   grown by the distance from the disc's centre to the front axle; when the start's piece of
   free space does not meet it, no motion of any kind passes that waypoint. No resolution
   limits this verdict. (The grids of :func:`_fields`, over-approximating both by half a cell
   diagonal, only guide and prune the search.)
2. **path** (``arrive``): a lattice search (:func:`augv.world.generate.lattice.search`) finds
   motions that keep the margin and pass every waypoint, and an independent check confirms them:
   shapely's distance from the footprint to the true polygons every :data:`CHECK_STEP_M` of the
   front axle's path (the least is the file's ``min_clearance_m``), and
   :class:`augv.core.waypoints.WaypointTracker` itself passing every waypoint along it.
3. **search** (``stop``): the search exhausts the lattice at each resolution of
   :data:`PASSES`: no way was found. This is the one verdict a resolution limits: a way that
   needs the heading finer than the last pass's bins, or positions between its cells (a gap a
   few millimetres wider than the body and its margins, met at an angle that is no bin) is not
   found.
4. **unknown**: a search ran out of its budget; the generator draws such a world again.

The search stays within the box round everything (obstacles, route, start) grown by
:data:`PAD_M`; the box of the enclosed test is larger still (by the body's reach), with free
space all round the obstacles, so its verdict holds on the unbounded plane.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
import structlog
from shapely.geometry import Polygon

from augv.core.distance import distance_m
from augv.core.geodesy import LocalFrame
from augv.core.route import LocalRoute
from augv.core.waypoints import WaypointConfig, WaypointTracker
from augv.world.generate import lattice

CHECK_STEP_M = 0.05  # the independent check's spacing along the path
EVIDENCE_STEP_M = 2.0  # the path in the file: a pose this often
FIELD_RES_M = 0.5  # the grid of the search's guess and of its pruning
FAR_RES_M = 0.25  # the grid of the search's quick test that nothing is near
CHOP_M = 4.0  # pieces larger than this are cut (their boxes find them for the kernels)
PAD_M = 25.0  # the search's box beyond everything: room for two turns and the body
PROOF_SLACK_M = 1e-6  # the enclosed test grows by this less: an exact fit is never refused


@dataclass(frozen=True)
class Vehicle:
    """What the certificate knows of the vehicle (``[vehicle]``, ``[cspace]``, ``[sim_vcu]``)."""

    width_m: float = 3.0
    length_m: float = 5.0  # behind the front axle
    wheelbase_m: float = 3.5
    max_steer_deg: float = 30.0
    margin_m: float = 0.3
    crossable_trench_width_m: float = 1.0

    @property
    def min_radius_m(self) -> float:
        """The rear axle's tightest turn."""
        return self.wheelbase_m / math.tan(math.radians(self.max_steer_deg))

    def disc(self) -> tuple[float, float]:
        """The disc inscribed in the body: (its centre's distance behind the front axle, its
        radius), the centre as near the rear axle as the body allows."""
        hw, length = self.width_m / 2, self.length_m
        if length >= 2 * hw:
            return min(max(self.wheelbase_m, hw), length - hw), hw
        return length / 2, length / 2


@dataclass(frozen=True)
class Rule:
    """The tracker's waypoint rule (``[waypoints]``)."""

    acceptance_radius_m: float = 4.0
    arrival_radius_m: float = 4.0
    start_radius_m: float = 20.0
    corner_zone_m: float = 15.0


@dataclass(frozen=True)
class Problem:
    """A world as the certificate takes it: the outlines the body must keep the margin from
    (obstacles and the trenches too wide to cross, each an (k, 2) array, world frame), the
    start (front axle x, y and yaw in radians), the route's points (n, 2)."""

    blocking: tuple[np.ndarray, ...]
    start: tuple[float, float, float]
    route: np.ndarray
    vehicle: Vehicle = Vehicle()
    rule: Rule = Rule()


@dataclass(frozen=True)
class Resolution:
    """One pass of the search: cell size, heading bins, the straight motions' lengths, the
    arcs' radii in minimum radii, the guess's weight, the expansion budget, and the distance
    from every obstacle beyond which states are told apart on twice the cell and bin (0:
    nowhere)."""

    name: str
    cell_m: float
    headings: int
    straights_m: tuple[float, ...]
    radii: tuple[float, ...]
    weight: float
    max_expansions: int
    merge_far_m: float = 0.0


PASSES = (
    Resolution("0.5 m, 5°", 0.5, 72, (0.75, 2.0), (1.0, 2.0, 4.0), 2.0, 500_000),
    # 6 m and more from every obstacle (twice the body's reach) on the first pass's lattice
    Resolution("0.25 m, 2.5°", 0.25, 144, (0.4, 1.0), (1.0, 1.5, 3.0), 1.5, 2_500_000, 6.0),
)


@dataclass(frozen=True)
class Certificate:
    """The verdict (``arrive``, ``stop`` or ``unknown``), how it was reached (``path``,
    ``enclosed``, ``search``, ``budget``), and its figures: the path (front axle x, y, yaw
    every :data:`CHECK_STEP_M`), its length, the least clearance along it, the waypoint the disc
    cannot reach (enclosed), the search's expansions in all, the resolution that decided."""

    verdict: str
    method: str
    path: np.ndarray
    path_length_m: float | None
    min_clearance_m: float | None
    waypoint: int | None
    expansions: int
    resolution: str
    seconds: float

    def evidence(self, step_m: float = EVIDENCE_STEP_M) -> list[list[float]]:
        """The path as [x, y, yaw_deg] about every ``step_m`` of the front axle (and its end),
        rounded to the millimetre and the hundredth of a degree."""
        if len(self.path) == 0:
            return []
        d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.path[:, :2], axis=0).T))])
        keep = [0]
        for i in range(1, len(d)):
            if d[i] - d[keep[-1]] >= step_m:
                keep.append(i)
        if keep[-1] != len(d) - 1:
            keep.append(len(d) - 1)
        return [[round(float(self.path[i, 0]), 3), round(float(self.path[i, 1]), 3),
                 round(math.degrees(float(self.path[i, 2])), 2)] for i in keep]


class CertificateError(RuntimeError):
    """The independent check refused a path the search found: a defect, never a verdict."""


# --- the world's pieces -----------------------------------------------------------------------


def convex_pieces(outlines: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Each outline as convex pieces, counter-clockwise, no closing vertex: a convex outline is
    its own piece, any other is cut into triangles (constrained Delaunay: exactly its area)."""
    pieces: list[np.ndarray] = []
    for outline in outlines:
        poly = shapely.make_valid(Polygon(outline))
        parts = getattr(poly, "geoms", [poly])
        for part in parts:
            if not isinstance(part, Polygon) or part.area <= 0.0:
                continue
            if part.convex_hull.area - part.area <= 1e-9 * max(1.0, part.area):
                pieces.append(_ccw(np.asarray(part.convex_hull.exterior.coords)[:-1]))
                continue
            tris = shapely.constrained_delaunay_triangles(part)
            for tri in tris.geoms:
                if tri.area > 0.0:
                    pieces.append(_ccw(np.asarray(tri.exterior.coords)[:-1]))
    return pieces


def chop(pieces: list[np.ndarray], size_m: float = CHOP_M) -> list[np.ndarray]:
    """Each piece larger than ``size_m`` across cut by a grid of that spacing into convex
    pieces (a convex piece and a square meet in a convex piece): a long wall at an angle keeps
    its neighbourhood to itself instead of a box as large as its length."""
    out: list[np.ndarray] = []
    for p in pieces:
        lo, hi = p.min(axis=0), p.max(axis=0)
        if max(hi - lo) <= size_m:
            out.append(p)
            continue
        poly = Polygon(p)
        x0, y0 = np.floor(lo / size_m) * size_m
        for gx in np.arange(x0, hi[0], size_m):
            for gy in np.arange(y0, hi[1], size_m):
                part = poly.intersection(shapely.box(gx, gy, gx + size_m, gy + size_m))
                if isinstance(part, Polygon) and part.area > 1e-12:
                    q = np.asarray(part.exterior.coords)[:-1]
                    out.append(_ccw(q))
    return out


def _ccw(p: np.ndarray) -> np.ndarray:
    area2 = float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
    return np.ascontiguousarray(p if area2 > 0 else p[::-1], dtype=np.float64)


@dataclass(frozen=True)
class Pieces:
    """Convex pieces packed for the kernels, with the uniform grid that finds them."""

    vx: np.ndarray
    vy: np.ndarray
    start: np.ndarray
    bbox: np.ndarray
    grid: np.ndarray
    cells: np.ndarray
    items: np.ndarray

    @classmethod
    def pack(cls, pieces: list[np.ndarray], bounds: tuple[float, float, float, float],
             reach_m: float, size_m: float = 4.0) -> Pieces:
        x0, y0, x1, y1 = bounds
        gnx = max(1, math.ceil((x1 - x0) / size_m))
        gny = max(1, math.ceil((y1 - y0) / size_m))
        lists: list[list[int]] = [[] for _ in range(gnx * gny)]
        start = [0]
        bbox = []
        for i, p in enumerate(pieces):
            start.append(start[-1] + len(p))
            lo, hi = p.min(axis=0), p.max(axis=0)
            bbox.append([lo[0], lo[1], hi[0], hi[1]])
            c0 = max(0, math.floor((lo[0] - reach_m - x0) / size_m))
            c1 = min(gnx - 1, math.floor((hi[0] + reach_m - x0) / size_m))
            r0 = max(0, math.floor((lo[1] - reach_m - y0) / size_m))
            r1 = min(gny - 1, math.floor((hi[1] + reach_m - y0) / size_m))
            for r in range(r0, r1 + 1):
                for c in range(c0, c1 + 1):
                    lists[r * gnx + c].append(i)
        verts = np.concatenate(pieces) if pieces else np.zeros((0, 2))
        cells = np.zeros(len(lists) + 1, np.int64)
        cells[1:] = np.cumsum([len(li) for li in lists])
        items = np.asarray([i for li in lists for i in li], np.int64)
        return cls(np.ascontiguousarray(verts[:, 0]), np.ascontiguousarray(verts[:, 1]),
                   np.asarray(start, np.int64), np.asarray(bbox, np.float64).reshape(-1, 4),
                   np.array([x0, y0, size_m, gnx, gny], np.float64), cells, items)


# --- the fields of the enclosed test and of the guess -----------------------------------------


@dataclass(frozen=True)
class Fields:
    origin: tuple[float, float]
    res: float
    free: np.ndarray  # (ny, nx): the disc's centre may be here (over-approximated)
    reach: np.ndarray  # (n, ny, nx): the disc can reach waypoint k's region from here
    heur: np.ndarray  # (n, ny, nx): distance to waypoint k's region (the guess)

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.origin[1]) / self.res), int((x - self.origin[0]) / self.res)


def _fields(problem: Problem, union: shapely.Geometry, bounds: tuple[float, float, float, float],
            first: tuple[float, float], res: float = FIELD_RES_M) -> Fields:
    v = problem.vehicle
    c_off, r_disc = v.disc()
    half = res * math.sqrt(2.0) / 2
    x0, y0, x1, y1 = bounds
    nx, ny = math.ceil((x1 - x0) / res), math.ceil((y1 - y0) / res)
    xs = x0 + (np.arange(nx) + 0.5) * res
    ys = y0 + (np.arange(ny) + 0.5) * res
    gx, gy = np.meshgrid(xs, ys)
    grow = r_disc + v.margin_m - half
    if union.is_empty:
        free = np.ones((ny, nx), bool)
    else:
        blocked = union.buffer(grow, quad_segs=8) if grow > 0 else union
        shapely.prepare(blocked)
        free = ~shapely.contains_xy(blocked, gx, gy) if grow > 0 else ~shapely.intersects_xy(
            blocked, gx, gy)
    pts = problem.route
    n = len(pts)
    rule = problem.rule
    reach = np.zeros((n, ny, nx), bool)
    heur = np.zeros((n, ny, nx), np.float64)
    for k in range(n):
        last = k == n - 1
        radius = rule.arrival_radius_m if last else rule.acceptance_radius_m
        a = np.asarray(first) if k == 0 else pts[k - 1]
        b = pts[k]
        length = float(np.hypot(*(b - a)))
        near = np.hypot(gx - b[0], gy - b[1])
        if length > 0:
            s = ((gx - a[0]) * (b[0] - a[0]) + (gy - a[1]) * (b[1] - a[1])) / length
        else:
            s = np.full_like(gx, np.inf)
        beyond = length if last else max(0.0, length - rule.corner_zone_m)
        proof = (near <= radius + c_off + half) | (s >= beyond - c_off - half)
        guess = (near <= radius + c_off) | (s >= length - c_off)
        reach[k] = np.isfinite(lattice.grid_distance(free, proof, res))
        heur[k] = lattice.grid_distance(free, guess, res)
    return Fields((x0, y0), res, free, reach, heur)


def _enclosed(problem: Problem, union: shapely.Geometry, box: tuple[float, float, float, float],
              first: tuple[float, float], k0: int, centre: tuple[float, float]) -> int | None:
    """The first waypoint (from ``k0``) whose region the disc inscribed in the body cannot
    reach from ``centre``, on exact polygons: the free space of the disc's centre is the box
    less the blocking outlines grown by the disc's radius and the margin (less
    :data:`PROOF_SLACK_M`; shapely's arcs lie inside the true ones: never less free space than
    there is); a waypoint's region is where
    the front axle could pass it, grown by the disc's distance from the front axle. None when
    every one is reachable."""
    v = problem.vehicle
    c_off, r_disc = v.disc()
    outer = shapely.box(*box)
    free = outer if union.is_empty else outer.difference(
        union.buffer(r_disc + v.margin_m - PROOF_SLACK_M, quad_segs=16))
    point = shapely.Point(centre)
    parts = [p for p in getattr(free, "geoms", [free]) if p.distance(point) <= 1e-9]
    if not parts:
        return k0
    mine = parts[0]
    pts, rule = problem.route, problem.rule
    n = len(pts)
    far = 2.0 * math.hypot(box[2] - box[0], box[3] - box[1])
    for k in range(k0, n):
        last = k == n - 1
        radius = rule.arrival_radius_m if last else rule.acceptance_radius_m
        a = np.asarray(first) if k == 0 else pts[k - 1]
        b = pts[k]
        region = shapely.Point(b).buffer(radius + c_off, quad_segs=16)
        length = float(np.hypot(*(b - a)))
        if length > 0:
            u = (b - a) / length
            nrm = np.array([-u[1], u[0]])
            beyond = length if last else max(0.0, length - rule.corner_zone_m)
            o = a + (beyond - c_off) * u
            region = region.union(Polygon([o - far * nrm, o + far * u - far * nrm,
                                           o + far * u + far * nrm, o + far * nrm]))
        else:
            region = outer
        if not mine.intersects(region):
            return k
    return None


# --- the certificate --------------------------------------------------------------------------


def _far(union: shapely.Geometry, box: tuple[float, float, float, float],
         res: float = FAR_RES_M) -> np.ndarray:
    """A lower bound of the distance from any point of each cell to the blocking outlines: the
    distance between the cell's centre and the nearest centre of a cell an outline reaches,
    less a cell's diagonal (the search's quick test that nothing is near)."""
    x0, y0, x1, y1 = box
    nx, ny = math.ceil((x1 - x0) / res), math.ceil((y1 - y0) / res)
    if union.is_empty:
        return np.full((ny, nx), np.inf)
    gx, gy = np.meshgrid(x0 + (np.arange(nx) + 0.5) * res, y0 + (np.arange(ny) + 0.5) * res)
    # every cell an outline reaches has its centre within half a diagonal of it (the arcs'
    # polygons drawn round the true circles, so that none is missed)
    grown = union.buffer(res * math.sqrt(2.0) / 2 / math.cos(math.pi / 32), quad_segs=8)
    shapely.prepare(grown)
    blocked = shapely.contains_xy(grown, gx, gy)
    return np.maximum(distance_m(blocked, res) - res * math.sqrt(2.0), 0.0)


def _bounds(problem: Problem, pieces: list[np.ndarray], pad: float) -> tuple[float, ...]:
    v = problem.vehicle
    x, y, yaw = problem.start
    pts = [problem.route, np.array([[x, y], [x - v.wheelbase_m * math.cos(yaw),
                                              y - v.wheelbase_m * math.sin(yaw)]])]
    pts += pieces
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0) - pad, allp.max(axis=0) + pad
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def certify(problem: Problem, passes: Sequence[Resolution] = PASSES) -> Certificate:
    """Decide the world (module docstring)."""
    t0 = time.perf_counter()
    v = problem.vehicle
    rule = problem.rule
    pieces = chop(convex_pieces(problem.blocking))
    polys = [Polygon(p) for p in problem.blocking]
    union = shapely.union_all(polys) if polys else Polygon()
    pad = max(PAD_M, 2 * (v.min_radius_m + v.width_m) + v.length_m)
    bounds = _bounds(problem, pieces, pad)
    reach_m = max(v.wheelbase_m, v.length_m - v.wheelbase_m) + v.width_m
    fbounds = (bounds[0] - reach_m, bounds[1] - reach_m, bounds[2] + reach_m,
               bounds[3] + reach_m)
    x, y, yaw = problem.start
    pts = np.ascontiguousarray(problem.route, dtype=np.float64)
    n = len(pts)
    if not 2 <= n < 127:
        raise ValueError(f"a route of {n} points: the certificate takes 2 to 126")
    first = (float(x), float(y))

    def done(verdict: str, method: str, **kw: object) -> Certificate:
        base: dict[str, object] = dict(path=np.zeros((0, 3)), path_length_m=None,
                                       min_clearance_m=None, waypoint=None, expansions=0,
                                       resolution="")
        base.update(kw)
        return Certificate(verdict, method, seconds=time.perf_counter() - t0,
                           **base)  # type: ignore[arg-type]

    outline = _footprint(np.array([[x, y, yaw]]), v)[0]
    if polys and shapely.distance(outline, union) < v.margin_m - lattice.TOL:
        return done("stop", "start", min_clearance_m=float(shapely.distance(outline, union)))
    k0 = lattice.first_index(pts, x, y, rule.acceptance_radius_m, rule.arrival_radius_m,
                             rule.start_radius_m, rule.corner_zone_m)
    c_off, _ = v.disc()
    e = v.wheelbase_m - c_off  # the disc's centre ahead of the rear axle
    rx, ry = x - v.wheelbase_m * math.cos(yaw), y - v.wheelbase_m * math.sin(yaw)
    centre = (rx + e * math.cos(yaw), ry + e * math.sin(yaw))
    missed = _enclosed(problem, union, fbounds, first, k0, centre)
    if missed is not None:
        return done("stop", "enclosed", waypoint=missed)
    fields = _fields(problem, union, fbounds, first)
    max_sag = 0.01
    packed = Pieces.pack(pieces, bounds, v.margin_m + max_sag + 1.0)
    tail = np.array([float(np.hypot(*np.diff(pts[k:], axis=0).T).sum()) for k in range(n)])
    total = 0
    body = np.array([v.wheelbase_m, v.wheelbase_m - v.length_m, v.width_m / 2, v.margin_m])
    far = _far(union, fbounds)
    for res in passes:
        kappas = np.array([1.0 / (v.min_radius_m * m) for m in res.radii])
        dth = 2 * math.pi / res.headings
        headings = np.append(np.arange(res.headings) * dth, yaw % (2 * math.pi))
        table = lattice.motion_table(headings, res.headings, kappas,
                                     np.array(res.straights_m), body)
        status, goal, expansions, nodes, motions = lattice.search(
            np.array([rx, ry, yaw]), k0, pts, np.array(first), np.array(
                [rule.acceptance_radius_m, rule.arrival_radius_m, rule.corner_zone_m]), e,
            packed.vx, packed.vy, packed.start, packed.bbox, packed.grid, packed.cells,
            packed.items, np.array(bounds), np.array([fbounds[0], fbounds[1], fields.res]),
            fields.heur, fields.reach, tail, res.headings, res.cell_m, *table, far,
            np.array([fbounds[0], fbounds[1], FAR_RES_M]), res.merge_far_m, res.weight,
            res.max_expansions)
        total += expansions
        if status == lattice.FOUND:
            path = _dense(nodes, motions, goal, v)
            clearance = _check(path, problem, polys)
            return done("arrive", "path", path=path, path_length_m=_length(path),
                        min_clearance_m=clearance, expansions=total, resolution=res.name)
        if status == lattice.BUDGET:
            return done("unknown", "budget", expansions=total, resolution=res.name)
    return done("stop", "search", expansions=total, resolution=passes[-1].name)


def _footprint(front: np.ndarray, v: Vehicle) -> np.ndarray:
    """Footprint polygons for front-axle poses (m, 3)."""
    c, s = np.cos(front[:, 2]), np.sin(front[:, 2])
    hw = v.width_m / 2
    lx = np.array([0.0, -v.length_m, -v.length_m, 0.0])
    ly = np.array([hw, hw, -hw, -hw])
    xs = front[:, :1] + c[:, None] * lx - s[:, None] * ly
    ys = front[:, 1:2] + s[:, None] * lx + c[:, None] * ly
    return shapely.polygons(np.stack([xs, ys], axis=2))


def _dense(nodes: np.ndarray, motions: np.ndarray, goal: int, v: Vehicle) -> np.ndarray:
    """The front axle's poses every :data:`CHECK_STEP_M` along the motions to ``goal``."""
    chain = []
    i = goal
    while i > 0:
        chain.append(i)
        i = int(nodes[i, 3])
    chain.reverse()
    x, y, th = nodes[0, 0], nodes[0, 1], nodes[0, 2]
    out = [np.array([[x, y, th]])]
    for j in chain:
        kappa, length = motions[j]
        m = max(1, math.ceil(abs(length) / CHECK_STEP_M))
        s = np.linspace(0.0, length, m + 1)[1:]
        if kappa == 0.0:
            t = np.full_like(s, th)
            xs, ys = x + s * math.cos(th), y + s * math.sin(th)
        else:
            t = th + kappa * s
            xs = x + (np.sin(t) - math.sin(th)) / kappa
            ys = y - (np.cos(t) - math.cos(th)) / kappa
        out.append(np.stack([xs, ys, t], axis=1))
        x, y, th = nodes[j, 0], nodes[j, 1], nodes[j, 2]
    rear = np.concatenate(out)
    front = rear.copy()
    front[:, 0] += v.wheelbase_m * np.cos(rear[:, 2])
    front[:, 1] += v.wheelbase_m * np.sin(rear[:, 2])
    front[:, 2] = np.remainder(rear[:, 2] + math.pi, 2 * math.pi) - math.pi
    return front


def _length(path: np.ndarray) -> float:
    return float(np.hypot(*np.diff(path[:, :2], axis=0).T).sum())


def _check(path: np.ndarray, problem: Problem, polys: list[Polygon]) -> float | None:
    """The independent check of a path the search found: its least clearance (shapely, every
    sample), the waypoints passed by the tracker itself. Raises :class:`CertificateError`."""
    v = problem.vehicle
    clearance: float | None = None
    if polys:
        clearance = _least_clearance(_footprint(path, v), polys)
        if clearance < v.margin_m - 1e-6:
            raise CertificateError(
                f"the path found comes {clearance:.4f} m near an obstacle: the margin is "
                f"{v.margin_m} m")
    pts = problem.route
    rule = problem.rule
    route = LocalRoute(LocalFrame(0.0, 0.0), pts[:, 0].copy(), pts[:, 1].copy(),
                       (None,) * len(pts), np.full(len(pts), np.nan), "<certificate>")
    cfg = WaypointConfig(
        acceptance_radius_m=rule.acceptance_radius_m, arrival_radius_m=rule.arrival_radius_m,
        start_radius_m=rule.start_radius_m, corner_zone_m=rule.corner_zone_m)

    def tracker_of() -> WaypointTracker:
        # a check, not a drive: its waypoint events would be thousands of log lines a campaign
        return WaypointTracker(route, cfg, logger=_QUIET)

    coarse = np.concatenate([path[::10], path[-1:]])  # every 0.5 m, then every sample
    if not _tracker_arrives(tracker_of(), coarse) and not _tracker_arrives(tracker_of(), path):
        raise CertificateError(
            f"the path found does not pass all {len(pts)} waypoints by the tracker's rule")
    return clearance


def _least_clearance(bodies: np.ndarray, polys: list[Polygon]) -> float:
    """The least distance of the footprints to the polygons: the least over the pairs within
    1 m, else within 5 m (found through the tree), else the nearest of all."""
    tree = shapely.STRtree(polys)
    for near in (1.0, 5.0):
        a, b = tree.query(bodies, predicate="dwithin", distance=near)
        if len(a):
            return float(shapely.distance(bodies[a], np.asarray(polys, dtype=object)[b]).min())
    _, dist = tree.query_nearest(bodies, return_distance=True, all_matches=False)
    return float(dist.min())


_QUIET = structlog.wrap_logger(structlog.ReturnLogger(),
                               wrapper_class=structlog.make_filtering_bound_logger(logging.CRITICAL))


def _tracker_arrives(tracker: WaypointTracker, path: np.ndarray) -> bool:
    """Does the tracker arrive when fed the front axle's poses along ``path``?"""
    return any(tracker.update(float(x), float(y), float(yaw)).arrived for x, y, yaw in path)
