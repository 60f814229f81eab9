"""The navigation frame as one pure function: inputs snapshot + state -> command, state, record.

Every 100 ms the process takes a snapshot of the newest input of each kind — each scanner's
scan, the GPS fix, the VCU state, the road centroids, each with its host receive time — and
calls :func:`step` with it, the state the previous call returned and the configuration.
:func:`step` reads no clock, does no I/O and keeps no global state: the same inputs and the same
state give the same command and record, bit for bit (the optional ``timer``, for the per-stage
timings, is the one thing read from outside, and only into ``record.timings``).

Order of work (paper Figure 3):

1. **Inputs**: the age of each against its limit (``[limits]``), its health (OK / STALE /
   FAULT / ABSENT: never seen is ABSENT, older than its limit STALE, a fault the supervisor
   reports FAULT), and what the messages say (:func:`check_inputs`): ``gps_time``, the newest
   epoch fresh by the receiver's own clock, and ``gps_jump`` (:mod:`augv.core.gps_checks`); a
   blind scanner FAULT, its implausible scans kept from the fusion
   (:mod:`augv.core.scan_checks`);
2. **Ego-motion and laser memory** (:mod:`augv.core.fusion`) from the VCU's speed and yaw rate;
3. **Position estimate** (:mod:`augv.core.estimator`) from the VCU and each new GPS fix, and
   across the route leg from the road the camera sees where the leg runs along it
   (:mod:`augv.core.roadfix`);
4. **Grid** of terrain classes sampled from the memory, road centroids carried to now
   (:mod:`augv.core.roads`), **cost map** with C-space growth for the current speed and the
   clearance band (:mod:`augv.core.costmap`). With ``[cspace] body_behind`` the cost map is
   built on a grid reaching back past the vehicle's body (``vehicle.length_m`` plus the largest
   longitudinal growth) and then cut to the view, so obstacles beside and behind the front axle,
   which the laser memory still holds, grow into the view and keep the path from turning the
   body into them; marks inside the vehicle's own footprint are ignored (nothing can be there);
5. **Target**: the bearing of the route's look-ahead point (:mod:`augv.core.waypoints`) in the
   vehicle frame, taken out to where it leaves the view while the route goes on beyond that
   point (the point itself near the route's end); while the heading is not known yet (the
   vehicle has not moved), straight ahead at the ``[limits]`` start speed until the course over
   ground gives it;
6. **Local goal** (the reachable cell nearest the target), **MDT** path, **heading** by pure
   pursuit and **speed** (:mod:`augv.core.guidance`); when the window and the laser memory's
   far window are blocked towards the route, the goal is taken towards the target of a bounded
   search along the obstacle instead, which gives up with ``BLOCKED`` (:mod:`augv.core.search`);
7. **Decision**, the first that applies: ``OPERATOR`` (the VCU is in MANUAL or its emergency
   stop is on), ``STALE_VEHICLE_STATE``, ``LASER_BLIND`` (every scanner that is not OK is blind)
   or ``STALE_LASER`` (a scanner stale, absent or faulted), ``STALE_GPS`` (no GPS message within
   ``gps_timeout_s``), ``GPS_FROZEN`` (no epoch fresh by the receiver's clock within it, the
   clock untrusted), ``GPS_JUMP``, ``STALE_GPS`` (no valid fix within ``gps_fix_timeout_s``, or
   no position yet), ``ARRIVED``, ``BLOCKED`` (the search gave up), ``NO_PATH``; otherwise
   ``DRIVE``.
   A STOP command asks for speed 0 and keeps the path's heading;
8. **Safety layer** (:mod:`augv.core.safety`): the speed limits within what was seen join the
   limits, and a DRIVE command whose whole body's stopping sweep would come within the margin
   of a hazard of the fused map is slowed, or becomes STOP ``UNSAFE_COMMAND``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from augv.core.config import NavConfig, spec
from augv.core.costmap import CostMap, CostMapParams, Terrain, build_cost_map
from augv.core.errors import EncodeError
from augv.core.estimator import EstimatorConfig, Pose, PoseEstimator
from augv.core.fusion import (
    FusionConfig,
    FusionReport,
    FusionState,
    fusion_update,
    new_fusion_state,
    sample_grid,
)
from augv.core.geodesy import LocalFrame
from augv.core.gps_checks import (
    ClockState,
    GpsCheckConfig,
    JumpState,
    clock_update,
    jump_update,
)
from augv.core.grid import Grid
from augv.core.guidance import (
    GuidanceConfig,
    choose_speed,
    hold_path,
    leave_margin,
    metres_per_value,
    pursue,
    select_goal,
    start_cell,
    view_exit,
)
from augv.core.mounts import ScannerConfig, default_scanners
from augv.core.planner import Planner
from augv.core.protocols.can import COMMAND, STATUS, CanCodec, VcuState
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.roadfix import RoadFixConfig, RoadFixReport, correct_from_road
from augv.core.roads import RoadCentroids, RoadConfig, RoadReport, roads_in_vehicle_frame
from augv.core.route import LocalRoute, RouteConfig
from augv.core.safety import (
    Body,
    GuardInputs,
    Motion,
    SafetyConfig,
    SafetyReport,
    SafetyState,
    guard,
    new_safety_state,
)
from augv.core.scan_checks import BlindState, ScanCheckConfig, assess_scan, blind_update
from augv.core.search import FarWindow, SearchConfig, SearchState, search_step, window_blocked
from augv.core.waypoints import Guidance, WaypointConfig, WaypointTracker


class Health(StrEnum):
    """An input's health this frame (``NAV_Status`` carries it as the DBC's value table)."""

    OK = "OK"  # within its limit
    STALE = "STALE"  # older than its limit
    FAULT = "FAULT"  # its driver says it is faulted
    ABSENT = "ABSENT"  # never received


class Mode(StrEnum):
    """``NAV_Command.Mode``."""

    DRIVE = "DRIVE"
    STOP = "STOP"


class StopReason(StrEnum):
    """``NAV_Command.StopReason``: the names of the DBC's value table (``docs/can.md`` says what
    each means); the codec sends the name, so a reason missing from the DBC is refused there."""

    NONE = "NONE"
    STALE_GPS = "STALE_GPS"
    STALE_LASER = "STALE_LASER"
    STALE_VEHICLE_STATE = "STALE_VEHICLE_STATE"
    NO_PATH = "NO_PATH"
    ARRIVED = "ARRIVED"
    OVERRUN = "OVERRUN"
    SHUTDOWN = "SHUTDOWN"
    OPERATOR = "OPERATOR"
    STARTUP = "STARTUP"
    INTERNAL_ERROR = "INTERNAL_ERROR"
    GPS_FROZEN = "GPS_FROZEN"
    GPS_JUMP = "GPS_JUMP"
    LASER_BLIND = "LASER_BLIND"
    BUS_CONFLICT = "BUS_CONFLICT"
    UNSAFE_COMMAND = "UNSAFE_COMMAND"
    BLOCKED = "BLOCKED"


OK, STALE, FAULT, ABSENT = Health.OK, Health.STALE, Health.FAULT, Health.ABSENT
DRIVE, STOP = Mode.DRIVE, Mode.STOP


@dataclass(frozen=True)
class LimitsConfig:
    """``[limits]``: how old each input may be before the frame stops the vehicle, and how the
    vehicle starts before its heading is known."""

    laser_timeout_s: float = field(
        default=0.1, metadata=spec(min=0.01, max=10.0, doc="scan older: STALE_LASER")
    )
    gps_timeout_s: float = field(
        default=0.18, metadata=spec(min=0.01, max=60.0, doc="no GPS message for this: STALE_GPS")
    )
    gps_fix_timeout_s: float = field(
        default=3.0,
        metadata=spec(min=0.05, max=600.0, doc="no valid fix for this (outage): STALE_GPS"),
    )
    vcu_timeout_s: float = field(
        default=0.1, metadata=spec(min=0.01, max=10.0, doc="VCU_State older: STALE_VEHICLE_STATE")
    )
    road_timeout_s: float = field(
        default=0.5, metadata=spec(min=0.01, max=60.0, doc="centroids older: road input STALE")
    )
    start_speed_mps: float = field(
        default=2.5,
        metadata=spec(min=0.0, max=10.0, doc="speed cap while the heading is not yet known"),
    )


@dataclass(frozen=True)
class FrameInputs:
    """The snapshot of one frame. Times are host monotonic seconds, the base of ``now_s``."""

    now_s: float
    # each scanner's newest scan, or all its scans since the last frame, oldest first (the
    # fusion uses every one: a fast scanner's single line may hold what the newest missed)
    scans: Mapping[str, Scan | Sequence[Scan] | None]
    fix: GpsFix | None = None
    vcu: VcuState | None = None
    vcu_rx_s: float | None = None
    roads: RoadCentroids | None = None
    faults: Mapping[str, str] = field(default_factory=dict)  # input -> why it is FAULT


@dataclass(frozen=True)
class Command:
    mode: Mode
    heading_deg: float  # relative, positive to the left
    speed_mps: float
    stop_reason: StopReason = StopReason.NONE

    def signals(self) -> dict[str, float | str]:
        return {
            "Heading": self.heading_deg,
            "Speed": self.speed_mps,
            "Mode": self.mode,
            "StopReason": self.stop_reason,
        }


def stop_command(reason: StopReason | str, heading_deg: float = 0.0) -> Command:
    """A STOP that asks for speed 0 and says why (a name of :class:`StopReason`)."""
    return Command(STOP, heading_deg, 0.0, StopReason(reason))


def command_frame(
    codec: CanCodec, command: Command, *, counter: int, data_id: int
) -> tuple[Command, bytes]:
    """The protected ``NAV_Command`` payload of ``command``, and the command it carries: a value
    the DBC does not allow is an internal error, and ``STOP INTERNAL_ERROR`` (which always
    encodes) goes out instead. The one send rule of the process and the simulations."""
    try:
        return command, codec.encode(COMMAND, command.signals(), counter=counter,
                                     data_id=data_id)
    except EncodeError:
        stop = stop_command(StopReason.INTERNAL_ERROR)
        return stop, codec.encode(COMMAND, stop.signals(), counter=counter, data_id=data_id)


STATUS_COUNT_MAX = 0xFFFF  # NAV_Status's 16-bit counters saturate there


def status_signals(
    health: Mapping[str, InputHealth], fix: GpsFix | None, *, overruns: int, can_rejects: int
) -> dict[str, float | int | str]:
    """``NAV_Status``'s signals: each input's health this frame (``health``: a frame record's
    ``inputs``; empty before the first frame), the quality of the receiver's newest fix, the
    frames that overran and the VCU_States rejected (:meth:`VcuStateInput.rejected
    <augv.core.inputs.VcuStateInput.rejected>`), the counters saturating at 65535."""

    def h(key: str) -> str:
        got = health.get(key)
        return got.health if got is not None else ABSENT

    lasers = sorted(k for k in health if k.startswith("lasers."))
    return {
        "GpsFixQuality": int(fix.quality) if fix is not None and fix.quality is not None
        and 0 <= fix.quality <= 8 else 0,
        # the first of the GPS's inputs that is not OK: messages, the receiver's clock, jumps,
        # a valid fix
        "GpsHealth": next((h(k) for k in ("gps", "gps_time", "gps_jump", "gps_fix")
                           if h(k) != OK and k in health), OK if health else ABSENT),
        "Laser1Health": h(lasers[0]) if lasers else ABSENT,
        "Laser2Health": h(lasers[1]) if len(lasers) > 1 else ABSENT,
        "VehicleStateHealth": h("vehicle"),
        "RoadHealth": h("roads"),
        "FrameOverruns": min(int(overruns), STATUS_COUNT_MAX),
        "CanRejects": min(int(can_rejects), STATUS_COUNT_MAX),
    }


def status_frame(
    codec: CanCodec, signals: Mapping[str, float | int | str], *, counter: int, data_id: int
) -> bytes:
    """The protected ``NAV_Status`` payload of ``signals`` (:func:`status_signals`; counters
    given as ints saturate at 65535). A value the DBC does not allow raises
    :class:`~augv.core.errors.EncodeError`: there is nothing to send. The one rule of augv run
    and the fast simulation, as :func:`command_frame` is for the command."""
    values = dict(signals)
    for key in ("FrameOverruns", "CanRejects"):
        if isinstance(values.get(key), int):
            values[key] = min(int(values[key]), STATUS_COUNT_MAX)
    return codec.encode(STATUS, values, counter=counter, data_id=data_id)


@dataclass(frozen=True)
class FrameConfig(NavConfig):
    """The navigation core's configuration: the planning sections and the frame's own."""

    scanners: dict[str, ScannerConfig] = field(default_factory=default_scanners)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    roads: RoadConfig = field(default_factory=RoadConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    road_fix: RoadFixConfig = field(default_factory=RoadFixConfig)
    route: RouteConfig = field(default_factory=RouteConfig)
    waypoints: WaypointConfig = field(default_factory=WaypointConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    gps_checks: GpsCheckConfig = field(default_factory=GpsCheckConfig)
    scan_checks: ScanCheckConfig = field(default_factory=ScanCheckConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    search: SearchConfig = field(default_factory=SearchConfig)

    def check(self, where: str) -> None:
        super().check(where)
        self.fusion.check_setup(Grid.from_config(self.grid), self.scanners, where + " [fusion]")
        self.safety.check_setup(self.scanners, where + " [safety]")


@dataclass(frozen=True)
class InputHealth:
    health: Health
    age_s: float | None  # since the input's newest message; None: never
    why: str = ""
    reason: StopReason | None = None  # the STOP this input asks for, where not its kind's own


@dataclass
class Workspace:
    """Buffers a frame reuses (planners, grids). Scratch: they hold no state between
    frames that changes a result."""

    grid: Grid
    params: CostMapParams
    planner: Planner
    reach: Planner
    start: tuple[int, int] | None
    metres_per_value: float
    # the grid the cost map is built on: the view, reaching ``back_rows`` further back when the
    # body's sweep counts (obstacles in the blind zone grow into the view); ``body`` marks the
    # vehicle's own footprint on it, where nothing can be (a mark there is a false one)
    costmap_grid: Grid
    back_rows: int
    body: np.ndarray
    far: FarWindow | None = None  # the search's far window (augv.core.search)


def _costmap_grid(cfg: FrameConfig, grid: Grid) -> tuple[Grid, int, np.ndarray]:
    back_m = 0.0
    if cfg.cspace.body_behind:
        back_m = cfg.vehicle.length_m + cfg.cspace.longitudinal_max_m
    rows = math.ceil(back_m / grid.resolution_m - 1e-9)
    ext = Grid(grid.rows + rows, grid.cols, grid.resolution_m,
               grid.x_min_m - rows * grid.resolution_m, grid.y_max_m)
    xs, ys = ext.cell_centres()
    return ext, rows, Body.of(cfg.vehicle).covers(xs, ys)


def _safety_grid(cfg: FrameConfig, costmap_grid: Grid) -> Grid:
    """The grid the safety layer finds hazards on: the cost map's when it reaches a cell past
    the body's rear and the layer's margin (``[cspace] body_behind``), else that grid reaching
    so far back."""
    res = costmap_grid.resolution_m
    need = Body.of(cfg.vehicle).x_rear_m - cfg.safety.lateral_margin_m - res
    rows = max(0, math.ceil((costmap_grid.x_min_m - need) / res - 1e-9))
    return Grid(costmap_grid.rows + rows, costmap_grid.cols, res,
                costmap_grid.x_min_m - rows * res, costmap_grid.y_max_m)


@dataclass
class FrameState:
    """What one frame hands the next. The laser memory and the estimator are updated in place:
    :func:`step` consumes the state it is given (see :class:`augv.core.fusion.FusionState`)."""

    fusion: FusionState
    estimator: PoseEstimator | None  # None until a first fix gives the frame (no route)
    tracker: WaypointTracker | None
    work: Workspace
    time_s: float | None = None
    command: Command = field(default_factory=lambda: stop_command(StopReason.STARTUP))
    last_fix_key: tuple[object, ...] | None = None
    last_valid_fix_s: float | None = None
    last_vcu_rx_s: float | None = None
    seq: int = 0
    started: bool = False  # a frame has seen every input: until then a STOP says STARTUP
    last_scan_s: dict[str, float] = field(default_factory=dict)  # newest scan seen, by scanner
    goal_odom: np.ndarray | None = None  # the last goal in the odometry frame (goal hysteresis)
    path_odom: np.ndarray | None = None  # the last path, (N, 2) in the odometry frame (ditto)
    road_key: tuple[int, float] | None = None  # the camera image the road fix measured last
    # the receiver's own clock, the jump check (augv.core.gps_checks) and whether the newest
    # epoch was fresh by that clock (a refinement of it inherits the verdict)
    gps_clock: ClockState = field(default_factory=ClockState)
    gps_jump: JumpState = field(default_factory=JumpState)
    fix_fresh: bool = True
    blind: dict[str, BlindState] = field(default_factory=dict)  # by scanner (scan_checks)
    safety: SafetyState | None = None  # the safety layer's buffers and last ground range
    search: SearchState = field(default_factory=SearchState)  # augv.core.search


def new_state(cfg: FrameConfig, route: LocalRoute | None = None) -> FrameState:
    """The state before the first frame. Without a route the target is straight ahead (a
    vehicle that follows the view), and the local frame's origin is the route configuration's
    or, lacking one, the first fix's."""
    grid = Grid.from_config(cfg.grid)
    planner_args = {
        "diagonal": cfg.planner.diagonal,
        "implementation": cfg.planner.implementation,
        "impassable": cfg.costs.obstacle,
        "unreachable": cfg.costs.unreachable,
    }
    planner = Planner(grid.shape, **planner_args)  # type: ignore[arg-type]
    cm_grid, back_rows, body = _costmap_grid(cfg, grid)
    work = Workspace(
        grid=grid,
        params=CostMapParams.from_config(cfg),
        planner=planner,
        reach=Planner(grid.shape, **planner_args),  # type: ignore[arg-type]
        start=start_cell(grid),
        metres_per_value=metres_per_value(
            cfg.costs.cross_country, planner.scale, grid.resolution_m
        ),
        costmap_grid=cm_grid,
        back_rows=back_rows,
        body=body,
        far=(FarWindow(cfg.search, grid.x_min_m, cfg.fusion.map_resolution_m)
             if cfg.search.enabled else None),
    )
    return FrameState(
        fusion=new_fusion_state(cfg.fusion, grid),
        estimator=PoseEstimator(route.frame, cfg.estimator) if route is not None else None,
        tracker=WaypointTracker(route, cfg.waypoints) if route is not None else None,
        work=work,
        safety=new_safety_state(_safety_grid(cfg, cm_grid)),
    )


