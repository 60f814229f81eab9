"""The safety layer: every command judged by the area the whole body sweeps until it could stop.

The planner finds a way; this module checks, independently of it, that the command the frame is
about to send is safe to drive, as Nav2's collision monitor stands after its controller. It has
its own geometry and uses neither the cost map's configuration space nor the planner: the fused
map's terrain classes around the vehicle, the body's rectangle and a model of how the vehicle
control unit (VCU) turns a command into motion. Pure: no I/O, no clock, time passed in. The
speed limits within what the sensors have seen are :mod:`augv.core.seen`'s; :func:`guard`
applies both to the frame's command.

**The body** (vehicle frame: x forward, y left, origin at the front axle centre): the rectangle
``x`` in ``[-(length_m + rear_overhang_m), front_overhang_m]``, ``|y| <= width_m / 2``
(``[vehicle]``; the defaults give the 3 m x 5 m box behind the front axle).

**Hazards**: the cells of the fused map (the terrain classes sampled from the laser memory on a
grid that reaches from behind the body to the view's far edge, so that what the memory holds
beside and behind the front axle counts) that are obstacles, or trenches wider than ``[vehicle]
crossable_trench_width_m`` (the width of a trench cell: the shortest of the four chords of
trench cells through it, :func:`augv.core.costmap.trench_width`). The frame clears the cells
inside the body's own footprint: nothing can be there. Only hazard cells with a neighbour (of
eight) that is none, or on the grid's border, are searched: the body, which starts outside
every hazard, reaches an inner cell only across one of them.

**The predicted motion** of a DRIVE command with heading ``h`` and speed ``v_c``, as the VCU
drives it (:mod:`augv.world.vcu` and its plant): the road-wheel angle target is
``atan2(2 L sin(clamp(h, ±90°)), lookahead)`` held within ``±max_steer_deg``, reached at
``max_steer_rate_dps`` from the current angle (``atan(L ω / v)`` from the VCU's yaw rate ``ω``
and speed ``v`` while it moves faster than 0.5 m/s, else its measured steering angle). The speed
follows ``v_c`` for ``reaction_time_s`` (rising at most ``accel_mps2``, falling at
``deceleration_mps2``), the time a command acts before a later frame's STOP can take over, then
brakes to a standstill at ``deceleration_mps2``; the steering follows the command's target while
it acts and is then held where it is, as the VCU holds it on a STOP. The kinematic bicycle
(wheelbase ``L``, turning about the rear axle) integrates this as the simulated VCU's plant does
(mean speed; the mid-step steering angle stands for the plant's 5 ms steps), in steps in which
no point of the body moves more than ``step_m``; past the standstill the arc goes on by
``distance_margin_m`` at the last steering angle. Against the
plant itself the prediction's end pose is within 0.03 m over 12 m of arc
(tests/test_safety.py).

**The sweep** is the body's rectangle at every predicted pose. Its clearance to a hazard cell
is the distance from the rectangle to the cell's centre less half the cell's diagonal (a cell
lies within that disc; the measure errs by at most 0.04 m at 0.2 m cells, towards caution). A
pose is in **conflict** when a hazard comes nearer than ``lateral_margin_m``. The search goes
hazard by hazard, pose after pose, and skips every pose in which the hazard certainly cannot
come nearer than what matters (the margin, and the least clearance found less 0.01 m): in the
frame of pose k, pose j is turned by at most T (the sum of the heading's steps between them),
has moved by at most D (the front axle's distance driven), S of it across the body, so a
hazard's body-frame coordinates change by at most ``T r + D`` along the body and ``T r + S +
2 T D`` across it (r its distance from the front axle at pose k), and its excess beyond the
body's length and half width by no more. A wall alongside a straight sweep is thus searched at
a handful of poses, not at every one. Hazards outside the box round the whole sweep, grown by
the 1 m up to which the least clearance is reported, are not searched at all.

**The verdict** on a DRIVE command:

- *clear*: no pose of its sweep is in conflict: the command goes out as it is;
- *slowed*: the highest speed below the command's (bisection to 0.05 m/s, then down to the
  command's 0.01 m/s; every candidate's own sweep checked, the trials only for clear or not,
  the speed sent in full) whose sweep is clear;
- *stopped*: no speed above 0 is clear: the command becomes ``STOP`` with reason
  ``UNSAFE_COMMAND`` (the VCU then brakes at its service deceleration and holds its steering).

*Escape rule.* When the body itself is already within the margin of a hazard (it was driven
there, or the map changed: a late return, a trench seen wider), every sweep conflicts at its
first pose and the rules above would hold the vehicle there for good, since it cannot reverse.
So then a command is allowed (*escape*) at ``min(its speed, crawl_speed_mps)`` when no pose of
that slower command's sweep comes nearer to any hazard than the body is now (less 0.01 m of
numerical slack): a command that leads away or along, never one that goes deeper. Otherwise it
stops.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from augv.core.config import VehicleConfig, spec
from augv.core.costmap import Terrain, trench_width_kernel
from augv.core.errors import ConfigError
from augv.core.grid import Grid
from augv.core.mounts import ScannerConfig, default_scanners
from augv.core.odometry import Pose2D
from augv.core.protocols.scan import BeamReason, Scan
from augv.core.seen import BeamCache, PathAhead, SeenMemory, seen_ranges, stopping_speed

MAX_POSES = 4096  # predicted poses per sweep: 400 m of arc at 0.1 m, far beyond any stop
MOVING_MPS = 0.5  # above this the yaw rate gives the steering angle, below the angle measured
CLEARANCE_CAP_M = 1.0  # the nearest hazard is reported exactly up to this, "none" beyond
CLEARANCE_TOLERANCE_M = 0.01  # ... to within this
ESCAPE_SLACK_M = 0.01  # "not nearer than now", less the sampling's numerical noise
SPEED_STEP_MPS = 0.05  # the bisection of a slowed command stops at this

_OBSTACLE, _TRENCH = int(Terrain.OBSTACLE), int(Terrain.TRENCH)


@dataclass(frozen=True)
class SafetyConfig:
    """``[safety]``: the VCU model the prediction needs, the margins, the speeds within what was
    seen. The defaults are the simulated VCU's (``[sim_vcu]``) and the shipped vehicle's."""

    enabled: bool = field(
        default=True,
        metadata=spec(doc="the layer at all; false: the command goes out as guidance made it"),
    )
    sweep: bool = field(
        default=True, metadata=spec(doc="judge every DRIVE command by its stopping sweep")
    )
    seen_limits: bool = field(
        default=True, metadata=spec(doc="bound the speed by the distance seen ahead")
    )
    deceleration_mps2: float = field(
        default=1.5, metadata=spec(min=0.1, max=15.0, doc="the VCU's braking to a stop")
    )
    accel_mps2: float = field(
        default=1.0, metadata=spec(min=0.05, max=10.0, doc="the VCU's largest acceleration")
    )
    reaction_time_s: float = field(
        default=0.2,
        metadata=spec(
            min=0.0, max=5.0, doc="a command acts this long before a later STOP can take over"
        ),
    )
    distance_margin_m: float = field(
        default=0.5,
        metadata=spec(min=0.0, max=20.0, doc="the sweep goes on this far past the stop"),
    )
    lateral_margin_m: float = field(
        default=0.2,
        metadata=spec(
            min=0.0, max=5.0,
            doc="no part of the body nearer to a hazard cell (its square, not its centre)",
        ),
    )
    wheelbase_m: float = field(default=3.5, metadata=spec(min=0.5, max=20.0))
    steer_lookahead_m: float = field(
        default=6.0,
        metadata=spec(min=0.5, max=100.0, doc="the VCU's pure-pursuit distance of a heading"),
    )
    max_steer_deg: float = field(default=30.0, metadata=spec(min=1.0, max=45.0))
    max_steer_rate_dps: float = field(default=30.0, metadata=spec(min=1.0, max=360.0))
    crawl_speed_mps: float = field(
        default=0.5,
        metadata=spec(min=0.05, max=5.0, doc="the escape rule's speed (body within the margin)"),
    )
    step_m: float = field(
        default=0.1,
        metadata=spec(min=0.01, max=0.5, doc="no body point moves more between predicted poses"),
    )
    front_scanner: str = field(
        default="front", metadata=spec(doc="the scanner whose line of sight bounds the speed")
    )
    terrain_scanner: str = field(
        default="terrain", metadata=spec(doc="the pitched scanner whose ground range bounds it")
    )

    def check_setup(self, scanners: Mapping[str, ScannerConfig], where: str) -> None:
        """The scanners the speed limits name must be configured."""
        if not (self.enabled and self.seen_limits):
            return
        for key in ("front_scanner", "terrain_scanner"):
            name = getattr(self, key)
            if name not in scanners:
                allowed = ", ".join(repr(n) for n in sorted(scanners)) or "none configured"
                raise ConfigError(
                    f"{where}: key '{key}' = {name!r} is invalid: allowed is a configured "
                    f"scanner ({allowed})"
                )


@dataclass(frozen=True)
class Body:
    """The body's rectangle in the vehicle frame."""

    x_rear_m: float
    x_front_m: float
    half_width_m: float

    @classmethod
    def of(cls, vehicle: VehicleConfig) -> Body:
        return cls(-(vehicle.length_m + vehicle.rear_overhang_m), vehicle.front_overhang_m,
                   vehicle.width_m / 2)

    @property
    def reach_m(self) -> float:
        """The farthest point of the body from the front axle centre."""
        return math.hypot(max(-self.x_rear_m, abs(self.x_front_m)), self.half_width_m)

    def covers(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x <= self.x_front_m) & (x >= self.x_rear_m) & (np.abs(y) <= self.half_width_m)


