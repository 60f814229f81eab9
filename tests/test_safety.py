"""The safety layer (augv.core.safety) held to an independent geometric oracle (shapely: the body
swept along the predicted arc, unioned, buffered by the margin, against the hazard cells as
squares), its prediction held to the simulated VCU's own plant, and the situations it exists
for: a turn while the body is still in a gate, the trailing body cutting the corner of a wall it
has just rounded, a zigzag past a boulder, and the escape rule."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from augv.app.config import load_config
from augv.core.costmap import Terrain
from augv.core.grid import Grid
from augv.core.safety import (
    CLEARANCE_CAP_M,
    SPEED_STEP_MPS,
    Body,
    Motion,
    SafetyWork,
    judge,
    predict,
    steer_for_heading,
)
from augv.world.plant import VehicleLimits, VehicleState, step

CFG = load_config().nav  # the shipped vehicle's navigation part
SAFETY = CFG.safety
BODY = Body.of(CFG.vehicle)
MARGIN = SAFETY.lateral_margin_m
# the shipped vehicle's safety grid: the cost map's, from behind the body to the view's far edge
GRID = Grid(120, 75, 0.2, -6.0, 7.5)
# the layer against the oracle: its hazard discs err by up to 0.04 m towards caution, its poses
# 0.1 m apart against the oracle's 0.02 m may miss up to 0.05 m between two of them
TOL = 0.06


def work_on(cells: list[tuple[int, int]], kind: int = Terrain.OBSTACLE) -> SafetyWork:
    classes = np.zeros(GRID.shape, np.uint8)
    for r, c in cells:
        classes[r, c] = kind
    work = SafetyWork(GRID)
    work.use_map(classes, CFG.vehicle.crossable_trench_width_m)
    return work


def cells_in(x0: float, x1: float, y0: float, y1: float) -> list[tuple[int, int]]:
    """The grid cells whose centres lie in the rectangle."""
    xs, ys = GRID.cell_centres()
    inside = (xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)
    return [(int(r), int(c)) for r, c in zip(*np.nonzero(inside), strict=True)]


def footprints(motion: Motion, heading: float, speed: float, step_m: float = 0.02) -> np.ndarray:
    """The body's rectangle at every pose of the layer's own prediction, sampled densely."""
    poses = predict(motion, heading, speed, dataclasses.replace(SAFETY, step_m=step_m), BODY)
    corners = np.array([(BODY.x_front_m, BODY.half_width_m), (BODY.x_rear_m, BODY.half_width_m),
                        (BODY.x_rear_m, -BODY.half_width_m), (BODY.x_front_m, -BODY.half_width_m)])
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    xs = poses[:, 0:1] + c * corners[:, 0] - s * corners[:, 1]
    ys = poses[:, 1:2] + s * corners[:, 0] + c * corners[:, 1]
    return shapely.polygons(np.stack([xs, ys], axis=-1))


def squares(cells: list[tuple[int, int]]) -> list[shapely.Polygon]:
    h = GRID.resolution_m / 2
    return [box(x - h, y - h, x + h, y + h) for x, y in (GRID.cell_centre(*rc) for rc in cells)]


def oracle(motion: Motion, heading: float, speed: float, cells: list[tuple[int, int]]
           ) -> tuple[float, bool]:
    """(the swept body's least distance to the cells, whether the sweep buffered by the margin
    meets one)."""
    swept = shapely.union_all(footprints(motion, heading, speed))
    hazards = shapely.union_all(squares(cells))
    return float(swept.distance(hazards)), bool(swept.buffer(MARGIN).intersects(hazards))


def body_now(cells: list[tuple[int, int]]) -> float:
    """The body's distance to the cells where it stands."""
    return float(footprints(Motion(0.0, 0.0), 0.0, 0.0)[0].distance(
        shapely.union_all(squares(cells))))


# --- the prediction is the VCU's motion ------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(v0=st.floats(0.0, 7.0), steer0=st.floats(-0.5, 0.5), heading=st.floats(-120.0, 120.0),
       speed=st.floats(0.0, 7.0))