@dataclass(frozen=True)
class FrameRecord:
    """Everything a person needs to see one frame (the status socket, the pictures, replays)."""

    seq: int
    time_s: float
    command: Command
    inputs: dict[str, InputHealth]
    classes: np.ndarray  # (rows, cols) uint8 Terrain, sampled from the laser memory
    costmap: CostMap
    start: tuple[int, int] | None
    goal: tuple[int, int] | None
    path: np.ndarray  # (N, 2) cells from start to goal; empty: none
    lookahead: tuple[int, int] | None
    target_xy: tuple[float, float]  # the target in the vehicle frame, metres
    pose: Pose | None
    waypoint: Guidance | None
    speed_limits: dict[str, float]
    fusion: FusionReport
    roads: RoadReport
    fix_outcome: str | None  # what the estimator did with this frame's new fix
    road_fix: RoadFixReport  # what the road the camera sees did to the estimate
    timings: dict[str, float]  # seconds per stage, when a timer was given
    safety: SafetyReport | None = None  # what the safety layer did (augv.core.safety)
    search: SearchState | None = None  # the search along a blocking obstacle (augv.core.search)


def _age(now: float, t: float | None) -> float | None:
    return None if t is None else now - t


def _health(age: float | None, limit: float, fault: str | None) -> InputHealth:
    if fault:
        return InputHealth(FAULT, age, fault)
    if age is None:
        return InputHealth(ABSENT, None, "never received")
    if not age <= limit:
        return InputHealth(STALE, age, f"{age:.3f} s old, limit {limit} s")
    return InputHealth(OK, age)