@dataclass(frozen=True)
class Motion:
    """The vehicle's motion now, from the VCU: speed (>= 0) and road-wheel angle."""

    speed_mps: float
    steer_rad: float

    @classmethod
    def of(cls, speed_mps: float, yaw_rate_dps: float, steering_deg: float,
           cfg: SafetyConfig) -> Motion:
        """The steering angle from the yaw rate while the vehicle moves (the turn it really
        makes), from the measured angle at a standstill, held within the steering's limit."""
        v = max(0.0, speed_mps) if math.isfinite(speed_mps) else 0.0
        if v > MOVING_MPS and math.isfinite(yaw_rate_dps):
            steer = math.atan(cfg.wheelbase_m * math.radians(yaw_rate_dps) / v)
        else:
            steer = math.radians(steering_deg) if math.isfinite(steering_deg) else 0.0
        lim = math.radians(cfg.max_steer_deg)
        return cls(v, min(lim, max(-lim, steer)))


def steer_for_heading(heading_deg: float, cfg: SafetyConfig) -> float:
    """The road-wheel angle the VCU steers for a heading command: pure pursuit towards a point
    ``steer_lookahead_m`` ahead in that direction (beyond ±90° the tightest turn), within the
    steering's limit."""
    h = min(math.pi / 2, max(-math.pi / 2, math.radians(heading_deg)))
    d = math.atan2(2.0 * cfg.wheelbase_m * math.sin(h), cfg.steer_lookahead_m)
    lim = math.radians(cfg.max_steer_deg)
    return min(lim, max(-lim, d))


