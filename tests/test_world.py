"""The simulated world's sensor models and checks against independent oracles.

The lasers: :mod:`augv.world.raycast` against the closed-form slab caster of the fusion tests
(``tests/fusion_world.py``, scipy rotations, axis-aligned boxes and trenches), and a rotated
world against the same world axis-aligned. The GPS truth, the camera's datagram, the footprint's
clearance and collisions against hand-worked geometry.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.config import VehicleConfig
from augv.core.mounts import MountPose
from augv.core.roads import RoadCentroids, parse_road_centroids
from augv.world.plant import VehicleState
from augv.world.scenario import Scenario, load_scenario
from augv.world.world import LaserModel, World, min_width
from tests.fusion_world import FRONT, TERRAIN, Box, Sensor, sensor_scan
from tests.fusion_world import Trench as OracleTrench
from tests.fusion_world import World as OracleWorld

WHEELBASE = 3.5
VEHICLE = VehicleConfig()


def _mount(s: Sensor) -> MountPose:
    return MountPose(x_m=s.x, y_m=s.y, z_m=s.z, roll_deg=s.roll, pitch_deg=s.pitch, yaw_deg=s.yaw)


LASERS = {"front": LaserModel(_mount(FRONT), 50.0), "terrain": LaserModel(_mount(TERRAIN), 50.0)}


def scenario_file(tmp_path: Path, body: str, name: str = "t") -> Scenario:
    p = tmp_path / f"{name}.toml"
    p.write_text(f'name = "{name}"\n[route]\npoints_m = [[0.0, 0.0], [100.0, 0.0]]\n' + body)
    return load_scenario(p)


def boxes_toml(boxes: list[Box], trenches: list[OracleTrench]) -> str:
    out = []
    for b in boxes:
        out.append(f"[[obstacles]]\nrect_m = [{b.x0}, {b.y0}, {b.x1}, {b.y1}]\n"
                   f"height_m = {b.z1}\n")
    for t in trenches:
        out.append(f"[[trenches]]\nrect_m = [{t.x0}, {t.y0}, {t.x1}, {t.y1}]\n"
                   f"depth_m = {t.depth}\n")
    return "\n".join(out)


def world_at(sc: Scenario, x: float, y: float, yaw: float, t: float = 1.0) -> World:
    """A world with the front axle at (x, y) heading ``yaw``."""
    w = World(sc, LASERS, VEHICLE, WHEELBASE)
    rear = VehicleState(x - WHEELBASE * math.cos(yaw), y - WHEELBASE * math.sin(yaw), yaw)
    w.apply_vehicle(rear, t)
    return w


BOXES = [Box(12.0, 13.0, -2.0, 3.0, 1.2), Box(6.0, 7.0, 4.0, 6.0, 0.25),
         Box(-5.0, -4.0, -9.0, 9.0, 2.0)]
TRENCHES = [OracleTrench(7.0, 8.2, -6.0, 2.0, 0.8), OracleTrench(3.0, 4.0, 3.0, 7.0, 1.5)]


@pytest.mark.parametrize("sensor", ["front", "terrain"])
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (1.5, -0.7, 0.3), (2.0, 1.0, -2.5)])
def test_ranges_match_the_slab_oracle(tmp_path: Path, sensor: str,
                                      pose: tuple[float, float, float]) -> None:
    sc = scenario_file(tmp_path, boxes_toml(BOXES, TRENCHES) + "[start]\nx_m = -20.0\n")
    w = world_at(sc, *pose)
    spec = FRONT if sensor == "front" else TERRAIN
    want = sensor_scan(OracleWorld(BOXES, TRENCHES), spec, pose, 1.0).ranges
    got = w.ranges(sensor, spec.angles, 1.0)
    assert np.array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)], atol=1e-9)
    assert np.isfinite(got).sum() > 20  # the scene was seen, not missed


@settings(max_examples=40, deadline=None)
@given(
    angle=st.floats(-math.pi, math.pi),
    x=st.floats(-3.0, 3.0),
    y=st.floats(-3.0, 3.0),
    yaw=st.floats(-math.pi, math.pi),
)
def test_a_rotated_world_is_seen_as_the_same_world_axis_aligned(
    tmp_path_factory: pytest.TempPathFactory, angle: float, x: float, y: float, yaw: float
) -> None:
    """Turn the whole scene (polygons and vehicle) about the origin: every range stays."""
    c, s = math.cos(angle), math.sin(angle)

    def rot(px: float, py: float) -> tuple[float, float]:
        return (c * px - s * py, s * px + c * py)

    body = []
    for b in BOXES:
        pts = [rot(*p) for p in ((b.x0, b.y0), (b.x1, b.y0), (b.x1, b.y1), (b.x0, b.y1))]
        body.append(f"[[obstacles]]\npolygon_m = {[list(p) for p in pts]}\nheight_m = {b.z1}\n")
    for t in TRENCHES:
        pts = [rot(*p) for p in ((t.x0, t.y0), (t.x1, t.y0), (t.x1, t.y1), (t.x0, t.y1))]
        body.append(f"[[trenches]]\npolygon_m = {[list(p) for p in pts]}\ndepth_m = {t.depth}\n")
    tmp = tmp_path_factory.mktemp("rot")
    straight = scenario_file(tmp, boxes_toml(BOXES, TRENCHES) + "[start]\nx_m = -20.0\n", "a")
    turned = scenario_file(tmp, "\n".join(body) + "[start]\nx_m = -20.0\n", "b")
    a = world_at(straight, x, y, yaw)
    b = world_at(turned, *rot(x, y), yaw + angle)
    for name, spec in (("front", FRONT), ("terrain", TERRAIN)):
        ra, rb = a.ranges(name, spec.angles, 1.0), b.ranges(name, spec.angles, 1.0)
        # a beam grazing an edge may go either way under rounding: all but a few agree
        same = (np.isnan(ra) & np.isnan(rb)) | (np.abs(ra - rb) < 1e-6)
        assert same.sum() >= len(ra) - 3, (name, np.flatnonzero(~same))


def test_beyond_the_device_range_there_is_no_return(tmp_path: Path) -> None:
    sc = scenario_file(tmp_path, "[[obstacles]]\nrect_m = [20.0, -50.0, 21.0, 50.0]\n"
                       "height_m = 2.0\n[start]\nx_m = -20.0\n")
    lasers = {"front": LaserModel(_mount(FRONT), 15.0)}
    w = World(sc, lasers, VEHICLE, WHEELBASE)
    w.apply_vehicle(VehicleState(-WHEELBASE, 0.0, 0.0), 1.0)
    r = w.ranges("front", FRONT.angles, 1.0)
    assert np.isnan(r).all()  # the wall is 19.2 m from the scanner
    w.apply_vehicle(VehicleState(10.0 - WHEELBASE, 0.0, 0.0), 2.0)
    r = w.ranges("front", FRONT.angles, 2.0)
    assert r[180] == pytest.approx(20.0 - 10.8)  # straight ahead from the bumper


def test_pose_is_interpolated_between_states_and_carried_on_past_the_newest(tmp_path: Path) -> None:
    sc = scenario_file(tmp_path, "")
    w = World(sc, LASERS, VEHICLE, WHEELBASE)
    w.apply_vehicle(VehicleState(0.0, 0.0, 0.0, 2.0), 1.0)
    w.apply_vehicle(VehicleState(2.0, 0.0, 0.0, 2.0), 2.0)
    assert w.pose_at(1.5).x_m == pytest.approx(1.0 + WHEELBASE)
    # carried on along a circle of radius v / yaw rate: a quarter turn of radius 10 m
    w.apply_vehicle(VehicleState(2.0, 0.0, 0.0, 2.0, 0.0, 0.2), 3.0)
    p = w.pose_at(3.0 + math.pi / 2 / 0.2)
    rear_x = p.x_m - WHEELBASE * math.cos(p.yaw_rad)
    rear_y = p.y_m - WHEELBASE * math.sin(p.yaw_rad)
    assert (rear_x, rear_y) == pytest.approx((12.0, 10.0))
    assert p.yaw_rad == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError):
        w.apply_vehicle(VehicleState(), 2.5)


def test_gps_truth_is_the_front_axle_and_its_course(tmp_path: Path) -> None:
    sc = scenario_file(tmp_path, "")
    w = World(sc, LASERS, VEHICLE, WHEELBASE)
    yaw = math.radians(30.0)
    w.apply_vehicle(VehicleState(100.0, 50.0, yaw, 4.0), 1.0)
    lat, lon, speed, course = w.gps_track(1.0)
    e, n, _ = sc.frame.to_enu(lat, lon)
    assert (float(e), float(n)) == pytest.approx(
        (100.0 + WHEELBASE * math.cos(yaw), 50.0 + WHEELBASE * math.sin(yaw)), abs=1e-6
    )
    assert speed == pytest.approx(4.0) and course == pytest.approx(60.0)  # 30° from east
    # steering 10° left: the front axle moves 10° left of the body's axis, faster than the rear
    w.apply_vehicle(VehicleState(100.0, 50.0, yaw, 4.0, math.radians(10.0)), 2.0)
    _, _, speed, course = w.gps_track(2.0)
    assert course == pytest.approx(50.0)
    assert speed == pytest.approx(4.0 / math.cos(math.radians(10)))


def test_the_camera_sends_the_centre_line_in_view_as_a_valid_datagram(tmp_path: Path) -> None:
    sc = scenario_file(tmp_path, "[[roads]]\npoints_m = [[-50.0, 2.0], [200.0, 2.0]]\n"
                       "[camera]\nlatency_s = 0.05\n")
    w = World(sc, LASERS, VEHICLE, WHEELBASE)
    w.apply_vehicle(VehicleState(-WHEELBASE, 0.0, 0.0, 0.0), 1.0)
    data = w.road_datagram(1.05)
    assert data is not None
    got = parse_road_centroids(data, 1.05)
    assert isinstance(got, RoadCentroids)
    assert got.time_s == pytest.approx(1.0)
    pts = got.points_m
    assert pts[0, 0] == pytest.approx(3.0) and pts[-1, 0] == pytest.approx(20.0)
    np.testing.assert_allclose(pts[:, 1], 2.0)
    assert np.all(np.diff(pts[:, 0]) > 0)  # near to far
    # facing away from the road: the camera sees none of it, and says so
    w.apply_vehicle(VehicleState(0.0, 0.0, math.pi / 2 + 0.0, 0.0), 2.0)
    w.apply_vehicle(VehicleState(0.0, 0.0, -math.pi / 2, 0.0), 3.0)
    assert json.loads(w.road_datagram(3.05) or b"")["points_m"] == []


def test_no_roads_no_camera(tmp_path: Path) -> None:
    w = World(scenario_file(tmp_path, ""), LASERS, VEHICLE, WHEELBASE)
    assert w.road_datagram(1.0) is None


def test_clearance_and_collision_of_the_footprint(tmp_path: Path) -> None:
    sc = scenario_file(tmp_path, "[[obstacles]]\nname = \"box\"\nrect_m = [10.0, 3.0, 12.0, 5.0]\n"
                       "[[trenches]]\nname = \"wide\"\nrect_m = [-20.0, -10.0, -18.0, 10.0]\n"
                       "[[trenches]]\nname = \"narrow\"\nrect_m = [4.0, -20.0, 4.8, -2.0]\n")
    w = World(sc, LASERS, VEHICLE, WHEELBASE)
    # body from x = 5 .. 10 (front axle at 10), y = -1.5 .. 1.5: the box is 1.5 m to its left
    w.apply_vehicle(VehicleState(10.0 - WHEELBASE, 0.0, 0.0), 1.0)
    assert w.clearance_m() == pytest.approx(1.5)
    assert w.collision() == ()
    w.apply_vehicle(VehicleState(11.0 - WHEELBASE, 2.0, 0.0), 2.0)
    assert w.collision() == ("box",) and w.clearance_m() == 0.0
    # the narrow trench (0.8 m) is crossable: never a contact; the wide one (2 m) is
    w.apply_vehicle(VehicleState(7.0 - WHEELBASE, -3.0, 0.0), 3.0)
    assert w.collision() == ()
    assert [name for name, _ in w.blocking] == ["box", "wide"]


def test_min_width_of_polygons() -> None:
    assert min_width(np.array([(0, 0), (5, 0), (5, 0.8), (0, 0.8)])) == pytest.approx(0.8)
    a = math.radians(33.0)
    rect = np.array([(0, 0), (5, 0), (5, 2.4), (0, 2.4)]) @ np.array(
        [[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    assert min_width(rect) == pytest.approx(2.4)
    tri = np.array([(0, 0), (4, 0), (0, 3)])
    assert min_width(tri) == pytest.approx(2.4)  # the height onto the 5 m side


def test_on_road(tmp_path: Path) -> None:
    sc = scenario_file(tmp_path,
                       "[[roads]]\npoints_m = [[0.0, 0.0], [100.0, 0.0]]\nwidth_m = 7.0\n")
    w = World(sc, LASERS, VEHICLE, WHEELBASE)
    w.apply_vehicle(VehicleState(50.0, 3.4, 0.0), 1.0)
    assert w.on_road()
    w.apply_vehicle(VehicleState(50.0, 3.6, 0.0), 2.0)
    assert not w.on_road()