def scans_given(given: Scan | Sequence[Scan] | None) -> list[Scan]:
    """One scanner's entry of :attr:`FrameInputs.scans` as a list, oldest first."""
    if given is None:
        return []
    if isinstance(given, Scan):
        return [given]
    return [s for s in given if s is not None]


def _newest_scan_s(given: Scan | Sequence[Scan] | None) -> float | None:
    times = [float(s.host_time) for s in scans_given(given)]
    return max(times) if times else None


@dataclass(frozen=True)
class InputChecks:
    """This frame's verdicts of the checks on what the inputs say, not only on when they came:
    the receiver's own clock and the jump check (:mod:`augv.core.gps_checks`), each scanner's
    blindness (:mod:`augv.core.scan_checks`)."""

    clock: ClockState
    fix_fresh: bool  # the frame's fix is fresh by the receiver's clock (or carries no time)
    new_fix: bool  # the frame's fix was not seen by the frame before
    blind: dict[str, BlindState]
    plausible: dict[str, Scan | Sequence[Scan] | None]  # the scans that reach the fusion
    valid_fix_s: float | None  # host time of the newest valid fix fresh by the clock


def _fix_key(fix: GpsFix | None) -> tuple[object, ...] | None:
    return None if fix is None else (fix.time_us, fix.revision, fix.host_time)