# --- kernels -----------------------------------------------------------------------------------

# the columns of a predicted pose: the front axle centre and the heading (vehicle frame now),
# their cosine and sine, and since pose 0 the front axle's distance driven, the turn (sum of
# |d yaw|) and the front axle's sideways motion (sum of each step's component across the body)
_X, _Y, _TH, _COS, _SIN, _DIST, _TURN, _SIDE = range(8)
POSE_COLUMNS = 8


@njit(cache=True, nogil=True)
def _predict(
    v0: float, steer0: float, steer_cmd: float, v_cmd: float, t_react: float, decel: float,
    accel: float, wheelbase: float, max_steer: float, steer_rate: float, extra_m: float,
    step_m: float, reach_m: float, poses: np.ndarray,
) -> int:
    """The predicted poses (the columns above) into ``poses``; returns how many (see the
    module docstring)."""
    n_max = poses.shape[0]
    xr, yr, th = -wheelbase, 0.0, 0.0  # the rear axle
    c, s = 1.0, 0.0
    v, d = v0, steer0
    t = 0.0
    for j in range(POSE_COLUMNS):
        poses[0, j] = 0.0
    poses[0, _COS] = 1.0
    k = 1
    rest = extra_m  # the arc past the standstill still to go
    kappa = math.tan(d) / wheelbase  # the rear axle's curvature
    grow = reach_m  # a body point moves at most (1 + |kappa| reach) times the rear axle
    while k < n_max:
        reacting = t < t_react
        if not reacting and v <= 0.0:
            if rest <= 1e-9:
                break
            # past the standstill: the margin along the arc at the last steering angle
            ds = min(rest, step_m / (1.0 + abs(kappa) * grow))
            rest -= ds
            dth = kappa * ds
            dist = ds
        else:
            target = v_cmd if reacting else 0.0
            vmax = max(v, target)
            dt = 0.05
            if vmax > 0.0:
                dt = min(dt, step_m / (vmax * (1.0 + abs(kappa) * grow)))
            if reacting:
                dt = min(dt, t_react - t)
            dt = max(dt, 1e-9)
            dv = min(max(target - v, -decel * dt), accel * dt)
            v1 = max(0.0, v + dv)
            # the command steers while it acts; the stop that may follow holds the wheels
            dd = min(max(steer_cmd - d, -steer_rate * dt), steer_rate * dt) if reacting else 0.0
            vm = 0.5 * (v + v1)  # the mean speed
            dist = vm * dt
            if dd != 0.0:
                # the plant turns at the steering angle of each of its 5 ms steps: over this
                # longer step, the mid-step angle's turn
                d_mid = min(max(d + 0.5 * dd, -max_steer), max_steer)
                dth = math.tan(d_mid) / wheelbase * dist
                d = min(max(d + dd, -max_steer), max_steer)
                kappa = math.tan(d) / wheelbase
            else:
                dth = kappa * dist
            v = v1
            t += dt
        c1, s1 = c, s
        if abs(dth) < 1e-9:
            dx, dy = dist * c, dist * s
        else:
            if abs(dth) < 0.05:  # a step's turn is small: the series, to 1e-9, without trig
                q = dth * dth
                cd, sd = 1.0 - q * (0.5 - q / 24.0), dth * (1.0 - q * (1.0 / 6.0 - q / 120.0))
            else:
                cd, sd = math.cos(dth), math.sin(dth)
            c1, s1 = c * cd - s * sd, s * cd + c * sd
            r = dist / dth
            dx, dy = r * (s1 - s), -r * (c1 - c)
        xr += dx
        yr += dy
        th += dth
        px, py = poses[k - 1, _X], poses[k - 1, _Y]
        nx, ny = xr + wheelbase * c1, yr + wheelbase * s1
        fx, fy = nx - px, ny - py
        poses[k, _X], poses[k, _Y], poses[k, _TH] = nx, ny, th
        poses[k, _COS], poses[k, _SIN] = c1, s1
        poses[k, _DIST] = poses[k - 1, _DIST] + math.sqrt(fx * fx + fy * fy)
        poses[k, _TURN] = poses[k - 1, _TURN] + abs(dth)
        poses[k, _SIDE] = poses[k - 1, _SIDE] + abs(-s * fx + c * fy)
        c, s = c1, s1
        k += 1
    return k


