"""Laser fusion against ray-cast scenes of known geometry (tests/fusion_world.py).

Every scan is generated in the test by casting the scanners' beams at boxes, walls and trenches
with the vehicle where its closed-form path puts it; the expected cells are the grid cells whose
centre lies inside each shape, and "within one cell" means inside that set grown by one cell.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.ndimage

from augv.core.config import GridConfig, NavConfig, load_section, read_toml
from augv.core.costmap import CostMapParams, Terrain, build_cost_map
from augv.core.fusion import (
    FusionConfig,
    OdometryStatus,
    ScanStatus,
    fusion_update,
    new_fusion_state,
    sample_grid,
)
from augv.core.grid import Grid
from augv.core.mounts import MountPose, ScannerConfig, default_scanners
from augv.core.planner import Planner
from augv.core.scene import ScenarioSpec
from tests.fusion_world import Box, Frame, Sensor, Trench, World, frames, sensor_scan, world_mask

CFG = FusionConfig()
SCANNERS = default_scanners()
GRID = Grid.from_config(GridConfig())
# the same cells as GRID and 50 rows more behind it, down to 7 m behind the front axle: what the
# memory holds after the vehicle has driven onto and past something
WIDE = Grid(rows=125, cols=75, resolution_m=0.2, x_min_m=-7.0, y_max_m=7.5)
ONE_CELL = np.ones((3, 3), dtype=bool)
FIG9 = Path(__file__).resolve().parents[1] / "config" / "scenes" / "fig9_trenches.toml"


def fig9() -> tuple[ScenarioSpec, CostMapParams]:
    """The fig9_trenches scene's costs, vehicle and C-space, read from this checkout."""
    spec = load_section(ScenarioSpec, read_toml(FIG9), str(FIG9))
    cfg = NavConfig(grid=spec.grid, costs=spec.costs, vehicle=spec.vehicle, cspace=spec.cspace)
    return spec, CostMapParams.from_config(cfg)


def run(world, speed: float, yaw_rate: float, n: int, cfg: FusionConfig = CFG, **kw):
    """Yield (frame, state, report) for ``n`` frames of the drive."""
    state = new_fusion_state(cfg, GRID)
    for frame in frames(world, speed, yaw_rate, n, **kw):
        state, report = fusion_update(
            state, frame.scans, speed_mps=speed, yaw_rate_rps=yaw_rate, now_s=frame.time_s,
            cfg=cfg, scanners=SCANNERS,
        )
        yield frame, state, report


def first(drive, condition):
    """The first (frame, state, report) of ``drive`` whose frame meets ``condition``."""
    for frame, state, report in drive:
        if condition(frame):
            return frame, state, report
    raise AssertionError("the drive ended before the condition held")


def near(truth: np.ndarray) -> np.ndarray:
    return scipy.ndimage.binary_dilation(truth, ONE_CELL)


def padded(grid: Grid, cells: int = 2) -> Grid:
    return Grid(grid.rows + 2 * cells, grid.cols + 2 * cells, grid.resolution_m,
                grid.x_min_m - cells * grid.resolution_m, grid.y_max_m + cells * grid.resolution_m)


def near_class(state, grid: Grid, cls: Terrain, cells: int = 1) -> np.ndarray:
    """Cells of ``grid`` within ``cells`` of a cell of class ``cls``, counting the marks just
    outside the grid too (sampled on a grid two cells larger on every side)."""
    marked = sample_grid(state, padded(grid)) == cls
    for _ in range(cells):
        marked = near(marked)
    return marked[2:-2, 2:-2]


def core(truth: np.ndarray) -> np.ndarray:
    """The cells at least one cell inside the shape (the grid's edge does not erode it)."""
    return scipy.ndimage.binary_erosion(truth, ONE_CELL, border_value=1)


def assert_within_one_cell(marked: np.ndarray, grid: Grid, pose, shapes: list, what: str) -> None:
    """Every marked cell within one cell of a cell whose centre is in a shape (counting the
    shapes' cells just outside the grid too)."""
    stray = marked & ~near(world_mask(padded(grid), pose, shapes))[2:-2, 2:-2]
    assert not stray.any(), f"{what}: {stray.sum()} cells farther than one cell, e.g. " \
        f"{np.argwhere(stray)[:4].tolist()}"