def check_inputs(inputs: FrameInputs, state: FrameState, cfg: FrameConfig) -> InputChecks:
    """Run the plausibility checks over this frame's new messages (pure: ``state`` is read,
    not changed)."""
    fix = inputs.fix
    clock, fresh = state.gps_clock, state.fix_fresh
    new_fix = fix is not None and _fix_key(fix) != state.last_fix_key
    if fix is not None and new_fix and fix.time_us is not None and (
        fix.revision == 0 or clock.last_tod_s != fix.time_us / 1e6
    ):
        # a new epoch (a refinement of the last one inherits its verdict)
        clock, verdict = clock_update(clock, fix, cfg.gps_checks)
        fresh = verdict.fresh
    elif fix is not None and new_fix and fix.time_us is None:
        fresh = True  # nothing to judge it by: as before the check
    valid_s = state.last_valid_fix_s
    if fix is not None and fix.valid and fresh:
        valid_s = fix.host_time
    blind = dict(state.blind)
    plausible: dict[str, Scan | Sequence[Scan] | None] = dict(inputs.scans)
    for name, scanner in cfg.scanners.items():
        given = scans_given(inputs.scans.get(name))
        if not given:
            continue
        last = state.last_scan_s.get(name, -math.inf)
        b = blind.get(name, BlindState())
        kept = []
        for scan in sorted(given, key=lambda sc: float(sc.host_time)):
            why = assess_scan(scan, scanner, cfg.scan_checks)
            if float(scan.host_time) > last:
                b = blind_update(b, float(scan.host_time), why, cfg.scan_checks)
            if not why:
                kept.append(scan)
        blind[name] = b
        plausible[name] = kept
    return InputChecks(clock, fresh, new_fix, blind, plausible, valid_s)