@njit(cache=True, nogil=True)
def _clear_of(ou: float, ow: float, r: float, poses: np.ndarray, k: int, j: int,
              thr2: float) -> bool:
    """Whether a hazard with excesses ``ou`` beyond the body's length and ``ow`` beyond its
    half width at pose k, ``r`` from the front axle there, is certainly no nearer than
    ``sqrt(thr2)`` to the body at pose j (the bound of the module docstring)."""
    turn = poses[j, _TURN] - poses[k, _TURN]
    dist = poses[j, _DIST] - poses[k, _DIST]
    side = poses[j, _SIDE] - poses[k, _SIDE]
    a = max(0.0, ou - (turn * r + dist))
    b = max(0.0, ow - (turn * r + side + 2.0 * turn * dist))
    return a * a + b * b >= thr2


@njit(cache=True, nogil=True)
def _is_hazard(classes: np.ndarray, wide: np.ndarray, r: int, c: int) -> bool:
    cls = classes[r, c]
    return cls == _OBSTACLE or (cls == _TRENCH and wide[r, c])


# the slots of a sweep's result; the last four: the box whose trench widths it needs
_FIRST, _BEST, _AT, _ROW, _COL, _NOW, _EVALUATED, _NEEDS_WIDTHS = range(8)
_NEED = 8
RESULT_SLOTS = 12


@njit(cache=True, nogil=True)
def _needs_widths(classes: np.ndarray, known: np.ndarray, r0: int, r1: int, c0: int,
                  c1: int) -> bool:
    """Whether a trench cell of the box lies outside the box ``known`` (its widths known)."""
    if known[0] <= r0 and r1 <= known[1] and known[2] <= c0 and c1 <= known[3]:
        return False
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            if classes[r, c] == _TRENCH and not (
                known[0] <= r <= known[1] and known[2] <= c <= known[3]
            ):
                return True
    return False


