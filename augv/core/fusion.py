"""Laser fusion with memory: scans -> a rolling local map -> the grid of terrain classes.

Every frame :func:`fusion_update` moves the vehicle by dead reckoning (see
:mod:`augv.core.odometry`), integrates the new laser scans into a local map fixed to the ground,
and :func:`sample_grid` samples that map into the vehicle-frame grid of :class:`Terrain` classes
that :func:`augv.core.costmap.build_cost_map` takes as ``terrain=``. The memory is what lets a
trench that only the pitched scanner's line saw a few metres ahead stay known while the vehicle
drives onto it.

**The map.** A square of ``map_cells`` x ``map_cells`` cells of ``map_resolution_m`` in the
odometry frame, axis-aligned with it; cell ``(X, Y)`` covers ``x`` in ``[X*res, (X+1)*res)`` and
``y`` in ``[Y*res, (Y+1)*res)`` counted from the state's lattice origin (see
:func:`new_fusion_state`). The window of cells held, ``X0 .. X0+map_cells-1`` by
``Y0 .. Y0+map_cells-1``, follows the vehicle: ``X0`` becomes ``floor(x / res) - map_cells // 2``
whenever that differs from it by :data:`RECENTRE_CELLS` (8) or more, likewise ``Y0``. It is
stored as a ring (cell ``(X, Y)`` at ``(X mod n, Y mod n)``), so following the vehicle only
forgets the rows and columns that leave the window; nothing is copied or resampled, so an
observation stays exactly where it was seen. Each cell holds the time of the last obstacle hit,
the highest obstacle return seen there, and the time of the last trench observation.

**Beams** (exact rules, per beam, with the scanner's pose at the scan's ``host_time``; the
vehicle is taken to be level on a flat ground plane z = 0, since nothing measures its pitch or
roll). A return at range ``r`` lies at ``P = O + r*d`` (``O`` the scanner origin, ``d`` the unit
beam direction, both in the odometry frame with z up); ``z`` is its height above the ground plane.

- *bad* (ignored, counted): a non-finite angle; a ``VALID`` beam whose range is NaN, infinite,
  negative or above 1000 m; a reason code that is no :class:`BeamReason`.
- *unmeasured* (ignored, counted): the error codes that say nothing about what is there (dazzle,
  low signal, overflow, read error, other codes).
- *near* (ignored, counted): a ``VALID`` range below ``range_min_m``.
- *no return*: ``NO_RETURN`` or ``MAX_EXCEEDED``, or a ``VALID`` range above ``range_max_m``:
  nothing within the window.
- a return within the window is an *overhang* if ``z > clearance_height_m`` (the vehicle passes
  under it: not an obstacle), an *obstacle* if ``z > obstacle_height_m``, *ground* if
  ``z >= -trench_depth_m``, else *below ground*.

Then, for each scan in time order (scans of one frame sorted by ``host_time``, then name), first
every beam clears and then every beam marks, so the hits of a scan win over its own clearing:

1. *Clearing.* A beam passed freely through every cell its ground projection crossed between
   ``range_min_m`` and its return (the return's own cell excluded) or, with no return, the end of
   the window (included). It clears the obstacle of such a cell if its highest point over the
   cell is at most the cell's highest obstacle return + ``clear_tolerance_m``: obstacles stand on
   the ground, so a beam that crossed the cell no higher than where something was seen
   contradicts it, while one that was higher anywhere over the cell may have passed over it (over
   its top, or over the part of the cell it does not fill). The tolerance lets a near-horizontal
   scanner clear what it saw itself: its beams cross a cell at nearly the height of their
   returns. A ground return clears the trench of its own cell.
2. *Marking.* An obstacle return marks its cell: time = ``host_time``, height = the highest
   obstacle return seen in the cell since it was last cleared or aged out. A below-ground return
   marks as trench every cell the beam's ground projection crosses from where the beam crossed
   the ground plane (the edge where it left the ground) to the return (where it came back): that
   ground is missing. A downward beam with no return whose ground crossing lies within its range
   window is a drop-off: it marks from the ground crossing to the end of the window, at most
   ``dropoff_length_m`` further along the ground.

A return lies on the surface of what it hit, and the solid lies beyond it along the beam: its
cell is the one 1 mm (:data:`SURFACE_M`) further along, and a trench mark ends 1 mm before it, so
a wall or a box face on a cell boundary belongs to the cell behind the boundary.

**Memory.** An obstacle or trench mark is kept while ``now - t_mark <= memory_s``; after that it
is forgotten. The memory ages only while the vehicle moves: over an update in which it stands
still (speed below :data:`STILL_MPS` and yaw rate below :data:`STILL_RPS`) every mark's time
moves on with the clock. A cell beside or under the vehicle, out of every scanner's view, cannot
be seen again until it moves, and a vehicle stopped at ``NO_PATH`` beside a ditch forgot it after
``memory_s``, found a path through it and drove in (332 of the 412 contacts of a 2000-run
campaign, each after about 20 s of ``NO_PATH``). What is in view is still cleared by the beams
that pass through it. Dead reckoning that cannot be trusted (a gap between frames longer than
``max_odometry_gap_s``, or bad speed or yaw rate for longer than that) clears the whole map.

**Sampling** (:func:`sample_grid`): each grid cell takes the map cell containing its centre:
``OBSTACLE`` if that cell has a live obstacle mark, else ``TRENCH`` if it has a live trench mark,
else ``CROSS_COUNTRY`` (also for unseen cells and cells outside the window). Roads come from the
road centroids (:mod:`augv.core.roads`), not from the lasers.

**Scans** are left out, and counted per scanner in the report and in the state's totals, when
they are older than their scanner's ``max_age_s`` (stale), newer than the frame (from the
future), not newer than the last scan used from that scanner (repeated), or malformed (arrays that
are not 1-D numbers of one length, no beams, more than 100 000 beams, a non-finite time). Nothing
in a scan makes :func:`fusion_update` raise.

**Limits.** The ground is taken to be the plane z = 0 under a level vehicle: a slope or the
vehicle's own pitch moves the pitched scanner's line and the heights it reads (``trench_depth_m``
must exceed both, and the ground's roughness). A trench is seen only by beams that meet its far
wall more than ``trench_depth_m`` down: those whose ground crossing lies within
``width - trench_depth_m / slope`` of its near edge (``slope``: how far the beam drops per metre
it advances across the trench, tan 20° = 0.36 for the default ``terrain`` mount looking at a
trench across its path), i.e. for a 0.8 m trench the line
must land on its first 0.39 m in some frame; with one scan per scanner per frame (the newest)
that is certain up to 3.9 m/s at 10 Hz, and trenches narrower than 0.41 m are not seen at all
(the vehicle spans up to 1 m). Near a trench's ends the beams meet its side walls too shallow to
tell from ground, so its corners can be missed by a cell or two. Memory is timed while the vehicle
moves: what only the pitched line saw is forgotten ``memory_s`` of motion after it was seen.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from augv.core.config import spec
from augv.core.costmap import Terrain
from augv.core.errors import ConfigError, InputError
from augv.core.grid import Grid
from augv.core.mounts import MountPose, ScannerConfig
from augv.core.odometry import Pose2D, PoseHistory, PoseSample, advance
from augv.core.protocols.scan import BeamReason, Scan

# a return lies on the surface of what it hit, which lies beyond it along the beam: the return
# counts in the cell this far past it, so a surface on a cell boundary (a wall, a box's face)
# belongs to the cell of the solid behind it and not to the free cell in front
SURFACE_M = 1e-3
# the window follows the vehicle in steps of at least this many cells: forgetting a strip of
# columns costs about as much as forgetting one (see _scroll)
RECENTRE_CELLS = 8
ABSURD_RANGE_M = 1000.0
MAX_BEAMS = 100_000

# beam kinds (kernel-internal)
_BAD, _UNMEASURED, _NEAR, _NO_RETURN, _OVERHANG, _OBSTACLE, _GROUND, _BELOW = range(8)
# the clearing walks blocks of 16 x 16 cells first and the cells only of blocks with an obstacle
_BLOCK_SHIFT = 4
_BLOCK = 1 << _BLOCK_SHIFT
# counter slots, in BeamCounts field order
_N_COUNTS = 9

_VALID = int(BeamReason.VALID)
_NO_RETURN_CODE = int(BeamReason.NO_RETURN)
_MAX_EXCEEDED = int(BeamReason.MAX_EXCEEDED)
_LAST_REASON = int(max(BeamReason))


@dataclass(frozen=True)
class FusionConfig:
    """The ``[fusion]`` section: how returns are classified and how long the map remembers."""

    obstacle_height_m: float = field(
        default=0.3, metadata=spec(min=0.01, max=5.0, doc="a return higher is an obstacle")
    )
    clearance_height_m: float = field(
        default=3.0, metadata=spec(min=0.1, max=20.0, doc="a return higher is an overhang")
    )
    trench_depth_m: float = field(
        default=0.15, metadata=spec(min=0.01, max=5.0, doc="a return deeper: missing ground")
    )
    clear_tolerance_m: float = field(
        default=0.02,
        metadata=spec(
            min=0.0, max=1.0,
            doc="beams this little above an obstacle's top still clear it; must exceed "
            "map_resolution_m * 1.42 * sin(pitch) of the obstacle scanner",
        ),
    )
    dropoff_length_m: float = field(
        default=2.0,
        metadata=spec(min=0.0, max=100.0, doc="trench marked past a downward beam's ground point"),
    )
    memory_s: float = field(
        default=20.0, metadata=spec(min=0.0, max=3600.0, doc="marks older than this are forgotten")
    )
    map_resolution_m: float = field(default=0.2, metadata=spec(min=0.02, max=2.0))
    map_cells: int = field(
        default=256,
        metadata=spec(choices=(64, 128, 256, 512, 1024, 2048), doc="cells per side of the map"),
    )
    pose_history_s: float = field(
        default=2.0, metadata=spec(min=0.1, max=60.0, doc="past poses kept for late observations")
    )
    max_odometry_gap_s: float = field(
        default=0.5, metadata=spec(min=0.01, max=10.0, doc="longer without odometry: map cleared")
    )
    max_speed_mps: float = field(default=30.0, metadata=spec(min=0.1, max=100.0))
    max_yaw_rate_rps: float = field(default=3.0, metadata=spec(min=0.01, max=20.0))

    def check(self, where: str) -> None:
        if self.clearance_height_m <= self.obstacle_height_m:
            raise ConfigError(
                f"{where}: key 'clearance_height_m' = {self.clearance_height_m!r} is invalid: "
                f"allowed is a number > obstacle_height_m ({self.obstacle_height_m})"
            )

    @property
    def map_half_width_m(self) -> float:
        return self.map_cells * self.map_resolution_m / 2

    def check_setup(self, grid: Grid, scanners: Mapping[str, ScannerConfig], where: str) -> None:
        """Combinations with the grid and the scanners: the window, re-centred on the vehicle,
        must hold every grid cell in any heading, and the pose history must reach back as far as
        the oldest scan a scanner accepts."""
        reach = max(
            math.hypot(x, y)
            for x in (grid.x_min_m, grid.x_max_m)
            for y in (grid.y_min_m, grid.y_max_m)
        )
        # the vehicle is up to RECENTRE_CELLS off the window's centre cell
        usable = self.map_half_width_m - (RECENTRE_CELLS + 1) * self.map_resolution_m
        if reach > usable:
            raise ConfigError(
                f"{where}: key 'map_cells' = {self.map_cells} is invalid: the map "
                f"({self.map_cells} x {self.map_resolution_m} m) must reach the grid's far corner "
                f"{reach:.2f} m away in any heading: allowed is map_cells * map_resolution_m / 2 "
                f"- {RECENTRE_CELLS + 1} * map_resolution_m >= {reach:.2f}"
            )
        for name, sc in scanners.items():
            if sc.max_age_s > self.pose_history_s:
                raise ConfigError(
                    f"{where}: key 'pose_history_s' = {self.pose_history_s!r} is invalid: "
                    f"allowed is a number >= the max_age_s of scanner '{name}' ({sc.max_age_s})"
                )


class ScanStatus(enum.StrEnum):
    USED = "used"
    MISSING = "missing"  # a configured scanner with no scan this frame
    STALE = "stale"  # older than the scanner's max_age_s
    FUTURE = "future"  # host_time after the frame time
    REPEATED = "repeated"  # not newer than the last scan used from this scanner
    MALFORMED = "malformed"
    UNKNOWN = "unknown"  # a scan from a scanner that is not configured


class OdometryStatus(enum.StrEnum):
    OK = "ok"
    FIRST = "first"  # the first update: the odometry frame starts here
    HELD = "held"  # bad speed or yaw rate: the last good values carried the vehicle
    RESET = "reset"  # dead reckoning could not be trusted: the map was cleared
    TIME_BACK = "time_back"  # now_s before the last update: nothing done
    BAD_TIME = "bad_time"  # now_s not finite: nothing done


@dataclass(frozen=True)
class BeamCounts:
    """What the beams of one scan were (see the module docstring for the rules)."""

    bad: int = 0
    unmeasured: int = 0
    near: int = 0
    no_return: int = 0
    overhang: int = 0
    obstacle: int = 0
    ground: int = 0
    below_ground: int = 0
    dropoff: int = 0  # downward no-return beams marked as a drop-off (also counted in no_return)


@dataclass(frozen=True)
class ScanReport:
    status: ScanStatus
    age_s: float = math.nan
    beams: int = 0
    counts: BeamCounts = field(default_factory=BeamCounts)
    reason: str = ""  # why a malformed scan was left out
    scans: int = 1  # scans of the scanner used this frame (beams and counts are their sums)


@dataclass
class ScannerTotals:
    """Counts since the state was created, per scanner."""

    used: int = 0
    missing: int = 0
    stale: int = 0
    future: int = 0
    repeated: int = 0
    malformed: int = 0
    bad_beams: int = 0


@dataclass(frozen=True)
class FusionReport:
    time_s: float
    dt_s: float
    odometry: OdometryStatus
    pose: Pose2D  # the vehicle in the odometry frame at time_s
    memory_reset: bool
    scans: dict[str, ScanReport]


class StateConsumedError(RuntimeError):
    """A :class:`FusionState` was used after :func:`fusion_update` consumed it."""


@dataclass(eq=False)
class FusionState:
    """The fusion memory that the frame step passes in and gets back.

    Its map buffers are updated in place for speed: :func:`fusion_update` consumes the state it
    is given and returns the new one holding the same buffers; using the old one afterwards
    raises :class:`StateConsumedError`. Take a :meth:`copy` to keep a snapshot.
    """

    time_s: float | None
    poses: PoseHistory
    resolution_m: float
    memory_s: float
    lattice_x_m: float  # map cell boundaries at odometry x = lattice_x_m + k * resolution_m
    lattice_y_m: float
    window_x0: int
    window_y0: int
    obstacle_time: np.ndarray  # (n, n) float64, -inf: none
    obstacle_height: np.ndarray  # (n, n) float64 m, -inf: none
    # (n/16, n/16) int32: how many cells of each 16 x 16 block of the ring hold an obstacle
    obstacle_blocks: np.ndarray
    trench_time: np.ndarray  # (n, n) float64, -inf: none
    last_scan_s: dict[str, float] = field(default_factory=dict)
    totals: dict[str, ScannerTotals] = field(default_factory=dict)
    last_good_odometry_s: float | None = None
    consumed: bool = False

    @property
    def pose(self) -> Pose2D:
        latest = self.poses.latest
        return latest.pose if latest is not None else Pose2D()

    def copy(self) -> FusionState:
        return dataclasses.replace(
            self,
            obstacle_time=self.obstacle_time.copy(),
            obstacle_height=self.obstacle_height.copy(),
            obstacle_blocks=self.obstacle_blocks.copy(),
            trench_time=self.trench_time.copy(),
            last_scan_s=dict(self.last_scan_s),
            totals={k: dataclasses.replace(v) for k, v in self.totals.items()},
        )

    def _take(self) -> FusionState:
        if self.consumed:
            raise StateConsumedError("this FusionState was consumed by fusion_update")
        new = copy.copy(self)  # shallow: the new state owns the buffers from here on
        self.consumed = True
        return new


def new_fusion_state(cfg: FusionConfig, grid: Grid | None = None) -> FusionState:
    """An empty memory; the odometry frame starts at the first update's pose.

    With ``grid``, the map's cell boundaries are laid where the grid's are at that first pose
    (the lattice offset is ``(x_min_m, y_max_m)`` modulo ``map_resolution_m``), so that while
    the vehicle stands, or drives straight by whole cells, every grid cell centre lies at a map
    cell centre rather than on a boundary that rounding would decide.
    """
    n = cfg.map_cells
    res = cfg.map_resolution_m
    lattice = (
        (0.0, 0.0) if grid is None
        else (math.remainder(grid.x_min_m, res), math.remainder(grid.y_max_m, res))
    )
    return FusionState(
        time_s=None,
        poses=PoseHistory(),
        resolution_m=cfg.map_resolution_m,
        memory_s=cfg.memory_s,
        lattice_x_m=lattice[0],
        lattice_y_m=lattice[1],
        window_x0=-(n // 2),
        window_y0=-(n // 2),
        obstacle_time=np.full((n, n), -np.inf),
        obstacle_height=np.full((n, n), -np.inf),
        obstacle_blocks=np.zeros((n >> _BLOCK_SHIFT, n >> _BLOCK_SHIFT), dtype=np.int32),
        trench_time=np.full((n, n), -np.inf),
    )


# --- kernels ---------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def _clip(
    p0: float, dp: float, lo: float, hi: float, ta: float, tb: float
) -> tuple[float, float, bool]:
    """[ta, tb] narrowed to where ``p0 + t*dp`` lies in [lo, hi); whether anything is left."""
    if dp == 0.0:
        return ta, tb, lo <= p0 < hi
    u, v = (lo - p0) / dp, (hi - p0) / dp
    if u > v:
        u, v = v, u
    ta, tb = max(ta, u), min(tb, v)
    return ta, tb, ta <= tb


@njit(cache=True, nogil=True)
def _ray_start(
    ox: float, oy: float, dx: float, dy: float, t0: float, t1: float,
    wx0: int, wy0: int, nx_cells: int, ny_cells: int, res: float,
) -> tuple[bool, float, float, int, int, int, int, float, float, float, float]:
    """Set-up of an Amanatides-Woo walk over the cells of size ``res`` that the ground
    projection of ``O + t*d``, t in [t0, t1], crosses inside the window of cells ``wx0 ..
    wx0 + nx_cells - 1`` by ``wy0 .. wy0 + ny_cells - 1``: whether any, the clipped [ta, tb], the
    first cell, the steps, the parameters of the next x and y cell boundaries and their
    spacings."""
    inf = math.inf
    # clip [t0, t1] to the window (Liang-Barsky)
    ta, tb, inside = _clip(ox, dx, wx0 * res, (wx0 + nx_cells) * res, t0, t1)
    if inside:
        ta, tb, inside = _clip(oy, dy, wy0 * res, (wy0 + ny_cells) * res, ta, tb)
    if not inside:
        return False, ta, tb, 0, 0, 0, 0, inf, inf, inf, inf
    # the clipped start can round onto the window's far edge
    cx = min(max(math.floor((ox + ta * dx) / res), wx0), wx0 + nx_cells - 1)
    cy = min(max(math.floor((oy + ta * dy) / res), wy0), wy0 + ny_cells - 1)
    if dx > 0.0:
        sx, nx, ddx = 1, ((cx + 1) * res - ox) / dx, res / dx
    elif dx < 0.0:
        sx, nx, ddx = -1, (cx * res - ox) / dx, -res / dx
    else:
        sx, nx, ddx = 0, inf, inf
    if dy > 0.0:
        sy, ny, ddy = 1, ((cy + 1) * res - oy) / dy, res / dy
    elif dy < 0.0:
        sy, ny, ddy = -1, (cy * res - oy) / dy, -res / dy
    else:
        sy, ny, ddy = 0, inf, inf
    return True, ta, tb, cx, cy, sx, sy, nx, ny, ddx, ddy


@njit(cache=True, nogil=True)
def _clear_cells(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float,
    t0: float, t1: float, skip_last: bool, clear_tol: float,
    obst_t: np.ndarray, obst_z: np.ndarray, blocks: np.ndarray, wx0: int, wy0: int, res: float,
) -> None:
    """Clear the obstacles the beam ``O + t*d``, t in [t0, t1], contradicts (module docstring)."""
    n = obst_t.shape[0]
    mask = n - 1
    ok, t_in, tb, cx, cy, sx, sy, nx, ny, ddx, ddy = _ray_start(
        ox, oy, dx, dy, t0, t1, wx0, wy0, n, n, res
    )
    if not ok:
        return
    wx_end, wy_end = wx0 + n, wy0 + n
    while True:
        step_x = nx < ny
        t_out = nx if step_x else ny
        last = t_out >= tb
        if last:
            t_out = tb
        i, j = cx & mask, cy & mask
        top = obst_z[i, j]
        # the beam's highest point over the cell decides: where it passes higher, it may have
        # passed over the part of the cell an obstacle fills
        if (
            top != -math.inf
            and not (skip_last and last)
            and max(oz + t_in * dz, oz + t_out * dz) <= top + clear_tol
        ):
            obst_z[i, j] = -math.inf
            obst_t[i, j] = -math.inf
            blocks[i >> _BLOCK_SHIFT, j >> _BLOCK_SHIFT] -= 1
        if last:
            return
        t_in = t_out
        if step_x:
            cx += sx
            nx += ddx
            if cx < wx0 or cx >= wx_end:
                return
        else:
            cy += sy
            ny += ddy
            if cy < wy0 or cy >= wy_end:
                return


@njit(cache=True, nogil=True)
def _clear_ray(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float,
    t0: float, t1: float, skip_last: bool, clear_tol: float,
    obst_t: np.ndarray, obst_z: np.ndarray, blocks: np.ndarray, wx0: int, wy0: int, res: float,
) -> None:
    """:func:`_clear_cells` over the parts of the beam that cross blocks holding an obstacle:
    almost every block of the map holds none, and a beam crosses a block in a sixteenth of the
    steps it takes to cross its cells."""
    n = obst_t.shape[0]
    bmask = (n >> _BLOCK_SHIFT) - 1
    bx0, by0 = wx0 >> _BLOCK_SHIFT, wy0 >> _BLOCK_SHIFT  # floor division, also below 0
    nbx = ((wx0 + n - 1) >> _BLOCK_SHIFT) - bx0 + 1
    nby = ((wy0 + n - 1) >> _BLOCK_SHIFT) - by0 + 1
    ok, t_in, tb, bx, by, sx, sy, nx, ny, ddx, ddy = _ray_start(
        ox, oy, dx, dy, t0, t1, bx0, by0, nbx, nby, res * _BLOCK
    )
    if not ok:
        return
    while True:
        step_x = nx < ny
        t_out = nx if step_x else ny
        last = t_out >= tb
        if last:
            t_out = tb
        if blocks[bx & bmask, by & bmask] > 0:
            _clear_cells(ox, oy, oz, dx, dy, dz, t_in, t_out, skip_last and last, clear_tol,
                         obst_t, obst_z, blocks, wx0, wy0, res)
        if last:
            return
        t_in = t_out
        if step_x:
            bx += sx
            nx += ddx
            if bx < bx0 or bx >= bx0 + nbx:
                return
        else:
            by += sy
            ny += ddy
            if by < by0 or by >= by0 + nby:
                return


@njit(cache=True, nogil=True)
def _mark_ray(
    ox: float, oy: float, dx: float, dy: float, t0: float, t1: float, t_obs: float,
    trench_t: np.ndarray, wx0: int, wy0: int, res: float,
) -> None:
    """Mark as trench every cell the ground projection of ``O + t*d``, t in [t0, t1], crosses."""
    n = trench_t.shape[0]
    mask = n - 1
    ok, _, tb, cx, cy, sx, sy, nx, ny, ddx, ddy = _ray_start(
        ox, oy, dx, dy, t0, t1, wx0, wy0, n, n, res
    )
    if not ok:
        return
    wx_end, wy_end = wx0 + n, wy0 + n
    while True:
        i, j = cx & mask, cy & mask
        if trench_t[i, j] < t_obs:
            trench_t[i, j] = t_obs
        if min(nx, ny) >= tb:
            return
        if nx < ny:
            cx += sx
            nx += ddx
            if cx < wx0 or cx >= wx_end:
                return
        else:
            cy += sy
            ny += ddy
            if cy < wy0 or cy >= wy_end:
                return


@njit(cache=True, nogil=True)
def _integrate_scan(
    angles: np.ndarray, ranges: np.ndarray, reasons: np.ndarray,
    rot: np.ndarray, origin: np.ndarray, px: float, py: float, pyaw: float,
    range_min: float, range_max: float, obstacle_h: float, clearance_h: float,
    trench_d: float, dropoff_len: float, clear_tol: float, t_obs: float, memory_s: float,
    obst_t: np.ndarray, obst_z: np.ndarray, trench_t: np.ndarray, blocks: np.ndarray,
    wx0: int, wy0: int, res: float, counts: np.ndarray,
) -> None:
    n_beams = angles.shape[0]
    n = obst_t.shape[0]
    mask = n - 1
    c, s = math.cos(pyaw), math.sin(pyaw)
    ox = px + c * origin[0] - s * origin[1]
    oy = py + s * origin[0] + c * origin[1]
    oz = origin[2]
    kinds = np.empty(n_beams, np.int8)
    dirs = np.empty((n_beams, 3))
    # pass 1: classify every beam, clear along it
    for b in range(n_beams):
        a, r, why = angles[b], ranges[b], reasons[b]
        if not math.isfinite(a):
            kinds[b] = _BAD
            counts[0] += 1
            continue
        ca, sa = math.cos(a), math.sin(a)
        vx = rot[0, 0] * ca + rot[0, 1] * sa
        vy = rot[1, 0] * ca + rot[1, 1] * sa
        dz = rot[2, 0] * ca + rot[2, 1] * sa
        dx = c * vx - s * vy
        dy = s * vx + c * vy
        dirs[b, 0], dirs[b, 1], dirs[b, 2] = dx, dy, dz
        if why == _VALID:
            if not (r >= 0.0 and r <= ABSURD_RANGE_M):  # NaN fails both comparisons
                kind = _BAD
            elif r < range_min:
                kind = _NEAR
            elif r > range_max:
                kind = _NO_RETURN
            else:
                z = oz + r * dz
                if z > clearance_h:
                    kind = _OVERHANG
                elif z > obstacle_h:
                    kind = _OBSTACLE
                elif z >= -trench_d:
                    kind = _GROUND
                else:
                    kind = _BELOW
        elif why in (_NO_RETURN_CODE, _MAX_EXCEEDED):
            kind = _NO_RETURN
        elif 0 < why <= _LAST_REASON:
            kind = _UNMEASURED
        else:
            kind = _BAD
        kinds[b] = kind
        counts[kind] += 1  # the kinds number the BeamCounts fields
        if kind in (_BAD, _UNMEASURED, _NEAR):
            continue
        if kind == _NO_RETURN:
            _clear_ray(ox, oy, oz, dx, dy, dz, range_min, range_max, False, clear_tol,
                       obst_t, obst_z, blocks, wx0, wy0, res)
        else:
            _clear_ray(ox, oy, oz, dx, dy, dz, range_min, r + SURFACE_M, True, clear_tol,
                       obst_t, obst_z, blocks, wx0, wy0, res)
            if kind == _GROUND:
                gx = math.floor((ox + (r + SURFACE_M) * dx) / res)
                gy = math.floor((oy + (r + SURFACE_M) * dy) / res)
                if wx0 <= gx < wx0 + n and wy0 <= gy < wy0 + n:
                    trench_t[gx & mask, gy & mask] = -math.inf
    # pass 2: mark
    horizon = t_obs - memory_s
    for b in range(n_beams):
        kind = kinds[b]
        if kind != _OBSTACLE and kind != _BELOW and kind != _NO_RETURN:
            continue
        dx, dy, dz = dirs[b, 0], dirs[b, 1], dirs[b, 2]
        r = ranges[b]
        if kind == _OBSTACLE:
            z = oz + r * dz
            hx = math.floor((ox + (r + SURFACE_M) * dx) / res)
            hy = math.floor((oy + (r + SURFACE_M) * dy) / res)
            if wx0 <= hx < wx0 + n and wy0 <= hy < wy0 + n:
                i, j = hx & mask, hy & mask
                if obst_z[i, j] == -math.inf:
                    blocks[i >> _BLOCK_SHIFT, j >> _BLOCK_SHIFT] += 1
                if obst_t[i, j] < horizon or z > obst_z[i, j]:
                    obst_z[i, j] = z
                if obst_t[i, j] < t_obs:
                    obst_t[i, j] = t_obs
            continue
        if dz >= 0.0:
            continue
        t_ground = -oz / dz
        if kind == _BELOW:
            # the hole ends where the far surface begins
            t_end = max(t_ground, r - SURFACE_M)
            _mark_ray(ox, oy, dx, dy, t_ground, t_end, t_obs, trench_t, wx0, wy0, res)
        elif range_min <= t_ground <= range_max:
            flat = math.hypot(dx, dy)
            t_end = range_max
            if flat * (range_max - t_ground) > dropoff_len:
                t_end = t_ground + dropoff_len / flat
            counts[8] += 1
            _mark_ray(ox, oy, dx, dy, t_ground, t_end, t_obs, trench_t, wx0, wy0, res)


@njit(cache=True, nogil=True)
def _scroll(
    obst_t: np.ndarray, obst_z: np.ndarray, trench_t: np.ndarray, blocks: np.ndarray,
    old_x0: int, old_y0: int, new_x0: int, new_y0: int,
) -> None:
    """Forget the ring's rows and columns that now hold cells entering the window."""
    n = obst_t.shape[0]
    mask = n - 1
    inf = math.inf
    if abs(new_x0 - old_x0) >= n or abs(new_y0 - old_y0) >= n:
        obst_t[:, :] = -inf
        obst_z[:, :] = -inf
        trench_t[:, :] = -inf
        blocks[:, :] = 0
        return
    if new_x0 > old_x0:
        first, stop = old_x0 + n, new_x0 + n
    else:
        first, stop = new_x0, old_x0
    for x in range(first, stop):
        i = x & mask
        for j in range(n):
            if obst_z[i, j] != -inf:
                blocks[i >> _BLOCK_SHIFT, j >> _BLOCK_SHIFT] -= 1
                obst_z[i, j] = -inf
            obst_t[i, j] = -inf
            trench_t[i, j] = -inf
    if new_y0 > old_y0:
        first, stop = old_y0 + n, new_y0 + n
    else:
        first, stop = new_y0, old_y0
    # row by row: the columns of a row lie side by side in memory, and a column is a cache line
    # per row, so a strip of columns costs about as much as a single one
    for i in range(n):
        for y in range(first, stop):
            j = y & mask
            if obst_z[i, j] != -inf:
                blocks[i >> _BLOCK_SHIFT, j >> _BLOCK_SHIFT] -= 1
                obst_z[i, j] = -inf
            obst_t[i, j] = -inf
            trench_t[i, j] = -inf