def test_the_prediction_follows_the_simulated_vcu_s_plant(
    v0: float, steer0: float, heading: float, speed: float
) -> None:
    """The simulated VCU's kinematic bicycle in its 5 ms steps, steering for the command's
    heading at the command's speed for the reaction time, then a STOP as the VCU makes it
    (braking at the service deceleration, the wheels held): the predicted poses lie on its
    track within 3 cm."""
    cfg = dataclasses.replace(SAFETY, distance_margin_m=0.0)
    poses = predict(Motion(v0, steer0), heading, speed, cfg, BODY)
    lim = VehicleLimits()
    st_ = VehicleState(x_m=-lim.wheelbase_m, speed_mps=v0, steer_rad=steer0)
    target = steer_for_heading(heading, cfg)
    track = [(0.0, 0.0)]
    t = 0.0
    while t < cfg.reaction_time_s - 1e-9 or st_.speed_mps > 0.0:
        acting = t < cfg.reaction_time_s - 1e-9
        v, wheels = (speed, target) if acting else (0.0, st_.steer_rad)
        st_ = step(st_, lim, 0.005, v, wheels, cfg.deceleration_mps2)
        t += 0.005
        track.append((st_.x_m + lim.wheelbase_m * math.cos(st_.yaw_rad),
                      st_.y_m + lim.wheelbase_m * math.sin(st_.yaw_rad)))
    moved = math.hypot(track[-1][0], track[-1][1]) > 1e-6
    line = shapely.LineString(track) if moved else shapely.Point(track[0])
    off = shapely.distance(line, shapely.points(poses[:, :2]))
    assert float(off.max()) < 0.03
    assert math.hypot(poses[-1, 0] - track[-1][0], poses[-1, 1] - track[-1][1]) < 0.03


def test_the_shipped_model_is_the_simulated_vcu_s() -> None:
    from augv.world.vcu import VcuConfig

    vcu = VcuConfig()
    assert (SAFETY.deceleration_mps2, SAFETY.accel_mps2, SAFETY.wheelbase_m,
            SAFETY.steer_lookahead_m, SAFETY.max_steer_deg, SAFETY.max_steer_rate_dps) == (
        vcu.service_decel_mps2, vcu.max_accel_mps2, vcu.wheelbase_m, vcu.lookahead_m,
        vcu.max_steer_deg, vcu.max_steer_rate_dps)


def test_a_heading_command_steers_as_the_vcu_does() -> None:
    from augv.world.plant import steer_for_heading as vcu_steer

    for h in (-150.0, -65.0, -25.0, -8.0, 0.0, 3.0, 40.0, 95.0):
        want = vcu_steer(math.radians(h), 3.5, 6.0)
        lim = math.radians(30.0)
        assert steer_for_heading(h, SAFETY) == pytest.approx(min(lim, max(-lim, want)))


# --- the verdict against the oracle ----------------------------------------------------------

def _last_bisection_speed(v: float) -> float:
    """The slowest speed the layer's bisection tries before it gives up."""
    hi = v
    lo = 0.0
    while hi - lo > SPEED_STEP_MPS:
        hi = 0.5 * (lo + hi)
    return hi


cell_strategy = st.tuples(st.integers(0, GRID.rows - 1), st.integers(0, GRID.cols - 1))