@njit(cache=True, nogil=True)
def _sweep(
    poses: np.ndarray, n: int, classes: np.ndarray, wide: np.ndarray, known: np.ndarray,
    x_min: float, y_max: float, res: float, x_rear: float, x_front: float, half_w: float,
    limit_d: float, cap: float, tol: float, stride_m: float, out: np.ndarray,
) -> None:
    """The sweep of the first ``n`` poses over the hazard cells of ``classes`` (``wide``: the
    trench cells too wide to cross, valid inside the box ``known``: first and last row, first
    and last column). ``out``: the first pose nearer than ``limit_d`` to a hazard (or n), the
    least clearance found (exact to ``tol`` below ``cap``, else ``cap``), its pose, the
    hazard's row and column (-1: none), the least clearance at pose 0 (inf: none within the
    cap), the distances computed; or, when a trench cell in reach lies outside ``known``, 1 and
    the box whose widths are needed (nothing else is then valid). Poses after the first
    conflict are not searched."""
    rows, cols = classes.shape
    shrink = res * math.sqrt(0.5)
    first = n
    best = cap
    bk, br, bc = -1, -1, -1
    now = math.inf
    evaluated = 0
    out[_NEEDS_WIDTHS] = 0.0
    # the box round every pose's body, grown by what is searched for
    lo_x, hi_x, lo_y, hi_y = math.inf, -math.inf, math.inf, -math.inf
    for k in range(n):
        c, s = poses[k, _COS], poses[k, _SIN]
        for cu, cw in ((x_rear, half_w), (x_rear, -half_w), (x_front, half_w),
                       (x_front, -half_w)):
            x = poses[k, _X] + c * cu - s * cw
            y = poses[k, _Y] + s * cu + c * cw
            lo_x, hi_x = min(lo_x, x), max(hi_x, x)
            lo_y, hi_y = min(lo_y, y), max(hi_y, y)
    reach = max(cap, limit_d) + shrink
    r0 = max(0, math.floor((lo_x - reach - x_min) / res))
    r1 = min(rows - 1, math.floor((hi_x + reach - x_min) / res))
    c0 = max(0, math.floor((y_max - hi_y - reach) / res))
    c1 = min(cols - 1, math.floor((y_max - lo_y + reach) / res))
    # the cells searched and their neighbours
    b0, b1 = max(0, r0 - 1), min(rows - 1, r1 + 1)
    b2, b3 = max(0, c0 - 1), min(cols - 1, c1 + 1)
    if _needs_widths(classes, known, b0, b1, b2, b3):
        out[_NEEDS_WIDTHS] = 1.0
        out[_NEED], out[_NEED + 1], out[_NEED + 2], out[_NEED + 3] = b0, b1, b2, b3
        return
    for row in range(r0, r1 + 1):
        px = x_min + (row + 0.5) * res
        for col in range(c0, c1 + 1):
            if not _is_hazard(classes, wide, row, col):
                continue
            edge = row == 0 or col == 0 or row == rows - 1 or col == cols - 1
            if not edge:
                for dr in range(-1, 2):
                    for dc in range(-1, 2):
                        if not _is_hazard(classes, wide, row + dr, col + dc):
                            edge = True
            if not edge:
                continue
            py = y_max - (col + 0.5) * res
            k = 0
            while True:
                dx, dy = px - poses[k, _X], py - poses[k, _Y]
                c, s = poses[k, _COS], poses[k, _SIN]
                u = c * dx + s * dy
                w = -s * dx + c * dy
                ou = max(x_rear - u, 0.0, u - x_front)
                ow = max(abs(w) - half_w, 0.0)
                d = math.sqrt(ou * ou + ow * ow) - shrink
                evaluated += 1
                if k == 0:
                    now = min(now, d)  # every hazard's, also past a conflict at pose 0
                    if first == 0:
                        break
                if d < best:
                    best, bk, br, bc = d, k, row, col
                if d < limit_d:
                    first = k
                    break
                # the next pose at which the hazard may come nearer than the limit, or than
                # the least clearance found less tol: the bound falls pose by pose, so gallop
                # (from as many poses as the gap spans), then halve
                thr = max(limit_d, best - tol) + shrink
                thr2 = thr * thr
                r = math.sqrt(u * u + w * w)
                step = max(1, int((d + shrink - thr) / stride_m))
                lo, hi = k + 1, first
                while lo < first:
                    j = min(first - 1, k + step)
                    if _clear_of(ou, ow, r, poses, k, j, thr2):
                        lo = j + 1
                        step *= 2
                    else:
                        hi = j
                        break
                while lo < hi:
                    mid = (lo + hi) // 2
                    if _clear_of(ou, ow, r, poses, k, mid, thr2):
                        lo = mid + 1
                    else:
                        hi = mid
                k = lo
                if k >= first:
                    break
    out[_FIRST] = first
    out[_BEST] = best
    out[_AT] = bk
    out[_ROW] = br
    out[_COL] = bc
    out[_NOW] = now
    out[_EVALUATED] = evaluated


@njit(cache=True, nogil=True)
def _wide_in_box(classes: np.ndarray, r0: int, r1: int, c0: int, c1: int, grow: int,
                 res: float, crossable: float, wide: np.ndarray) -> None:
    """``wide`` in rows r0..r1, columns c0..c1: the trench cells wider than ``crossable``, their
    widths worked out on the box grown by ``grow`` cells (see :meth:`SafetyWork.know_widths`)."""
    rows, cols = classes.shape
    g0, g1 = max(0, r0 - grow), min(rows, r1 + grow + 1)
    g2, g3 = max(0, c0 - grow), min(cols, c1 + grow + 1)
    h, w = g1 - g0, g3 - g2
    mask = np.empty((h, w), np.bool_)
    for r in range(h):
        for c in range(w):
            mask[r, c] = classes[g0 + r, g2 + c] == _TRENCH
    widths = np.empty((h, w), np.float64)
    trench_width_kernel(mask, res, np.empty((h, w), np.int32), widths)
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            wide[r, c] = mask[r - g0, c - g2] and widths[r - g0, c - g2] > crossable


# --- the layer ---------------------------------------------------------------------------------