@njit(cache=True, nogil=True)
def _sample(
    obst_t: np.ndarray, trench_t: np.ndarray, wx0: int, wy0: int, res: float,
    px: float, py: float, yaw: float, horizon: float,
    x_min: float, y_max: float, g_res: float, out: np.ndarray,
) -> None:
    n = obst_t.shape[0]
    mask = n - 1
    c, s = math.cos(yaw), math.sin(yaw)
    inv = 1.0 / res  # multiplications: two divisions a cell were a third of the kernel's time
    sx, sy = s * inv, c * inv
    rows, cols = out.shape
    for r in range(rows):
        xv = x_min + (r + 0.5) * g_res
        bx = (px + c * xv) * inv
        by = (py + s * xv) * inv
        for col in range(cols):
            yv = y_max - (col + 0.5) * g_res
            cx = math.floor(bx - sx * yv)
            cy = math.floor(by + sy * yv)
            cls = 0  # CROSS_COUNTRY
            if wx0 <= cx < wx0 + n and wy0 <= cy < wy0 + n:
                i, j = cx & mask, cy & mask
                if obst_t[i, j] >= horizon:
                    cls = 3  # OBSTACLE
                elif trench_t[i, j] >= horizon:
                    cls = 2  # TRENCH
            out[r, col] = cls