def assert_covers(marked: np.ndarray, required: np.ndarray, what: str) -> None:
    missing = required & ~marked
    assert not missing.any(), f"{what}: {missing.sum()} cells missing, e.g. " \
        f"{np.argwhere(missing)[:4].tolist()}"


def face_cells(grid: Grid, pose, box: Box) -> np.ndarray:
    """Cells of the face of ``box`` toward the vehicle (its near x side) that are well inside its
    lateral extent: where the front scanner must have seen it."""
    xv, yv = grid.cell_centres()
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    xw, yw = x + c * xv - s * yv, y + s * xv + c * yv
    res = grid.resolution_m
    return (np.abs(xw - (box.x0 + res / 2)) <= res / 2) & (yw > box.y0 + res) & \
        (yw < box.y1 - res)


# --- obstacles --------------------------------------------------------------------------------

BOX = Box(9.0, 10.0, 1.0, 2.0, z1=1.0)
WALL = Box(15.0, 15.3, -6.0, 6.0, z1=2.0)


@pytest.mark.parametrize("shape", [BOX, WALL], ids=["box", "wall"])
@pytest.mark.parametrize(
    ("speed", "yaw_rate"), [(0.0, 0.0), (2.0, 0.0), (2.0, 0.1)], ids=["still", "straight", "turn"]
)
def test_obstacle_lands_where_it_is(shape: Box, speed: float, yaw_rate: float) -> None:
    world = World(boxes=[shape])
    for frame, state, report in run(world, speed, yaw_rate, 25):
        assert report.scans["front"].status is ScanStatus.USED
        classes = sample_grid(state, GRID)
        obstacle = classes == Terrain.OBSTACLE
        assert_within_one_cell(obstacle, GRID, frame.pose, [shape], f"frame {frame.index}")
        face = face_cells(GRID, frame.pose, shape)
        assert face.any()
        assert_covers(near_class(state, GRID, Terrain.OBSTACLE), face, f"frame {frame.index} face")
        assert not (classes == Terrain.TRENCH).any(), "flat ground has no trench"


@pytest.mark.parametrize(
    ("sensor", "box"),
    [
        (Sensor(-1.0, 1.2, 1.0, 4.0, 3.0, 60.0, 180.0), Box(4.0, 5.0, 7.0, 8.0, z1=2.0)),
        (Sensor(-4.0, -1.0, 0.8, -3.0, 0.0, 180.0, 270.0), Box(-12.0, -11.0, -3.0, 1.0, 1.5)),
        (Sensor(0.5, 0.0, 2.5, 0.0, 35.0, -20.0, 180.0), Box(3.5, 4.5, -2.5, -1.5, z1=2.0)),
    ],
    ids=["left, rolled", "rear", "steep, turned right"],
)
def test_any_mount_places_what_it_sees(sensor: Sensor, box: Box) -> None:
    """The fusion's own beam geometry against scipy's, for mounts turned every way."""
    mount = MountPose(sensor.x, sensor.y, sensor.z, sensor.roll, sensor.pitch, sensor.yaw)
    scanners = {"side": ScannerConfig(mount=mount, range_min_m=0.5, range_max_m=30.0)}
    state = new_fusion_state(CFG, WIDE)
    pose = (2.0, -1.0, 0.3)
    scan = sensor_scan(World(boxes=[box]), sensor, pose, 99.97)
    state, report = fusion_update(state, {"side": scan}, speed_mps=0.0, yaw_rate_rps=0.0,
                                  now_s=100.0, cfg=CFG, scanners=scanners)
    assert report.scans["side"].counts.obstacle >= 10
    big = Grid(rows=200, cols=200, resolution_m=0.2, x_min_m=-20.0, y_max_m=20.0)
    obstacle = sample_grid(state, big) == Terrain.OBSTACLE
    assert obstacle.sum() >= 5
    # the vehicle of the fusion stands at its first pose, the world's at ``pose``
    assert_within_one_cell(obstacle, big, pose, [box], "marks")