class SafetyWork:
    """What the layer reuses frame after frame: the grid it finds hazards on, buffers (scratch:
    nothing in them changes a result of a later frame) and the frame's map."""

    def __init__(self, grid: Grid) -> None:
        self.grid = grid
        self.poses = np.zeros((MAX_POSES, POSE_COLUMNS))
        self.out = np.zeros(RESULT_SLOTS)
        self.path = PathAhead.empty(grid.rows * grid.cols)
        self.beams: BeamCache | None = None  # the terrain scanner's beam directions
        self.classes = np.zeros(grid.shape, np.uint8)
        self.wide = np.zeros(grid.shape, np.bool_)
        # the box of cells whose trench widths are known: first, last row; first, last column
        self.known = np.array([0, -1, 0, -1], np.int64)
        self.crossable_m = 0.0

    def use_map(self, classes: np.ndarray, crossable_trench_width_m: float) -> None:
        """The map of this frame: (rows, cols) Terrain classes on the work's grid; the trench
        widths are worked out when a sweep first reaches a trench cell."""
        if classes.shape != self.grid.shape:
            raise ValueError(f"classes {classes.shape}, the safety grid {self.grid.shape}")
        self.classes = np.ascontiguousarray(classes, dtype=np.uint8)
        self.known[:] = (0, -1, 0, -1)
        self.crossable_m = crossable_trench_width_m

    def know_widths(self, r0: int, r1: int, c0: int, c1: int) -> None:
        """Which trench cells of the box (and of the box known before) are too wide to cross.
        The widths are worked out on the box grown by the crossable width and a cell: a chord
        cut there is still longer than the crossable width, so the verdict of every cell of
        the box is the whole grid's (and a trench across the whole view costs its own box,
        not the grid)."""
        k = self.known
        if k[0] <= k[1]:
            r0, r1, c0, c1 = min(r0, k[0]), max(r1, k[1]), min(c0, k[2]), max(c1, k[3])
        m = math.ceil(self.crossable_m / self.grid.resolution_m - 1e-9) + 1
        _wide_in_box(self.classes, r0, r1, c0, c1, m, self.grid.resolution_m,
                     self.crossable_m + 1e-9, self.wide)
        self.known[:] = (r0, r1, c0, c1)

    def terrain_beams(self, scanner: ScannerConfig) -> BeamCache:
        if self.beams is None:
            self.beams = BeamCache(scanner)
        return self.beams


def predict(motion: Motion, heading_deg: float, speed_mps: float, cfg: SafetyConfig,
            body: Body, work: SafetyWork | None = None) -> np.ndarray:
    """The predicted poses of a DRIVE command (module docstring): (n, 8) rows of the front axle
    centre's x, y and heading in the vehicle frame now, their cosine and sine, and since pose 0
    the front axle's distance driven, the turn and the sideways motion. A view of ``work``'s
    buffer when given."""
    poses = work.poses if work is not None else np.zeros((MAX_POSES, POSE_COLUMNS))
    n = _predict(
        motion.speed_mps, motion.steer_rad, steer_for_heading(heading_deg, cfg),
        max(0.0, speed_mps), cfg.reaction_time_s, cfg.deceleration_mps2, cfg.accel_mps2,
        cfg.wheelbase_m, math.radians(cfg.max_steer_deg), math.radians(cfg.max_steer_rate_dps),
        cfg.distance_margin_m, cfg.step_m, body.reach_m, poses,
    )
    return poses[:n]


@dataclass(frozen=True)
class Sweep:
    """One predicted stopping sweep and what it met."""

    speed_mps: float  # the command's speed it was predicted for
    length_m: float  # the front axle's distance driven over it
    conflict_m: float | None  # the front axle's distance driven to the first conflict; None: clear
    clearance_m: float | None  # the least clearance found (up to the cap); None: beyond it
    hazard_cell: tuple[int, int] | None  # the hazard cell of that clearance
    hazard_kind: str | None  # "obstacle" or "trench"
    hazard_along_m: float | None  # the front axle's distance driven to the pose of it
    now_m: float  # the clearance of the body where it is now; inf: none within the cap
    evaluated: int  # body-hazard distances computed

    @property
    def clear(self) -> bool:
        return self.conflict_m is None


def sweep(motion: Motion, heading_deg: float, speed_mps: float, cfg: SafetyConfig, body: Body,
          work: SafetyWork, limit_m: float | None = None,
          cap_m: float = CLEARANCE_CAP_M) -> Sweep:
    """The stopping sweep of a DRIVE command over the hazards of the work's map: the first pose
    nearer than ``limit_m`` (default the lateral margin) to one, and the least clearance up to
    ``cap_m`` (a cap at the limit only decides clear or not, and searches far less: the
    bisection's trials)."""
    poses = predict(motion, heading_deg, speed_mps, cfg, body, work)
    limit = cfg.lateral_margin_m if limit_m is None else limit_m
    g, out = work.grid, work.out
    n = poses.shape[0]
    for _ in range(2):
        _sweep(poses, n, work.classes, work.wide, work.known, g.x_min_m, g.y_max_m,
               g.resolution_m, body.x_rear_m, body.x_front_m, body.half_width_m, limit,
               cap_m, CLEARANCE_TOLERANCE_M, 2.0 * cfg.step_m, out)
        if not out[_NEEDS_WIDTHS]:
            break
        work.know_widths(*(int(v) for v in out[_NEED : _NEED + 4]))
    first, at = int(out[_FIRST]), int(out[_AT])
    cell = (int(out[_ROW]), int(out[_COL])) if at >= 0 else None
    kind = None
    if cell is not None:
        kind = "obstacle" if int(work.classes[cell]) == _OBSTACLE else "trench"
    return Sweep(
        speed_mps=speed_mps,
        length_m=float(poses[n - 1, _DIST]),
        conflict_m=float(poses[first, _DIST]) if first < n else None,
        clearance_m=float(out[_BEST]) if at >= 0 else None,
        hazard_cell=cell,
        hazard_kind=kind,
        hazard_along_m=float(poses[at, _DIST]) if at >= 0 else None,
        now_m=float(out[_NOW]),
        evaluated=int(out[_EVALUATED]),
    )