# --- the API ---------------------------------------------------------------------------------


def _scan_arrays(scan: object) -> tuple[float, np.ndarray, np.ndarray, np.ndarray] | str:
    """The scan's time and arrays ready for the kernel, or why it is malformed."""
    try:
        host = float(scan.host_time)  # type: ignore[attr-defined]
        angles = np.asarray(scan.angles)  # type: ignore[attr-defined]
        ranges = np.asarray(scan.ranges)  # type: ignore[attr-defined]
        reasons = np.asarray(scan.reasons)  # type: ignore[attr-defined]
    except (AttributeError, TypeError, ValueError, OverflowError) as exc:
        return f"not a scan: {type(exc).__name__}"
    if not math.isfinite(host):
        return f"host_time {host!r} is not finite"
    for name, a, kinds in (
        ("angles", angles, "iuf"), ("ranges", ranges, "iuf"), ("reasons", reasons, "iu")
    ):
        if a.ndim != 1:
            return f"{name} has shape {a.shape}, not one value per beam"
        if a.dtype.kind not in kinds:
            return f"{name} has dtype {a.dtype}"
    n = angles.shape[0]
    if ranges.shape[0] != n or reasons.shape[0] != n:
        return f"{n} angles, {ranges.shape[0]} ranges, {reasons.shape[0]} reasons"
    if not 1 <= n <= MAX_BEAMS:
        return f"{n} beams (allowed 1..{MAX_BEAMS})"
    # reasons beyond int64 wrap to negatives, which the kernel counts as bad beams
    return (
        host,
        _kernel_array(angles, np.float64),
        _kernel_array(ranges, np.float64),
        _kernel_array(reasons, np.int64),
    )