def assess_inputs(
    inputs: FrameInputs,
    state: FrameState,
    cfg: FrameConfig,
    checks: InputChecks | None = None,
) -> dict[str, InputHealth]:
    """Each input's health this frame: ``lasers.<name>``, ``gps`` (a message within its limit),
    ``gps_time`` (an epoch fresh by the receiver's own clock within the same limit), ``gps_fix``,
    ``gps_jump``, ``vehicle``, ``roads``. ``checks``: this frame's (:func:`check_inputs`, run
    here when not given)."""
    if checks is None:
        checks = check_inputs(inputs, state, cfg)
    now, lim, faults = inputs.now_s, cfg.limits, inputs.faults
    out: dict[str, InputHealth] = {}
    for name in sorted(cfg.scanners):
        key = f"lasers.{name}"
        newest = _newest_scan_s(inputs.scans.get(name))
        if newest is None or (name in state.last_scan_s and state.last_scan_s[name] > newest):
            newest = state.last_scan_s.get(name)  # no new scan this frame: the last one's age
        health = _health(_age(now, newest), lim.laser_timeout_s, faults.get(key))
        blind = checks.blind.get(name)
        if health.health == OK and blind is not None and blind.blind:
            health = InputHealth(FAULT, health.age_s, f"blind: {blind.why}",
                                 StopReason.LASER_BLIND)
        out[key] = health
    fix = inputs.fix
    out["gps"] = _health(_age(now, fix.host_time if fix else None), lim.gps_timeout_s,
                         faults.get("gps"))
    out["gps_time"] = _clock_health(checks.clock, now, lim.gps_timeout_s)
    out["gps_fix"] = _health(_age(now, checks.valid_fix_s), lim.gps_fix_timeout_s, None)
    out["gps_jump"] = _jump_health(state.gps_jump, cfg)
    out["vehicle"] = _health(_age(now, inputs.vcu_rx_s), lim.vcu_timeout_s, faults.get("vehicle"))
    roads = inputs.roads
    out["roads"] = _health(_age(now, roads.time_s if roads else None), lim.road_timeout_s,
                           faults.get("roads"))
    return out


def _clock_health(clock: ClockState, now: float, limit: float) -> InputHealth:
    if clock.epochs == 0:
        return InputHealth(ABSENT, None, "no epoch with a time")
    age = _age(now, clock.fresh_s)
    if age is not None and age <= limit:
        return InputHealth(OK, age)
    if not clock.trusted or clock.why:
        return InputHealth(FAULT, age, f"receiver clock: {clock.why}", StopReason.GPS_FROZEN)
    return InputHealth(STALE, age, f"no fresh epoch for {age:.3f} s, limit {limit} s"
                       if age is not None else "no fresh epoch")


def _jump_health(jump: JumpState, cfg: FrameConfig) -> InputHealth:
    if jump.active:
        return InputHealth(FAULT, None, jump.why(cfg.gps_checks), StopReason.GPS_JUMP)
    return InputHealth(OK, None)


def decide(
    health: Mapping[str, InputHealth],
    vcu: VcuState | None,
    pose: Pose | None,
    waypoint: Guidance | None,
    has_path: bool,
) -> StopReason | None:
    """The stop reason, or None to drive (the order of the module docstring)."""
    if health["vehicle"].health == OK and vcu is not None and (
        vcu.drive_mode != "AUTO" or vcu.emergency_stop
    ):
        return StopReason.OPERATOR
    if health["vehicle"].health != OK:
        return StopReason.STALE_VEHICLE_STATE
    lasers = [h for k, h in health.items() if k.startswith("lasers.") and h.health != OK]
    if lasers:
        if all(h.reason == StopReason.LASER_BLIND for h in lasers):
            return StopReason.LASER_BLIND
        return StopReason.STALE_LASER
    if health["gps"].health != OK:
        return StopReason.STALE_GPS
    for key in ("gps_time", "gps_jump"):
        h = health.get(key)
        if h is not None and h.health != OK:
            return h.reason or StopReason.STALE_GPS
    if health["gps_fix"].health != OK:
        return StopReason.STALE_GPS
    if pose is None or not pose.initialised:
        return StopReason.STALE_GPS
    if waypoint is not None and waypoint.arrived:
        return StopReason.ARRIVED
    if not has_path:
        return StopReason.NO_PATH
    return None


def _newest_scans(
    last: Mapping[str, float], scans: Mapping[str, Scan | Sequence[Scan] | None]
) -> dict[str, float]:
    out = dict(last)
    for name, given in scans.items():
        t = _newest_scan_s(given)
        if t is not None and math.isfinite(t) and t > out.get(name, -math.inf):
            out[name] = t
    return out