def test_low_obstacle_only_the_pitched_scanner_sees_is_kept_while_driving_onto_it() -> None:
    # 0.4 m high: the front scanner's beams at 0.5 m pass over it, the terrain scanner sees it
    rock = Box(10.0, 11.0, -1.0, 1.0, z1=0.4)
    seen_from = None
    for frame, state, report in run(World(boxes=[rock]), 2.0, 0.0, 51):
        obstacle = sample_grid(state, WIDE) == Terrain.OBSTACLE
        truth = world_mask(WIDE, frame.pose, [rock])
        assert_within_one_cell(obstacle, WIDE, frame.pose, [rock], f"frame {frame.index}")
        if report.scans["terrain"].counts.obstacle and seen_from is None:
            seen_from = frame.pose[0]
        # the terrain line meets the top (0.4 m) 4.4 m ahead: swept once the far side is nearer
        if frame.pose[0] >= rock.x1 - 4.4 + 0.3:
            assert_covers(obstacle, core(truth), f"frame {frame.index}")
    assert seen_from is not None and frame.pose[0] - seen_from >= 4.0
    assert frame.pose[0] >= rock.x0 - 0.2, "the vehicle has driven up to it"


def test_moved_obstacle_is_cleared_by_the_beams_that_now_pass_through() -> None:
    before = Box(8.0, 9.0, -0.5, 0.5, z1=1.0)
    after = Box(8.0, 9.0, 2.0, 3.0, z1=1.0)
    wall = Box(16.0, 16.3, -7.0, 7.0, z1=2.0)
    for backdrop in ([], [wall]):
        worlds = [World(boxes=[before, *backdrop])] * 3 + [World(boxes=[after, *backdrop])]
        seen = [sample_grid(state, GRID) == Terrain.OBSTACLE for _, state, _ in
                run(worlds, 0.0, 0.0, 4)]
        pose = (0.0, 0.0, 0.0)
        old = world_mask(GRID, pose, [before])
        assert (seen[2] & near(old)).sum() >= 4, "the box was seen where it stood"
        # one scan after the move: the old cells are free, the box is where it went
        assert_within_one_cell(seen[3], GRID, pose, [after, *backdrop], "after the move")
        assert_covers(near(seen[3]), face_cells(GRID, pose, after), "the moved box")


def _age(speed_mps: float) -> tuple[np.ndarray, dict[float, np.ndarray], float, float, Any]:
    """One frame of scans of a box and a trench, then frames without any scan at
    ``speed_mps`` until past the memory time: the first classes and each later frame's."""
    cfg = replace(CFG, memory_s=2.0)
    trench = Trench(5.0, 6.0, -3.0, 3.0, depth=1.0)  # under the terrain line (5.5 m) from the start
    world = World(boxes=[BOX], trenches=[trench])
    state = new_fusion_state(cfg, GRID)
    frame = next(frames(world, 0.0, 0.0, 1))
    state, _ = fusion_update(state, frame.scans, speed_mps=speed_mps, yaw_rate_rps=0.0,
                             now_s=frame.time_s, cfg=cfg, scanners=SCANNERS)
    last_scan = max(s.host_time for s in frame.scans.values())
    first_scan = min(s.host_time for s in frame.scans.values())
    seen = sample_grid(state, GRID)
    assert (seen == Terrain.OBSTACLE).any() and (seen == Terrain.TRENCH).any()
    t = frame.time_s
    classes = {}
    while t < last_scan + cfg.memory_s + 0.3:
        t = round(t + 0.1, 9)
        state, report = fusion_update(state, {}, speed_mps=speed_mps, yaw_rate_rps=0.0, now_s=t,
                                      cfg=cfg, scanners=SCANNERS)
        assert report.odometry is OdometryStatus.OK
        assert report.scans["front"].status is ScanStatus.MISSING
        classes[t] = sample_grid(state, GRID)
    assert state.totals["front"].missing == len(classes)
    return seen, classes, first_scan, last_scan, cfg


def test_observations_age_out_after_the_memory_time_of_motion() -> None:
    # creeping at 5 cm/s: 0.12 m in the 2.3 s, the marks stay within a cell of where they were
    seen, classes, first_scan, last_scan, cfg = _age(0.05)
    kept = forgotten = 0
    for t, c in classes.items():
        if t - first_scan <= cfg.memory_s - 1e-6:  # no mark is older than the memory time
            assert (c == Terrain.OBSTACLE).sum() >= (seen == Terrain.OBSTACLE).sum() // 2
            assert (c == Terrain.TRENCH).sum() >= (seen == Terrain.TRENCH).sum() // 2
            kept += 1
        if t - last_scan > cfg.memory_s + 1e-6:  # every mark is
            assert (c == Terrain.CROSS_COUNTRY).all(), f"{t - last_scan:.2f} s after"
            forgotten += 1
    assert kept >= 19 and forgotten >= 2