def _kernel_array(a: np.ndarray, dtype: type) -> np.ndarray:
    """``a`` as the one array type the kernels are compiled for: C-contiguous, writable,
    ``dtype``. A decoder may hand over a read-only array (a view of a cached table, a
    ``frombuffer``), and Numba types that as another signature: compiled, or loaded from the
    cache, inside the first real frame, long enough to overrun it."""
    if a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
        return a
    return a.astype(dtype, order="C")  # a copy: writable (reasons beyond int64 wrap)


def _rates_ok(speed: float, yaw_rate: float, cfg: FusionConfig) -> bool:
    try:
        v, w = float(speed), float(yaw_rate)
    except (TypeError, ValueError):
        return False
    return abs(v) <= cfg.max_speed_mps and abs(w) <= cfg.max_yaw_rate_rps  # False for NaN


# below these the vehicle stands still and its memory does not age (module docstring, Memory)
STILL_MPS = 0.01
STILL_RPS = 0.001


def _clear_map(state: FusionState) -> None:
    state.obstacle_time.fill(-np.inf)
    state.obstacle_height.fill(-np.inf)
    state.obstacle_blocks.fill(0)
    state.trench_time.fill(-np.inf)


def _move(
    state: FusionState, speed_mps: float, yaw_rate_rps: float, now: float, cfg: FusionConfig
) -> tuple[OdometryStatus, float, bool]:
    """Dead reckoning to ``now``: (status, dt, whether the map was cleared). Updates the pose
    history, the window and (on a reset) the map of ``state``."""
    latest = state.poses.latest
    good = _rates_ok(speed_mps, yaw_rate_rps, cfg)
    if latest is None or state.time_s is None:
        v, w = (float(speed_mps), float(yaw_rate_rps)) if good else (0.0, 0.0)
        state.poses = PoseHistory((PoseSample(now, Pose2D(), v, w),))
        state.last_good_odometry_s = now if good else None
        status, dt, reset = OdometryStatus.FIRST, 0.0, False
    else:
        dt = now - state.time_s
        held = (
            not good
            and state.last_good_odometry_s is not None
            and now - state.last_good_odometry_s <= cfg.max_odometry_gap_s
        )
        if dt > cfg.max_odometry_gap_s or not (good or held):
            _clear_map(state)
            v, w = (float(speed_mps), float(yaw_rate_rps)) if good else (0.0, 0.0)
            state.poses = PoseHistory((PoseSample(now, latest.pose, v, w),))
            state.last_good_odometry_s = now if good else None
            status, reset = OdometryStatus.RESET, True
        else:
            if good:
                v, w = float(speed_mps), float(yaw_rate_rps)
                state.last_good_odometry_s = now
                status = OdometryStatus.OK
            else:
                v, w = latest.speed_mps, latest.yaw_rate_rps
                status = OdometryStatus.HELD
            pose = advance(latest.pose, v, w, dt) if dt > 0 else latest.pose
            if dt > 0 and abs(v) < STILL_MPS and abs(w) < STILL_RPS:
                # standing still: nothing out of view can be seen again, so nothing ages
                # (-inf, no mark, stays -inf)
                state.obstacle_time += dt
                state.trench_time += dt
            if dt > 0:
                state.poses = state.poses.appended(
                    PoseSample(now, pose, v, w), cfg.pose_history_s
                )
            reset = False
    state.time_s = now
    pose = state.poses.latest.pose  # type: ignore[union-attr]
    half = cfg.map_cells // 2
    x0 = math.floor((pose.x_m - state.lattice_x_m) / cfg.map_resolution_m) - half
    y0 = math.floor((pose.y_m - state.lattice_y_m) / cfg.map_resolution_m) - half
    if abs(x0 - state.window_x0) < RECENTRE_CELLS:
        x0 = state.window_x0
    if abs(y0 - state.window_y0) < RECENTRE_CELLS:
        y0 = state.window_y0
    if (x0, y0) != (state.window_x0, state.window_y0):
        _scroll(state.obstacle_time, state.obstacle_height, state.trench_time,
                state.obstacle_blocks, state.window_x0, state.window_y0, x0, y0)
        state.window_x0, state.window_y0 = x0, y0
    return status, dt, reset