@settings(max_examples=120, deadline=None)
@given(
    cells=st.lists(st.one_of(
        cell_strategy,  # anywhere on the grid
        st.tuples(st.integers(20, 70), st.integers(20, 55)),  # and mostly where the body goes
        st.tuples(st.integers(20, 70), st.integers(20, 55)),
    ), min_size=1, max_size=25, unique=True),
    v0=st.floats(0.0, 6.0),
    steer0=st.floats(-0.5, 0.5),
    heading=st.floats(-90.0, 90.0),
    speed=st.floats(0.0, 6.0),
)
def test_the_verdict_agrees_with_the_swept_body_oracle(
    cells: list[tuple[int, int]], v0: float, steer0: float, heading: float, speed: float
) -> None:
    xs, ys = GRID.cell_centres()
    cells = [rc for rc in cells if not BODY.covers(xs[rc], ys[rc])]  # the frame clears those
    assume(cells)
    now = body_now(cells)
    assume(abs(now - MARGIN) > TOL)  # which rule applies is then not in doubt
    motion = Motion(v0, steer0)
    work = work_on(cells)
    verdict = judge(motion, heading, speed, SAFETY, BODY, work)
    d_cmd, meets = oracle(motion, heading, speed, cells)
    sw = verdict.sweep
    if now < MARGIN:
        # the escape rule: a crawl allowed only when it comes no nearer than the body is now
        assert verdict.action in ("escape", "stopped")
        d_crawl, _ = oracle(motion, heading, min(speed, SAFETY.crawl_speed_mps), cells)
        if verdict.action == "escape":
            assert verdict.speed_mps == min(speed, SAFETY.crawl_speed_mps)
            assert d_crawl >= now - TOL
        else:
            assert d_crawl < now + TOL
        return
    if verdict.action == "clear":
        assert verdict.speed_mps == speed
        assert d_cmd >= MARGIN - TOL, (d_cmd, meets)
    else:
        assert verdict.action in ("slowed", "stopped")
        assert d_cmd < MARGIN + TOL and (meets or d_cmd >= MARGIN - TOL)
    if verdict.action == "slowed":
        assert 0.0 < verdict.speed_mps < speed
        d_slow, _ = oracle(motion, heading, verdict.speed_mps, cells)
        assert d_slow >= MARGIN - TOL
        faster = verdict.speed_mps + 2 * SPEED_STEP_MPS
        if faster < speed:
            assert oracle(motion, heading, faster, cells)[0] < MARGIN + TOL, "not the highest"
    if verdict.action == "stopped" and speed > SPEED_STEP_MPS:
        assert oracle(motion, heading, _last_bisection_speed(speed), cells)[0] < MARGIN + TOL
    # the nearest hazard and its distance, for the sweep of the command as it goes out
    if verdict.action in ("clear", "slowed"):
        d_sent = d_cmd if verdict.action == "clear" else d_slow
        if sw.clearance_m is None:
            assert d_sent >= CLEARANCE_CAP_M - TOL
        else:
            assert abs(sw.clearance_m - d_sent) <= TOL
            cell_d = squares([sw.hazard_cell])[0].distance(
                shapely.union_all(footprints(motion, heading, verdict.speed_mps)))
            assert abs(cell_d - d_sent) <= TOL  # and the hazard named is the one
    else:
        assert sw.clearance_m is not None and sw.clearance_m < MARGIN


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), boxes=st.lists(st.tuples(
    st.integers(0, GRID.rows - 1), st.integers(0, GRID.rows - 1),
    st.integers(0, GRID.cols - 1), st.integers(0, GRID.cols - 1)), min_size=1, max_size=3))
def test_the_trench_widths_of_a_box_are_the_whole_grid_s(
    seed: int, boxes: list[tuple[int, int, int, int]]
) -> None:
    """The layer works out which trench cells are too wide only for the boxes its sweeps
    reach (grown by the crossable width): inside every box known, the verdict is the one of
    the widths over the whole grid."""
    from augv.core.costmap import trench_width

    rng = np.random.default_rng(seed)
    classes = np.zeros(GRID.shape, np.uint8)
    for _ in range(int(rng.integers(1, 12))):  # trenches of random widths and directions
        r, c = int(rng.integers(0, GRID.rows)), int(rng.integers(0, GRID.cols))
        h, w = int(rng.integers(1, 40)), int(rng.integers(1, 40))
        classes[r : r + h, c : c + w] = Terrain.TRENCH
    crossable = CFG.vehicle.crossable_trench_width_m
    whole = trench_width(classes == Terrain.TRENCH, GRID.resolution_m) > crossable + 1e-9
    work = SafetyWork(GRID)
    work.use_map(classes, crossable)
    for r0, r1, c0, c1 in boxes:
        work.know_widths(min(r0, r1), max(r0, r1), min(c0, c1), max(c0, c1))
        k0, k1, k2, k3 = (int(v) for v in work.known)
        assert k0 <= min(r0, r1) and max(r0, r1) <= k1 and k2 <= min(c0, c1)
        assert max(c0, c1) <= k3
        trench = classes[k0 : k1 + 1, k2 : k3 + 1] == Terrain.TRENCH
        assert np.array_equal(work.wide[k0 : k1 + 1, k2 : k3 + 1] & trench,
                              whole[k0 : k1 + 1, k2 : k3 + 1] & trench)