def test_a_vehicle_standing_still_forgets_nothing() -> None:
    """What is out of view beside or under a vehicle that stands can only be seen again once it
    moves: a vehicle stopped beside a ditch that forgot it after the memory time drove in."""
    seen, classes, _, _, _ = _age(0.0)
    for t, c in classes.items():
        np.testing.assert_array_equal(c, seen, err_msg=f"at {t:.2f} s")


# --- trenches ---------------------------------------------------------------------------------


def trench_frames(width: float, yaw_rate: float, n: int = 60):
    # across the whole view: at its ends the beams meet the side walls too shallow to tell from
    # the ground (see test_trench_ends_are_found_to_within_two_cells)
    trench = Trench(8.0, 8.0 + width, -20.0, 20.0, depth=1.0)
    return trench, run(World(trenches=[trench]), 2.0, yaw_rate, n)


def swept(pose, x_far: float) -> bool:
    """Whether the terrain line (5.5 m ahead) has passed ``x_far`` (straight or gently turning)."""
    return pose[0] + 5.49 * np.cos(pose[2]) >= x_far + 0.3


def swept_cells(grid: Grid, pose, x_far: float) -> np.ndarray:
    """Cells whose trench (far edge at world ``x_far``, on the cell's world y) the terrain line
    has passed by 0.3 m, measured along the heading: the rays that cross it all the way have
    been cast."""
    xv, yv = grid.cell_centres()
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    yw = y + s * xv + c * yv
    ahead = (x_far - x) * c + (yw - y) * s
    return ahead <= 5.49 - 0.3


@pytest.mark.parametrize("width", [0.8, 2.4])
@pytest.mark.parametrize("yaw_rate", [0.0, 0.1], ids=["straight", "turning"])
def test_trench_survives_driving_10_m_onto_it(width: float, yaw_rate: float) -> None:
    trench, drive = trench_frames(width, yaw_rate, n=66)
    first_seen = None
    checked = 0
    for frame, state, _ in drive:
        wide = sample_grid(state, WIDE)
        np.testing.assert_array_equal(sample_grid(state, GRID), wide[50:], "the same map")
        marked = wide == Terrain.TRENCH
        truth = world_mask(WIDE, frame.pose, [trench])
        assert_within_one_cell(marked, WIDE, frame.pose, [trench], f"frame {frame.index}")
        assert not (wide == Terrain.OBSTACLE).any()
        if first_seen is None and marked.any():
            first_seen = frame.time_s
        done = truth & swept_cells(WIDE, frame.pose, trench.x1)
        if done.any():
            assert_covers(near_class(state, WIDE, Terrain.TRENCH), done, f"frame {frame.index}")
        if swept(frame.pose, trench.x1):
            if yaw_rate == 0.0:
                # its width along every column, to within a cell
                rows_true, rows_marked = truth.sum(axis=0), marked.sum(axis=0)
                assert np.all(np.abs(rows_marked - rows_true) <= 1), f"frame {frame.index}"
                assert np.all(rows_true == round(width / 0.2))
            checked += 1
    assert first_seen is not None
    assert 2.0 * (frame.time_s - first_seen) >= 10.0, "driven 10 m since it was first seen"
    assert checked >= 66 - 28, "known at every frame since it was swept"
    x, y, _ = frame.pose
    assert np.hypot(x, y) > np.hypot(trench.x1, 0.0), "the front axle went over it"