@functools.lru_cache(maxsize=64)
def _mount_arrays(mount: MountPose) -> tuple[np.ndarray, np.ndarray]:
    return mount.rotation(), mount.origin


def _integrate(
    state: FusionState, name: str, sc: ScannerConfig, host: float, angles: np.ndarray,
    ranges: np.ndarray, reasons: np.ndarray, cfg: FusionConfig,
) -> BeamCounts | None:
    pose = state.poses.pose_at(host)
    if pose is None:  # cannot happen for a scan between the last update and now; kept safe
        return None
    counts = np.zeros(_N_COUNTS, dtype=np.int64)
    rot, origin = _mount_arrays(sc.mount)
    _integrate_scan(
        angles, ranges, reasons, rot, origin,
        pose.x_m - state.lattice_x_m, pose.y_m - state.lattice_y_m, pose.yaw_rad,
        sc.range_min_m, sc.range_max_m,
        cfg.obstacle_height_m, cfg.clearance_height_m, cfg.trench_depth_m,
        cfg.dropoff_length_m, cfg.clear_tolerance_m, host, cfg.memory_s,
        state.obstacle_time, state.obstacle_height, state.trench_time, state.obstacle_blocks,
        state.window_x0, state.window_y0, cfg.map_resolution_m, counts,
    )
    return BeamCounts(*counts.tolist())