@dataclass(frozen=True)
class Verdict:
    """What the layer makes of one DRIVE command."""

    action: str  # "clear", "slowed", "escape" (the escape rule's crawl), "stopped"
    speed_mps: float  # the speed to send (0 when stopped)
    sweep: Sweep  # the sweep of the command as sent (stopped: of the command as given)
    evaluations: int  # sweeps predicted and searched


def judge(motion: Motion, heading_deg: float, speed_mps: float, cfg: SafetyConfig, body: Body,
          work: SafetyWork) -> Verdict:
    """The verdict on a DRIVE command over the work's map (module docstring: clear, slowed,
    the escape rule, stopped)."""
    v_cmd = max(0.0, speed_mps)
    first = sweep(motion, heading_deg, v_cmd, cfg, body, work)
    if first.now_m < cfg.lateral_margin_m:
        # the body is within the margin already: only a crawl that comes no nearer
        crawl = min(v_cmd, cfg.crawl_speed_mps)
        away = sweep(motion, heading_deg, crawl, cfg, body, work, first.now_m - ESCAPE_SLACK_M)
        if away.clear:
            return Verdict("escape", crawl, away, 2)
        return Verdict("stopped", 0.0, first, 2)
    if first.clear:
        return Verdict("clear", v_cmd, first, 1)
    evaluations = 1
    lo, hi = 0.0, v_cmd
    found = False
    margin = cfg.lateral_margin_m
    while hi - lo > SPEED_STEP_MPS:
        mid = 0.5 * (lo + hi)
        trial = sweep(motion, heading_deg, mid, cfg, body, work, cap_m=margin)
        evaluations += 1
        if trial.clear:
            lo, found = mid, True
        else:
            hi = mid
    v = math.floor(lo * 100.0 + 1e-9) / 100.0  # the command's resolution, never above lo
    if not found or v <= 0.0:
        return Verdict("stopped", 0.0, first, evaluations)
    # the speed sent, swept again in full: its own verdict, and the nearest hazard to report
    sent = sweep(motion, heading_deg, v, cfg, body, work)
    evaluations += 1
    if not sent.clear:  # rounding down made it worse (the arc differs): stop
        return Verdict("stopped", 0.0, first, evaluations)
    return Verdict("slowed", v, sent, evaluations)


@dataclass(frozen=True)
class SafetyReport:
    """The ``safety`` entry of a frame's record: what the layer did."""

    checked: bool  # a DRIVE command was judged by its sweep
    action: str  # clear / slowed / escape / stopped; "" when not checked
    speed_from_mps: float | None = None  # the command's speed before the layer
    speed_to_mps: float | None = None  # and after (0 when stopped)
    stopped: bool = False  # replaced by STOP UNSAFE_COMMAND
    hazard: str | None = None  # the nearest hazard along the sweep: "obstacle" or "trench"
    hazard_xy_m: tuple[float, float] | None = None  # its cell's centre, vehicle frame now
    clearance_m: float | None = None  # the body's least clearance to it along the sweep
    hazard_along_m: float | None = None  # the front axle's distance driven to that pose
    clearance_now_m: float | None = None  # the body's clearance where it is now (within 1 m)
    sweep_m: float | None = None  # the length of the sweep (front axle)
    evaluations: int = 0  # sweeps predicted and searched
    seen_ground_m: float | None = None  # the terrain scanner's ground range along the path
    seen_clear_m: float | None = None  # the front scanner's clear range along the path


@dataclass
class SafetyState:
    """What the layer hands from frame to frame: its work (scratch) and the ranges last seen."""

    work: SafetyWork
    seen: SeenMemory | None = None


def new_safety_state(grid: Grid) -> SafetyState:
    return SafetyState(SafetyWork(grid))


@dataclass(frozen=True)
class GuardInputs:
    """What the frame hands the layer."""

    command_mode: str  # DRIVE or STOP
    heading_deg: float
    speed_mps: float
    classes: np.ndarray  # Terrain classes on the work's grid, reaching behind the body
    path: np.ndarray  # (N, 2) the path's cells on ``view``; empty: none
    view: Grid  # the grid of the path
    motion: Motion | None  # None: no VCU state
    scans: Mapping[str, Scan | Sequence[Scan] | None]
    now_s: float
    now_pose: Pose2D  # the vehicle in the odometry frame now
    pose_at: Callable[[float], Pose2D | None]  # the fusion's pose history