def test_a_trench_too_wide_to_cross_is_a_hazard_and_a_narrow_one_is_not() -> None:
    """A 0.8 m trench across the way 3 m ahead is driven over; the same at 2.4 m stops the
    vehicle at 3 m/s (the cost map's rule, the shortest chord through a cell, worked out by the
    layer itself)."""
    motion = Motion(3.0, 0.0)
    narrow = work_on(cells_in(3.0, 3.7, -7.5, 7.5), Terrain.TRENCH)
    wide = work_on(cells_in(3.0, 5.3, -7.5, 7.5), Terrain.TRENCH)
    assert judge(motion, 0.0, 3.0, SAFETY, BODY, narrow).action == "clear"
    verdict = judge(motion, 0.0, 3.0, SAFETY, BODY, wide)
    assert verdict.action == "stopped" and verdict.sweep.hazard_kind == "trench"


# --- the situations it exists for -------------------------------------------------------------

def drive_plant(motion: Motion, heading: float, speed: float, seconds: float) -> list[np.ndarray]:
    """The simulated VCU's plant following the command for ``seconds``: the body's outline at
    each 5 ms step (vehicle frame at the start)."""
    lim = VehicleLimits()
    st_ = VehicleState(x_m=-lim.wheelbase_m, speed_mps=motion.speed_mps,
                       steer_rad=motion.steer_rad)
    target = steer_for_heading(heading, SAFETY)
    out = []
    for _ in range(round(seconds / 0.005)):
        st_ = step(st_, lim, 0.005, speed, target, SAFETY.deceleration_mps2)
        out.append(outline(st_))
    return out


def touches(outlines: list[shapely.Polygon], cells: list[tuple[int, int]]) -> bool:
    hazards = shapely.union_all(squares(cells))
    return any(o.intersects(hazards) for o in outlines)


def outline(st_: VehicleState) -> shapely.Polygon:
    """The body's rectangle of the plant's state (the frame the plant started in)."""
    lim = VehicleLimits()
    c, s = math.cos(st_.yaw_rad), math.sin(st_.yaw_rad)
    fx, fy = st_.x_m + lim.wheelbase_m * c, st_.y_m + lim.wheelbase_m * s
    return shapely.Polygon([(fx + c * u - s * w, fy + s * u + c * w) for u, w in (
        (BODY.x_front_m, BODY.half_width_m), (BODY.x_rear_m, BODY.half_width_m),
        (BODY.x_rear_m, -BODY.half_width_m), (BODY.x_front_m, -BODY.half_width_m))])


def drive_guarded(cells: list[tuple[int, int]], motion: Motion, heading: float, speed: float,
                  seconds: float = 4.0) -> tuple[list[shapely.Polygon], list[str]]:
    """The same command every 0.1 s frame, judged by the layer on the map seen from where the
    plant is (the cells of the frame's grid whose centres lie in a hazard square of the start
    frame: a map rasterised anew each frame, as the fusion's is), and driven by the plant as
    the VCU drives what the layer sends (a STOP brakes at the service deceleration and holds
    the wheels): the body's outlines at every 5 ms step, and the actions."""
    lim = VehicleLimits()
    hazards = shapely.union_all(squares(cells))
    near = hazards.buffer(1e-6)
    shapely.prepare(near)
    xs, ys = GRID.cell_centres()
    st_ = VehicleState(x_m=-lim.wheelbase_m, speed_mps=motion.speed_mps,
                       steer_rad=motion.steer_rad)
    target = steer_for_heading(heading, SAFETY)
    outlines, actions = [], []
    for _ in range(round(seconds / 0.1)):
        c, s = math.cos(st_.yaw_rad), math.sin(st_.yaw_rad)
        fx, fy = st_.x_m + lim.wheelbase_m * c, st_.y_m + lim.wheelbase_m * s
        seen = shapely.contains_xy(near, fx + c * xs - s * ys, fy + s * xs + c * ys)
        seen &= ~BODY.covers(xs, ys)  # the frame clears the body's own cells
        work = SafetyWork(GRID)
        work.use_map(np.where(seen, Terrain.OBSTACLE, Terrain.CROSS_COUNTRY).astype(np.uint8),
                     CFG.vehicle.crossable_trench_width_m)
        verdict = judge(Motion(st_.speed_mps, st_.steer_rad), heading, speed, SAFETY, BODY,
                        work)
        actions.append(verdict.action)
        if verdict.action == "stopped":
            v, wheels = 0.0, st_.steer_rad
        else:
            v, wheels = verdict.speed_mps, target
        for _ in range(20):
            st_ = step(st_, lim, 0.005, v, wheels, SAFETY.deceleration_mps2)
            outlines.append(outline(st_))
    return outlines, actions