def step(
    inputs: FrameInputs,
    state: FrameState,
    cfg: FrameConfig,
    timer: Callable[[], float] | None = None,
) -> tuple[Command, FrameState, FrameRecord]:
    """One navigation frame (see the module docstring). Consumes ``state``."""
    marks: list[tuple[str, float]] = []

    def lap(stage: str) -> None:
        if timer is not None:
            marks.append((stage, timer()))

    lap("start")
    now = inputs.now_s
    work = state.work
    grid = work.grid
    checks = check_inputs(inputs, state, cfg)
    health = assess_inputs(inputs, state, cfg, checks)
    vcu = inputs.vcu if health["vehicle"].health == OK else None
    speed = vcu.speed_mps if vcu is not None else math.nan
    yaw_dps = vcu.yaw_rate_dps if vcu is not None else math.nan

    # an implausible scan never reaches the memory (scan_checks)
    fusion, freport = fusion_update(
        state.fusion, checks.plausible, speed_mps=speed, yaw_rate_rps=math.radians(yaw_dps),
        now_s=now, cfg=cfg.fusion, scanners=cfg.scanners,
    )
    lap("fusion")

    estimator = state.estimator
    fix = inputs.fix
    fix_outcome = None
    jump = state.gps_jump
    key = _fix_key(fix)
    # a fix that is not fresh by the receiver's own clock is not given to the estimator
    usable = fix is not None and checks.new_fix and checks.fix_fresh
    if (fix is not None and usable and fix.valid and estimator is None
            and fix.lat is not None and fix.lon is not None):
        estimator = PoseEstimator(LocalFrame(fix.lat, fix.lon), cfg.estimator)
    if estimator is not None:
        fresh_vcu = inputs.vcu_rx_s is not None and inputs.vcu_rx_s != state.last_vcu_rx_s
        if vcu is not None and fresh_vcu:
            estimator.update_vcu(inputs.vcu_rx_s, vcu.speed_mps, vcu.yaw_rate_dps)
        if fix is not None and usable:
            outcome = estimator.update_gps(fix).value
            fix_outcome = str(outcome)
            jump = jump_update(jump, fix_outcome, estimator.last_offset_m, fix.host_time,
                               cfg.estimator.relock_offset_m, cfg.gps_checks)
        estimator.advance(now)
    roads, rreport = roads_in_vehicle_frame(fusion.poses, inputs.roads, cfg.roads)
    road_fix, road_key = correct_from_road(now, estimator, state.tracker, inputs.roads, roads,
                                           state.road_key, cfg.road_fix)
    health["gps_jump"] = _jump_health(jump, cfg)
    pose = estimator.pose() if estimator is not None else None
    lap("estimate")

    classes = sample_grid(fusion, work.costmap_grid)
    classes[work.body] = Terrain.CROSS_COUNTRY
    costmap = build_cost_map(
        work.params, work.costmap_grid, terrain=classes, roads=roads,
        speed_mps=max(0.0, speed) if math.isfinite(speed) else 0.0, first_row=work.back_rows,
    )
    around = classes  # reaching behind the front axle: the safety layer's map
    classes = classes[work.back_rows :]
    lap("costmap")

    waypoint = None
    target = view_exit(grid, 0.0)
    heading_known = pose is not None and pose.initialised and pose.heading_known
    if state.tracker is not None and heading_known and pose is not None:
        waypoint = state.tracker.update(pose.east_m, pose.north_m, pose.heading_rad)
        target = (waypoint.lookahead_x_m, waypoint.lookahead_y_m)
        if waypoint.remaining_m > math.hypot(*target) + 1.0:
            # the route goes on past the look-ahead point: aim at where its bearing leaves the
            # view, not at the point itself (a point hidden behind an obstacle would make the
            # goal the near side of the obstacle: the vehicle would drive up to it)
            target = view_exit(grid, math.atan2(target[1], target[0]))
    start = work.start
    goal = None
    path = np.empty((0, 2), dtype=np.int64)
    g = cfg.guidance
    held = None
    if state.goal_odom is not None:
        x, y = fusion.pose.to_vehicle(state.goal_odom)[0]
        held = (float(x), float(y))
    plan_cost = costmap.cost
    if start is not None:
        relieved = leave_margin(costmap.cost, costmap.cspace, costmap.obstacle, start, grid,
                                cfg.cspace.lateral_margin_m, cfg.costs.obstacle)
        if relieved is not None:
            plan_cost = relieved
        goal = select_goal(
            work.reach, plan_cost, start, target, grid,
            cost_weight=g.goal_cost_weight, metres_per_value=work.metres_per_value,
            held=held, hold_m=g.goal_hold_m, hold_radius_m=g.goal_hold_radius_m,
        )
        if goal is not None and costmap.cspace[goal]:
            goal = None  # only a start leaving the margin may cross C-space, never end in it
    search, blocked_stop = _search(state, cfg, now, waypoint, target, goal, classes, fusion)
    if search.target is not None and start is not None:
        # the window is blocked towards the route: the goal is taken towards the search's
        # target along the obstacle instead (augv.core.search)
        target = search.target
        goal = select_goal(
            work.reach, plan_cost, start, target, grid,
            cost_weight=g.goal_cost_weight, metres_per_value=work.metres_per_value,
            held=held, hold_m=g.goal_hold_m, hold_radius_m=g.goal_hold_radius_m,
        )
        if goal is not None and costmap.cspace[goal]:
            goal = None
    if goal is not None and held is not None and state.path_odom is not None:
        gx, gy = grid.cell_centre(*goal)
        if math.hypot(gx - held[0], gy - held[1]) <= g.goal_hold_radius_m:
            # the same goal as last frame: keep to the last path's side (a new goal is planned
            # for afresh, so a path that went to a stopgap goal is not kept to); on the
            # planner's own copy: the record shows the cost map as it was built
            if plan_cost is costmap.cost:
                plan_cost = plan_cost.copy()
            hold_path(plan_cost, fusion.pose.to_vehicle(state.path_odom), grid,
                      cfg.costs.obstacle, g.path_hold_cost, g.path_hold_radius_m)
    if (
        goal is not None
        and start is not None
        and work.planner.solve(plan_cost, goal, start) < work.planner.unreachable
    ):
        path = work.planner.last_path()
    lap("plan")

    heading = 0.0
    speed_cmd = 0.0
    lookahead = None
    limits: dict[str, float] = {}
    last_speed = state.command.speed_mps
    dt = 0.0 if state.time_s is None else max(0.0, now - state.time_s)
    if len(path) > 0:
        current = speed if math.isfinite(speed) else 0.0
        heading, lookahead, la_dist = pursue(
            path, grid, current, cfg.guidance, blocked=costmap.cspace
        )
        std = pose.position_sigma_m if pose is not None else math.inf
        speed_cmd, limits = choose_speed(
            path, costmap, grid, heading, la_dist, last_speed, dt, std, cfg.guidance
        )
        if not heading_known:
            limits["start"] = cfg.limits.start_speed_mps
        if waypoint is not None and waypoint.speed_limit_mps is not None:
            limits["route"] = waypoint.speed_limit_mps
        speed_cmd = min(speed_cmd, *limits.values())
    reason = decide(health, inputs.vcu if health["vehicle"].health == OK else None, pose,
                    waypoint, len(path) > 0)
    started = state.started or all(
        h.health != ABSENT for k, h in health.items() if k != "roads"
    )
    if blocked_stop and reason in (None, StopReason.NO_PATH):
        reason = StopReason.BLOCKED  # the search gave up (augv.core.search)
    if not started and reason is not None and reason.startswith("STALE"):
        reason = StopReason.STARTUP
    heading = max(-180.0, min(180.0, heading))
    if reason is None:
        command = Command(DRIVE, heading, round(speed_cmd, 2))
    else:
        command = stop_command(reason, heading)
    lap("guidance")
    command, safety, safety_state = _guard(command, inputs, state, cfg, fusion, vcu, around,
                                           path, limits)
    lap("safety")

    new = FrameState(
        fusion=fusion,
        estimator=estimator,
        tracker=state.tracker,
        work=work,
        time_s=now,
        command=command,
        last_fix_key=key if key is not None else state.last_fix_key,
        last_valid_fix_s=checks.valid_fix_s,
        last_vcu_rx_s=inputs.vcu_rx_s if vcu is not None else state.last_vcu_rx_s,
        seq=state.seq + 1,
        started=started,
        last_scan_s=_newest_scans(state.last_scan_s, inputs.scans),
        goal_odom=(
            fusion.pose.to_odometry(np.array([grid.cell_centre(*goal)])) if goal is not None
            else None
        ),
        path_odom=(
            fusion.pose.to_odometry(grid.cells_to_metres(path)) if len(path) > 1 else None
        ),
        road_key=road_key,
        gps_clock=checks.clock,
        gps_jump=jump,
        fix_fresh=checks.fix_fresh,
        blind=checks.blind,
        safety=safety_state,
        search=search.state,
    )
    timings = {
        stage: t - marks[i - 1][1] for i, (stage, t) in enumerate(marks) if i > 0
    }
    if marks:
        timings["total"] = marks[-1][1] - marks[0][1]
    record = FrameRecord(
        seq=new.seq, time_s=now, command=command, inputs=health, classes=classes,
        costmap=costmap, start=start, goal=goal, path=path, lookahead=lookahead,
        target_xy=target, pose=pose, waypoint=waypoint, speed_limits=limits, fusion=freport,
        roads=rreport, fix_outcome=fix_outcome, road_fix=road_fix, timings=timings,
        safety=safety, search=search.state,
    )
    return command, new, record