def guard(
    g: GuardInputs, state: SafetyState, limits: dict[str, float], cfg: SafetyConfig,
    vehicle: VehicleConfig, scanners: Mapping[str, ScannerConfig],
) -> tuple[float | None, SafetyReport, SafetyState]:
    """The layer on the frame's command: the speed limits within what was seen
    (``seen_trench``, ``seen_obstacle``) join ``limits``, then a DRIVE command is judged by its
    sweep. Returns the speed to send (None: STOP ``UNSAFE_COMMAND``; for a STOP command the
    speed is meaningless), the report and the state for the next frame."""
    if not cfg.enabled:
        return g.speed_mps, SafetyReport(False, ""), state
    body = Body.of(vehicle)
    work = state.work
    speed = g.speed_mps
    ground = clear = None
    memory = state.seen
    if cfg.seen_limits and len(g.path):
        v = g.view
        work.path.fill(g.path, v.x_min_m, v.y_max_m, v.resolution_m, body.x_front_m)
        names = (cfg.terrain_scanner, cfg.front_scanner)
        ground, clear, memory = seen_ranges(
            g.scans, g.now_s, g.now_pose, g.pose_at, work.path,
            body.half_width_m + cfg.lateral_margin_m, scanners, names,
            work.terrain_beams(scanners[cfg.terrain_scanner]), state.seen,
        )
        found = {
            name: round(stopping_speed(d, cfg.deceleration_mps2, cfg.reaction_time_s,
                                       cfg.distance_margin_m), 3)
            for name, d in (("seen_trench", ground), ("seen_obstacle", clear))
        }
        limits.update(found)
        # the command's resolution is 0.01 m/s: down to it, so that what is judged is sent
        speed = min(speed, math.floor(min(found.values()) * 100.0 + 1e-9) / 100.0)
    new_state = SafetyState(work, memory)
    if not cfg.sweep or g.command_mode != "DRIVE" or g.motion is None:
        return speed, SafetyReport(False, "", seen_ground_m=ground, seen_clear_m=clear), new_state
    work.use_map(g.classes, vehicle.crossable_trench_width_m)
    verdict = judge(g.motion, g.heading_deg, speed, cfg, body, work)
    sw = verdict.sweep
    cell = sw.hazard_cell
    report = SafetyReport(
        checked=True, action=verdict.action, speed_from_mps=g.speed_mps,
        speed_to_mps=verdict.speed_mps, stopped=verdict.action == "stopped",
        hazard=sw.hazard_kind,
        hazard_xy_m=work.grid.cell_centre(*cell) if cell is not None else None,
        clearance_m=sw.clearance_m, hazard_along_m=sw.hazard_along_m,
        clearance_now_m=sw.now_m if math.isfinite(sw.now_m) else None, sweep_m=sw.length_m,
        evaluations=verdict.evaluations, seen_ground_m=ground, seen_clear_m=clear,
    )
    return (None if verdict.action == "stopped" else verdict.speed_mps), report, new_state


def warm_up(cfg: SafetyConfig, vehicle: VehicleConfig, grid: Grid) -> None:
    """Run every kernel once on a map with an obstacle beside the body and a wide trench ahead,
    and on scans of the ground, so that none compiles inside a frame."""
    from augv.core import seen

    work = SafetyWork(grid)
    classes = np.zeros(grid.shape, np.uint8)
    classes[grid.rows // 2, : grid.cols // 4] = _OBSTACLE
    classes[grid.rows - 12 : grid.rows - 4, :] = _TRENCH
    body = Body.of(vehicle)
    work.use_map(classes, vehicle.crossable_trench_width_m)
    judge(Motion(3.0, 0.1), -20.0, 3.0, cfg, body, work)
    judge(Motion(0.0, 0.0), 0.0, 1.0, cfg, body, work)
    work.path.fill(np.array([[0, grid.cols // 2], [grid.rows - 1, grid.cols // 2]]),
                   grid.x_min_m, grid.y_max_m, grid.resolution_m, 0.0)
    scanners = default_scanners()
    beams = np.linspace(-1.0, 1.0, 21)
    reasons = np.zeros(21, np.uint8)
    reasons[:3] = BeamReason.NO_RETURN
    scan = Scan("warm-up", 0.0, beams, np.full(21, 6.0), reasons)
    for sc in scanners.values():
        carry = (1.0, 0.0, 0.0, 0.0)
        seen.ground_range(scan, carry, work.path, 1.7, sc, seen.BeamCache(sc))
        seen.clear_range(scan, carry, work.path, sc)