def assert_held_back(cells: list[tuple[int, int]], motion: Motion, heading: float,
                     speed: float) -> None:
    """The command, followed as the VCU would for two seconds, puts the body on the hazard;
    given frame after frame through the layer, it is slowed or stopped, and the body keeps
    the margin all the way (to the oracle's tolerance: the map is rasterised in each frame's
    pose)."""
    assert touches(drive_plant(motion, heading, speed, 2.0), cells), "the premise"
    outlines, actions = drive_guarded(cells, motion, heading, speed)
    assert set(actions) & {"slowed", "stopped"}, actions
    hazards = shapely.union_all(squares(cells))
    assert min(o.distance(hazards) for o in outlines) >= MARGIN - TOL, actions


def gate(x_m: float, left_m: float, right_m: float) -> list[tuple[int, int]]:
    """Two fences 0.2 m thick across the way at ``x_m``, leaving the gap between y = right_m
    and y = left_m."""
    return cells_in(x_m - 0.1, x_m + 0.1, left_m + 0.1, 7.5) + cells_in(
        x_m - 0.1, x_m + 0.1, -7.5, right_m - 0.1)


def test_a_turn_while_the_body_is_still_in_the_gate_is_held_back() -> None:
    """A 4.4 m gate passed with 0.38 m on the right: the front axle is 1 m through it, the
    wheels steered for -8°, when the heading command turns to -25°: the body's right side would
    swing into the fence's end. Held at -8° it is clear."""
    cells = gate(-1.0, 1.5 + 1.02, -1.5 - 0.38)
    motion = Motion(2.0, steer_for_heading(-8.0, SAFETY))
    assert judge(motion, -8.0, 2.0, SAFETY, BODY, work_on(cells)).action == "clear"
    assert_held_back(cells, motion, -25.0, 2.0)


def test_the_trailing_body_may_not_cut_the_corner_it_has_just_rounded() -> None:
    """A wall on the left ends 1.2 m behind the front axle, 0.4 m from the body, and the
    wheels are already turned 15° left round its end: turning on harder would bring the body's
    left side back across it. Straightening out is clear (its stop holds the wheels at 9°)."""
    cells = cells_in(-12.0, -1.2, 1.5 + 0.4 + 0.1, 2.6)
    motion = Motion(2.0, math.radians(15.0))
    assert judge(motion, 0.0, 2.0, SAFETY, BODY, work_on(cells)).action == "clear"
    assert_held_back(cells, motion, 60.0, 2.0)


def test_a_zigzag_does_not_sweep_the_body_into_the_boulder_beside_it() -> None:
    """A boulder 0.3 m off the body's right side, just behind the front axle: the sharp right
    (-65°) of an acute zigzag would swing the side into it; the left (+65°) swings away."""
    cells = cells_in(-1.5, -0.5, -1.5 - 0.3 - 0.8, -1.5 - 0.3 - 0.1)
    motion = Motion(2.0, 0.0)
    assert_held_back(cells, motion, -65.0, 2.0)
    assert judge(motion, 65.0, 2.0, SAFETY, BODY, work_on(cells)).action == "clear"


def test_the_escape_rule_lets_the_body_leave_the_margin_and_not_go_deeper() -> None:
    """A wall appears right against the body's left side ahead of the rear axle (well within
    the 0.2 m margin: the map changed). Along the wall or away from it the vehicle may crawl;
    towards it, not. (Were the wall beside the rear overhang too, turning away would swing the
    overhang into it: only straight on would be allowed.)"""
    cells = cells_in(-3.2, 6.0, 1.55, 2.4)
    assert body_now(cells) == pytest.approx(0.0, abs=1e-9)
    work = work_on(cells)
    motion = Motion(0.0, 0.0)
    along = judge(motion, 0.0, 2.0, SAFETY, BODY, work)
    assert along.action == "escape" and along.speed_mps == SAFETY.crawl_speed_mps
    away = judge(motion, -30.0, 2.0, SAFETY, BODY, work)
    assert away.action == "escape" and away.speed_mps == SAFETY.crawl_speed_mps
    assert judge(motion, 30.0, 2.0, SAFETY, BODY, work).action == "stopped"
    # without the rule every command would stop: the sweep is in conflict where it starts
    assert along.sweep.now_m < MARGIN