def test_trench_ends_are_found_to_within_two_cells() -> None:
    """A trench that ends within the view: near its side walls the beams meet the wall less
    than trench_depth_m below the surface, which reads as ground, so its corners may be missed by
    up to two cells; nowhere is anything marked farther than one cell from it."""
    trench = Trench(8.0, 9.2, -3.0, 3.0, depth=1.0)
    for frame, state, _ in run(World(trenches=[trench]), 2.0, 0.0, 30):
        marked = sample_grid(state, GRID) == Terrain.TRENCH
        truth = world_mask(GRID, frame.pose, [trench])
        assert_within_one_cell(marked, GRID, frame.pose, [trench], f"frame {frame.index}")
        if swept(frame.pose, trench.x1):
            assert_covers(near_class(state, GRID, Terrain.TRENCH, 2), truth, f"frame {frame.index}")
            yv = GRID.cell_centres()[1]
            inner = np.abs(yv[0]) <= 2.0  # a metre clear of its ends: the width to a cell
            assert np.all(np.abs(marked[:, inner].sum(0) - truth[:, inner].sum(0)) <= 1)
    assert swept(frame.pose, trench.x1)


@pytest.mark.parametrize(
    ("width", "y0", "crossed"), [(0.8, -10.0, True), (2.4, -10.0, False)],
    ids=["0.8 m crossed", "2.4 m avoided"],
)
def test_trench_width_rule_through_the_cost_map(width: float, y0: float, crossed: bool) -> None:
    """As in the fig9_trenches scene: its costs (trench 15) and planner; the narrow trench spans
    the view, the wide one leaves a way round on the left."""
    scene, params = fig9()
    y1 = 10.0 if crossed else 1.0
    trench = Trench(8.0, 8.0 + width, y0, y1, depth=1.0)
    frame, state, _ = first(run(World(trenches=[trench]), 2.0, 0.0, 60),
                            lambda f: swept(f.pose, trench.x1))
    classes = sample_grid(state, GRID)
    cm = build_cost_map(params, GRID, terrain=classes, speed_mps=2.0)
    truth = world_mask(GRID, frame.pose, [trench])
    inside = core(truth)
    assert inside.sum() >= (20 if crossed else 100)
    planner = Planner(GRID.shape, diagonal=scene.diagonal)
    if crossed:
        assert np.all(cm.cost[inside] == scene.costs.trench)
        start, goal = GRID.cell_of(3.1, 0.0), GRID.cell_of(17.9, 0.0)
        planner.solve(cm.cost, goal, start)
        result = planner.result()
        assert result.reachable
        on_trench = truth[result.cells[:, 0], result.cells[:, 1]]
        assert 3 <= on_trench.sum() <= 6, "straight across, about 0.8 m of trench cells"
    else:
        assert np.all(cm.cost[inside] == scene.costs.obstacle)
        start, goal = GRID.cell_of(3.1, 5.0), GRID.cell_of(17.9, -5.0)
        planner.solve(cm.cost, goal, start)
        result = planner.result()
        assert result.reachable
        assert not near(truth)[result.cells[:, 0], result.cells[:, 1]].any(), "goes round it"


def test_drop_off_is_a_trench_not_free_ground() -> None:
    # the ground ends 9 m ahead: the terrain beams see nothing within their 20 m window there
    cliff = Trench(9.0, 60.0, -30.0, 30.0, depth=100.0)
    edge = Trench(9.0, 9.0 + CFG.dropoff_length_m, -5.0, 5.0, depth=100.0)
    frame, state, report = first(run(World(trenches=[cliff]), 2.0, 0.0, 30),
                                 lambda f: f.pose[0] + 5.49 >= 9.0 + 0.2)
    classes = sample_grid(state, GRID)
    assert report.scans["terrain"].counts.dropoff > 100
    truth = world_mask(GRID, frame.pose, [edge])
    marked = classes == Terrain.TRENCH
    assert_covers(marked, core(truth), "the edge")
    before = marked & ~near(world_mask(GRID, frame.pose, [cliff]))
    assert not before.any(), "nothing before the edge"
    cm = build_cost_map(fig9()[1], GRID, terrain=classes)
    assert cm.cspace[core(truth)].all(), "wider than the vehicle can span: an obstacle"


# --- determinism and a long drive -----------------------------------------------------------


def _long_drive(n: int) -> list[tuple[Frame, np.ndarray, bytes]]:
    world = World(
        boxes=[Box(12.0, 13.0, -2.0, -1.0, 1.0), Box(20.0, 21.5, 3.0, 4.0, 0.4),
               Box(30.0, 30.3, -8.0, 8.0, 2.0)],
        trenches=[Trench(16.0, 16.8, -6.0, 6.0, 1.0), Trench(24.0, 26.0, -3.0, 1.0, 1.0)],
    )
    out = []
    for frame, state, _ in run(world, 4.0, 0.15, n):
        arrays = state.obstacle_time.tobytes() + state.obstacle_height.tobytes() + \
            state.trench_time.tobytes()
        out.append((frame, sample_grid(state, WIDE), arrays))
    return out