def fusion_update(
    state: FusionState,
    scans: Mapping[str, Scan | Sequence[Scan] | None],
    *,
    speed_mps: float,
    yaw_rate_rps: float,
    now_s: float,
    cfg: FusionConfig,
    scanners: Mapping[str, ScannerConfig],
) -> tuple[FusionState, FusionReport]:
    """One frame: move by dead reckoning to ``now_s`` and integrate the scans (by scanner name:
    one scan, or every scan of that scanner since the last frame, oldest first).

    ``speed_mps`` (signed, negative when reversing) and ``yaw_rate_rps`` (counter-clockwise) are
    the vehicle's measured motion over the interval since the previous update; ``now_s`` is the
    frame time in the scans' ``host_time`` base. Consumes ``state`` (see :class:`FusionState`).
    Bad inputs are reported, never raised; a ``state`` whose map size differs from ``cfg`` is a
    programming error and raises :class:`~augv.core.errors.InputError`.
    """
    if state.obstacle_time.shape != (cfg.map_cells, cfg.map_cells) or (
        state.resolution_m != cfg.map_resolution_m
    ):
        raise InputError(
            f"the fusion state holds a {state.obstacle_time.shape} map of {state.resolution_m} m "
            f"cells; the configuration asks for {cfg.map_cells} of {cfg.map_resolution_m} m"
        )
    new = state._take()
    new.memory_s = cfg.memory_s
    try:
        now = float(now_s)
    except (TypeError, ValueError):
        now = math.nan
    if not math.isfinite(now) or (new.time_s is not None and now < new.time_s):
        status = OdometryStatus.BAD_TIME if not math.isfinite(now) else OdometryStatus.TIME_BACK
        report = FusionReport(now, 0.0, status, new.pose, False, {})
        return new, report
    odo, dt, reset = _move(new, speed_mps, yaw_rate_rps, now, cfg)

    reports: dict[str, ScanReport] = {}
    ready: list[tuple[float, str, np.ndarray, np.ndarray, np.ndarray]] = []
    for name in sorted(set(scanners) | {str(k) for k in scans}):
        given = scans.get(name)
        sc = scanners.get(name)
        totals = new.totals.setdefault(name, ScannerTotals())
        if sc is None:
            reports[name] = ScanReport(ScanStatus.UNKNOWN)
            continue
        # one scan, or every scan of the scanner since the last frame (oldest first): a fast
        # scanner sees a narrow trench in one scan of five, not necessarily the newest
        batch = list(given) if isinstance(given, list | tuple) else [given]
        batch = [one for one in batch if one is not None]
        if not batch:
            totals.missing += 1
            reports[name] = ScanReport(ScanStatus.MISSING)
            continue
        newest = new.last_scan_s.get(name, -math.inf)
        for scan in batch:
            got = _scan_arrays(scan)
            if isinstance(got, str):
                totals.malformed += 1
                reports[name] = ScanReport(ScanStatus.MALFORMED, reason=got)
                continue
            host, angles, ranges, reasons = got
            age = now - host
            beams = int(angles.shape[0])
            if age > sc.max_age_s:
                totals.stale += 1
                reports[name] = ScanReport(ScanStatus.STALE, age, beams)
            elif age < 0:
                totals.future += 1
                reports[name] = ScanReport(ScanStatus.FUTURE, age, beams)
            elif host <= newest:
                totals.repeated += 1
                reports[name] = ScanReport(ScanStatus.REPEATED, age, beams)
            else:
                newest = host
                ready.append((host, name, angles, ranges, reasons))
    used: dict[str, list[tuple[float, int, BeamCounts]]] = {}
    for host, name, angles, ranges, reasons in sorted(ready, key=lambda e: (e[0], e[1])):
        counts = _integrate(new, name, scanners[name], host, angles, ranges, reasons, cfg)
        if counts is None:
            reports[name] = ScanReport(ScanStatus.FUTURE, now - host, int(angles.shape[0]))
            new.totals[name].future += 1
            continue
        new.last_scan_s[name] = host
        totals = new.totals[name]
        totals.used += 1
        totals.bad_beams += counts.bad
        used.setdefault(name, []).append((host, int(angles.shape[0]), counts))
    for name, scans_used in used.items():
        # the report of a scanner that had scans used: the newest one's age, the beams and
        # counts of all of them
        summed = scans_used[0][2] if len(scans_used) == 1 else BeamCounts(*(
            sum(getattr(c, f.name) for _, _, c in scans_used)
            for f in dataclasses.fields(BeamCounts)
        ))
        beams = sum(b for _, b, _ in scans_used)
        reports[name] = ScanReport(
            ScanStatus.USED, now - scans_used[-1][0], beams, summed, scans=len(scans_used)
        )
    report = FusionReport(now, dt, odo, new.pose, reset, reports)
    return new, report


def sample_grid(state: FusionState, grid: Grid) -> np.ndarray:
    """The (rows, cols) uint8 :class:`Terrain` classes of ``grid`` (vehicle frame) at the state's
    last update: see the module docstring for the rule. Does not consume the state."""
    if state.consumed:
        raise StateConsumedError("this FusionState was consumed by fusion_update")
    out = np.empty(grid.shape, dtype=np.uint8)
    if state.time_s is None:
        out.fill(Terrain.CROSS_COUNTRY)
        return out
    pose = state.pose
    _sample(
        state.obstacle_time, state.trench_time, state.window_x0, state.window_y0,
        state.resolution_m, pose.x_m - state.lattice_x_m, pose.y_m - state.lattice_y_m,
        pose.yaw_rad, state.time_s - state.memory_s,
        grid.x_min_m, grid.y_max_m, grid.resolution_m, out,
    )
    return out