@dataclass(frozen=True)
class _Search:
    state: SearchState
    target: tuple[float, float] | None


def _search(
    state: FrameState, cfg: FrameConfig, now: float, waypoint: Guidance | None,
    target: tuple[float, float], goal: tuple[int, int] | None, classes: np.ndarray,
    fusion: FusionState,
) -> tuple[_Search, bool]:
    """The search along a blocking obstacle (:mod:`augv.core.search`), on a route with the
    heading known: its state, the target it steers to, and whether it gave up (STOP BLOCKED)."""
    if not cfg.search.enabled or waypoint is None or waypoint.arrived:
        return _Search(SearchState(), None), False
    grid = state.work.grid
    goal_xy = grid.cell_centre(*goal) if goal is not None else None
    near_blocked = blocked = window_blocked(goal_xy, target, grid, cfg.search.blocked_m)
    far = state.work.far
    far_goal = None
    if far is not None:
        # past the planning window the laser memory still holds what was seen: the way on may
        # lie beyond the window's side (a gate), and a fence across the far window blocks the
        # way before it fills the planning window (time to turn along it)
        far_goal, short = far.deficiency(fusion, math.atan2(target[1], target[0]))
        blocked = short > cfg.search.blocked_m
    pose = fusion.pose
    rows, cols = np.nonzero(classes == Terrain.OBSTACLE)
    obstacles = pose.to_odometry(grid.cells_to_metres(np.stack([rows, cols], axis=1)))
    look = pose.to_odometry(np.array([[waypoint.lookahead_x_m, waypoint.lookahead_y_m]]))[0]
    goal_odom = None
    if goal_xy is not None:
        goal_odom = tuple(float(v) for v in pose.to_odometry(np.array([goal_xy]))[0])
    new, out = search_step(
        state.search, cfg.search, now_s=now, blocked=blocked,
        vehicle_odom=(pose.x_m, pose.y_m, pose.yaw_rad),
        lookahead_odom=(float(look[0]), float(look[1])), goal_odom=goal_odom,  # type: ignore[arg-type]
        obstacle_odom=obstacles, fusion=fusion,
    )
    aim = out.target_xy
    if aim is None and near_blocked and not blocked and far_goal is not None:
        aim = far_goal  # the window is blocked, the far window is not: towards its way on
    return _Search(new, aim), out.stop