def test_same_inputs_give_the_same_classes_bit_for_bit() -> None:
    a, b = _long_drive(40), _long_drive(40)
    for (_, ca, sa), (_, cb, sb) in zip(a, b, strict=True):
        assert ca.tobytes() == cb.tobytes()
        assert sa == sb


def test_long_turning_drive_leaves_no_ghosts_as_the_window_rolls() -> None:
    """A circle of 27 m radius, twice round: the window rolls over every ring row several times;
    every mark must always lie within one cell of a real shape."""
    world = World(
        boxes=[Box(12.0, 13.0, -2.0, -1.0, 1.0), Box(-5.0, -4.0, 20.0, 22.0, 1.0),
               Box(20.0, 21.0, 40.0, 41.0, 1.0)],
        trenches=[Trench(16.0, 16.8, 5.0, 10.0, 1.0)],
    )
    radius_turns = 4.0 / 0.15
    n = int(2 * 2 * np.pi * radius_turns / 0.4)
    seen_obstacle = 0
    for frame, state, report in run(world, 4.0, 0.15, n):
        if frame.index % 5:
            continue
        assert report.odometry in (OdometryStatus.OK, OdometryStatus.FIRST)
        # the clearing's block counts are the obstacle cells of each 16 x 16 block of the ring
        held = np.isfinite(state.obstacle_height).reshape(16, 16, 16, 16).sum(axis=(1, 3))
        np.testing.assert_array_equal(state.obstacle_blocks, held)
        classes = sample_grid(state, WIDE)
        obstacle = classes == Terrain.OBSTACLE
        seen_obstacle += int(obstacle.any())
        assert_within_one_cell(obstacle, WIDE, frame.pose, world.boxes,
                               f"frame {frame.index} obstacles")
        assert_within_one_cell(classes == Terrain.TRENCH, WIDE, frame.pose, world.trenches,
                               f"frame {frame.index} trenches")
    assert seen_obstacle >= 10


def _fast_drive(every_scan: bool, offset_s: float) -> bool:
    """8 m/s past a 0.8 m trench, frames at 10 Hz, the pitched scanner at 50 Hz. Whether the
    trench ever shows in the grid, given each frame the newest scan or all five since the last."""
    from tests.fusion_world import TERRAIN, arc_pose

    trench = Trench(12.0, 12.8, -20.0, 20.0, depth=1.0)
    world = World(trenches=[trench])
    state = new_fusion_state(CFG, GRID)
    seen = False
    t0 = 1000.0
    for k in range(20):
        t = k * 0.1
        hosts = [t - offset_s - 0.02 * j for j in range(4, -1, -1)]  # oldest first
        batch = [sensor_scan(world, TERRAIN, arc_pose(8.0, 0.0, h), t0 + h) for h in hosts]
        scans = {"terrain": batch if every_scan else batch[-1]}
        state, report = fusion_update(
            state, scans, speed_mps=8.0, yaw_rate_rps=0.0, now_s=t0 + t, cfg=CFG,
            scanners={"terrain": SCANNERS["terrain"]},
        )
        if k > 0:
            assert report.scans["terrain"].scans == (5 if every_scan else 1)
        seen |= bool((sample_grid(state, GRID) == Terrain.TRENCH).any())
    return seen


@pytest.mark.parametrize("offset_s", [0.0, 0.01])
def test_every_scan_since_the_last_frame_catches_a_narrow_trench_at_speed(offset_s: float) -> None:
    # at 8 m/s the pitched line moves 0.8 m a frame and sees the trench in one scan of five
    assert _fast_drive(every_scan=True, offset_s=offset_s)


def test_the_newest_scan_alone_can_miss_it() -> None:
    # the same drive with one scan a frame misses it for some phase of the scans: why the frame
    # passes the fusion every scan
    assert not all(_fast_drive(every_scan=False, offset_s=o) for o in (0.0, 0.01, 0.03, 0.05))