# --- in the frame -------------------------------------------------------------------------------

def test_every_frame_records_what_the_layer_did_and_drives_within_what_was_seen() -> None:
    """On open ground the command is clear, its speed bounded by the ground the pitched scanner
    saw 5.5 m ahead: the speed limits carry both ranges' bounds and the record their ranges."""
    from augv.core.seen import stopping_speed
    from tests.frame_world import Loop
    from tests.fusion_world import World as RayWorld

    loop = Loop(RayWorld(), route=[(0.0, 0.0), (300.0, 0.0)])
    loop.run(80)
    record = loop.records[-1]
    command = loop.commands[-1]
    assert command.mode == "DRIVE" and record.safety is not None
    sf = record.safety
    assert sf.checked and sf.action == "clear" and sf.speed_to_mps == command.speed_mps
    limits = record.speed_limits
    assert limits["seen_trench"] == pytest.approx(stopping_speed(
        sf.seen_ground_m, SAFETY.deceleration_mps2, SAFETY.reaction_time_s,
        SAFETY.distance_margin_m), abs=1e-3)
    assert 5.0 < sf.seen_ground_m < 5.5 and sf.seen_clear_m > 15.0
    assert command.speed_mps == pytest.approx(limits["seen_trench"], abs=0.011)  # cruising at it
    assert all(c.speed_mps <= r.speed_limits.get("seen_trench", 99) + 0.005
               for c, r in zip(loop.commands, loop.records, strict=True))


def test_a_command_that_cannot_stop_short_of_the_wall_becomes_stop_unsafe_command() -> None:
    """A wall across the way 9 m ahead, the map built standing; then the VCU says 6 m/s (it
    went faster than asked): braking from there the body would reach the wall, at any speed
    asked for. The frame sends STOP UNSAFE_COMMAND and records why."""
    command, record = too_fast_before_a_wall()
    assert command.mode == "STOP" and command.stop_reason == "UNSAFE_COMMAND", record.safety
    sf = record.safety
    assert sf is not None and sf.stopped and sf.action == "stopped"
    assert sf.hazard == "obstacle" and sf.clearance_m < MARGIN
    assert sf.hazard_xy_m[0] == pytest.approx(9.0, abs=0.2)  # a cell of the wall's near face


def too_fast_before_a_wall(**switches: bool) -> tuple[object, object]:
    """(the command, the record) of the frame that finds the VCU at 6 m/s 9 m before a wall
    across the way (mapped standing), with the ``[safety]`` switches given."""
    from augv.core.protocols.can import VcuState
    from tests.frame_world import VEHICLE, Loop
    from tests.fusion_world import Box as RayBox
    from tests.fusion_world import World as RayWorld

    cfg = dataclasses.replace(VEHICLE, safety=dataclasses.replace(VEHICLE.safety, **switches))
    loop = Loop(RayWorld(boxes=[RayBox(9.0, 9.6, -30.0, 30.0, 1.5)]), cfg=cfg,
                route=[(0.0, 0.0), (100.0, 0.0)])
    loop.run(5)  # at rest: the wall is mapped
    fast = VcuState(6.0, 0.0, 0.0, "AUTO", False, "TRACKING", 7)
    command = loop.frame(vcu=fast, vcu_rx_s=loop.t - 0.01)
    return command, loop.records[-1]


def test_the_layer_and_each_of_its_checks_can_be_switched_off() -> None:
    """``enabled = false``: the command goes out as guidance made it, unjudged and without the
    seen limits (a campaign measures before and after on the same code); ``sweep = false``: the
    seen limits only; ``seen_limits = false``: the sweep only."""
    command, record = too_fast_before_a_wall(enabled=False)
    assert command.mode == "DRIVE" and command.speed_mps > 0.0
    assert not record.safety.checked and "seen_trench" not in record.speed_limits
    command, record = too_fast_before_a_wall(sweep=False)
    assert command.mode == "DRIVE" and not record.safety.checked
    assert command.speed_mps <= record.speed_limits["seen_trench"]
    command, record = too_fast_before_a_wall(seen_limits=False)
    assert command.stop_reason == "UNSAFE_COMMAND" and "seen_trench" not in record.speed_limits