def _guard(
    command: Command, inputs: FrameInputs, state: FrameState, cfg: FrameConfig,
    fusion: FusionState, vcu: VcuState | None, around: np.ndarray, path: np.ndarray,
    limits: dict[str, float],
) -> tuple[Command, SafetyReport, SafetyState]:
    """The safety layer (:mod:`augv.core.safety`) on the frame's command: the speed limits
    within what was seen join ``limits``; a DRIVE command is slowed, or replaced by STOP
    ``UNSAFE_COMMAND``, when the body's stopping sweep would come within the margin of a
    hazard."""
    work = state.work
    safety = state.safety or new_safety_state(_safety_grid(cfg, work.costmap_grid))
    if not cfg.safety.enabled:  # switched off: the command as guidance made it
        return command, SafetyReport(False, ""), safety
    grid = safety.work.grid
    if cfg.safety.sweep and grid.x_min_m < work.costmap_grid.x_min_m:
        around = sample_grid(fusion, grid)  # the cost map's grid stops short of the body's rear
        xs, ys = grid.cell_centres()
        around[Body.of(cfg.vehicle).covers(xs, ys)] = Terrain.CROSS_COUNTRY
    motion = None
    if vcu is not None:
        motion = Motion.of(vcu.speed_mps, vcu.yaw_rate_dps, vcu.steering_deg, cfg.safety)
    g = GuardInputs(command.mode, command.heading_deg, command.speed_mps, around, path,
                    work.grid, motion, inputs.scans, inputs.now_s, fusion.pose,
                    fusion.poses.pose_at)
    speed, report, new = guard(g, safety, limits, cfg.safety, cfg.vehicle, cfg.scanners)
    if command.mode != DRIVE:
        return command, report, new
    if speed is None:
        return stop_command(StopReason.UNSAFE_COMMAND, command.heading_deg), report, new
    return Command(DRIVE, command.heading_deg, round(speed, 2)), report, new


# --- start-up ----------------------------------------------------------------------------------

def warm_up(cfg: FrameConfig, route: LocalRoute | None = None) -> None:
    """Compile, or load from Numba's cache, every kernel a frame can need, by running frames on
    synthetic inputs with a throw-away state (a wall and a box ahead, a trench, a road, a fix, a
    vehicle moving in AUTO) and the rarer paths once directly (the planner's reference kernels,
    the full distance transform). A kernel first compiled inside a frame would cost a second
    (tests/test_warmup.py holds that no frame compiles anything after this)."""
    import dataclasses

    from augv.core.costmap import distance_m, near_distance_m, rasterise_polyline, trench_width
    from augv.core.protocols.scan import BeamReason
    from augv.core.roadfix import fit_line, foot_on_line
    from augv.core.safety import warm_up as safety_warm_up

    state = new_state(cfg, route)
    origin = route.frame if route is not None else LocalFrame(1.3, 103.8)
    for k in range(8):
        t = 1.0 + 0.1 * k
        scans: dict[str, Scan] = {}
        for name in cfg.scanners:
            angles = np.linspace(-math.pi / 2, math.pi / 2, 361)
            ranges = np.where(np.abs(angles) < 0.2, 6.0, 12.0)  # a box ahead, a wall beyond
            ranges[:40] = 30.0  # far returns: through the ground for a pitched scanner
            reasons = np.zeros(361, np.uint8)
            reasons[-20:] = BeamReason.NO_RETURN
            scans[name] = Scan("warm-up", t - 0.01, angles, ranges, reasons)
        lat, lon, _ = origin.to_geodetic(2.0 * k * 0.1, 0.0)
        fix = GpsFix(host_time=t - 0.02, time_us=k * 100_000, date=None, valid=True, mode=3,
                     lat=float(lat), lon=float(lon), hdop=1.0, speed_mps=3.0, course_deg=90.0)
        vcu = VcuState(3.0, 1.0, 0.0, "AUTO", False, "TRACKING", k)
        road = RoadCentroids(np.array([[4.0, 0.0], [10.0, 0.5], [18.0, 1.0]]), t - 0.05, k)
        inputs = FrameInputs(t, scans, fix, vcu, t - 0.01, road)
        _, state, _ = step(inputs, state, cfg, timer=lambda: 0.0)
    grid = state.work.grid
    mask = np.zeros(grid.shape, dtype=np.bool_)
    mask[10:14, 20:40] = True
    trench_width(mask, grid.resolution_m)
    distance_m(mask, grid.resolution_m)
    near_distance_m(mask, grid.resolution_m, 1.0)
    rasterise_polyline(np.array([[3.0, 0.0], [10.0, 2.0]]), grid, 0.5)
    line = np.array([[3.0, 0.0], [10.0, 2.0]])
    fit_line(line, 0.0, cfg.road_fix.fit_length_m)
    foot_on_line(line, 5.0, 1.0)
    reference = dataclasses.replace(cfg.planner, implementation="reference")
    ref = Planner(grid.shape, diagonal=reference.diagonal, implementation="reference")
    cost = np.full(grid.shape, 3, dtype=np.int32)
    ref.solve(cost, (grid.rows - 1, grid.cols // 2), (0, grid.cols // 2))
    safety_warm_up(cfg.safety, cfg.vehicle, grid)
