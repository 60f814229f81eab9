"""The road fix on hand-built geometry: the camera's centre line of a known road seen from a
known true pose, an estimate off by a known amount. The measured offset, the EKF update (against
a NumPy reference of the 1-D Kalman update), the gates (a junction, a crossing road, another
road beside, a leg marked off road) and the configuration."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.app.config import load_config
from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.core.estimator import BN, NX, E, N, PoseEstimator
from augv.core.geodesy import LocalFrame
from augv.core.protocols.nmea import GpsFix
from augv.core.roadfix import (
    RoadFixConfig,
    RoadFixKind,
    RoadFixStatus,
    RoadFixWhy,
    correct_from_road,
    fit_line,
    foot_on_line,
)
from augv.core.roads import RoadCentroids
from augv.core.route import LocalRoute
from augv.core.waypoints import WaypointTracker

FRAME = LocalFrame(1.3, 103.8)
CFG = RoadFixConfig()
EAST = [(0.0, 0.0), (100.0, 0.0), (200.0, 0.0)]


def local_route(points: list[tuple[float, float]],
                on_road: tuple[bool | None, ...] = ()) -> LocalRoute:
    return LocalRoute(
        frame=FRAME, east_m=np.array([p[0] for p in points]),
        north_m=np.array([p[1] for p in points]), names=(None,) * len(points),
        speed_limit_mps=np.full(len(points), math.nan), on_road=on_road,
    )


def seen(road: list[tuple[float, float]], x: float, y: float, heading_deg: float,
         near: float = 3.0, far: float = 20.0, half_fov_deg: float = 50.0,
         step: float = 0.5) -> np.ndarray:
    """The centre line of ``road`` (local frame) as a camera at the true pose (x, y, heading)
    sees it: every ``step`` metres along the road, in the vehicle frame, inside the view."""
    pts = []
    for (ae, an), (be, bn) in itertools.pairwise(road):
        n = max(1, math.ceil(math.hypot(be - ae, bn - an) / step))
        pts += [(ae + (be - ae) * i / n, an + (bn - an) * i / n) for i in range(n)]
    pts.append(road[-1])
    a = np.array(pts) - (x, y)
    c, s = math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))
    v = np.stack([c * a[:, 0] + s * a[:, 1], -s * a[:, 0] + c * a[:, 1]], axis=1)
    inside = (v[:, 0] >= near) & (v[:, 0] <= far) & (
        np.abs(v[:, 1]) <= v[:, 0] * math.tan(math.radians(half_fov_deg)))
    return v[inside]


def estimator_at(east: float, north: float, heading_deg: float,
                 sigma_deg: float = 0.3) -> PoseEstimator:
    """An estimator whose first fix put it at (east, north), heading given."""
    est = PoseEstimator(FRAME)
    lat, lon, _ = FRAME.to_geodetic(east, north)
    est.update_gps(GpsFix(host_time=1.0, time_us=1_000_000, date=None, valid=True, mode=3,
                          lat=float(lat), lon=float(lon), hdop=1.2))
    est.set_heading(math.radians(heading_deg), math.radians(sigma_deg))
    return est


def tracker_at(route: LocalRoute, east: float, north: float,
               heading_deg: float) -> WaypointTracker:
    t = WaypointTracker(route)
    t.update(east, north, math.radians(heading_deg))
    return t


def fix_once(est: PoseEstimator, tracker: WaypointTracker, points: np.ndarray,
             cfg: RoadFixConfig = CFG, seq: int = 1) -> tuple:
    image = RoadCentroids(points, 1.0, seq)
    return correct_from_road(1.0, est, tracker, image, (points,), None, cfg)


def kalman_1d(P: np.ndarray, x: np.ndarray, h: np.ndarray, nu: float,
              r: float) -> tuple[np.ndarray, np.ndarray]:
    """The textbook 1-D update in NumPy: K = P h' / (h P h' + r), Joseph form."""
    s = float(h @ P @ h) + r
    K = P @ h / s
    ikh = np.eye(len(x)) - np.outer(K, h)
    return x + K * nu, ikh @ P @ ikh.T + r * np.outer(K, K)


def test_the_offset_measured_and_the_update_on_a_straight_road() -> None:
    # truly 1.5 m right of an east road heading 10 deg left of it; the estimate 2 m north of
    # the road (3.5 m north of the truth) and 3 m ahead, its heading 0.4 deg off
    points = seen(EAST, 50.0, -1.5, 10.0)
    est = estimator_at(53.0, 2.0, 10.4)
    tracker = tracker_at(local_route(EAST), 53.0, 2.0, 10.4)
    P0, x0 = est.P.copy(), est.x.copy()
    report, key = fix_once(est, tracker, points)
    assert report.status is RoadFixStatus.USED and report.kind is RoadFixKind.LEG
    assert report.index == 0 and key == (1, 1.0)
    assert report.offset_m == pytest.approx(-1.5, abs=1e-9)  # the vehicle is right of it
    assert report.angle_deg == pytest.approx(0.4, abs=1e-6)
    assert report.innovation_m == pytest.approx(-3.5, abs=1e-9)
    h = np.zeros(NX)
    h[N] = 1.0  # the leg's left normal: north
    want_x, want_P = kalman_1d(P0, x0, h, -3.5, CFG.offset_sigma_m**2)
    np.testing.assert_allclose(est.x, want_x, atol=1e-9)
    np.testing.assert_allclose(est.P, want_P, atol=1e-9)
    assert report.mahalanobis2 == pytest.approx(3.5**2 / (P0[N, N] + 0.09), rel=1e-9)
    # nothing along the road: the east estimate keeps its value (no correlation to carry it)
    assert P0[E, N] == 0.0 and est.x[E] == x0[E]
    # the bias takes the correction: position + bias, what the receiver says, barely moves
    assert abs(est.x[N] - (-1.5)) < 0.01
    assert abs((est.x[N] + est.x[BN]) - (x0[N] + x0[BN])) < 0.02


@settings(max_examples=60, deadline=None)
@given(st.floats(-4.0, 4.0), st.floats(-30.0, 30.0), st.floats(-20.0, 20.0),
       st.floats(-3.0, 3.0), st.floats(0.0, 359.0))
def test_the_offset_is_the_true_cross_track_for_any_pose_and_leg(
    true_ct: float, rel_deg: float, est_ct: float, along: float, leg_deg: float
) -> None:
    """A road along a leg of any direction; the truth ``true_ct`` left of it, the vehicle
    turned ``rel_deg`` from it; the estimate ``est_ct`` left of it: the camera's offset is the
    truth's cross-track, the innovation its difference from the estimate's."""
    th = math.radians(leg_deg)
    u, n = (math.cos(th), math.sin(th)), (-math.sin(th), math.cos(th))
    road = [(-100 * u[0], -100 * u[1]), (100 * u[0], 100 * u[1]), (200 * u[0], 200 * u[1])]

    def at(s: float, c: float) -> tuple[float, float]:
        return s * u[0] + c * n[0], s * u[1] + c * n[1]

    points = seen(road, *at(0.0, true_ct), leg_deg + rel_deg)
    est = estimator_at(*at(along, est_ct), leg_deg + rel_deg)
    tracker = tracker_at(local_route(road), *at(along, est_ct), leg_deg + rel_deg)
    x0 = est.x.copy()
    report, _ = fix_once(est, tracker, points)
    assert report.offset_m == pytest.approx(true_ct, abs=1e-6)
    assert report.innovation_m == pytest.approx(true_ct - est_ct, abs=1e-6)
    if report.status is RoadFixStatus.USED:
        moved = est.x[[E, N]] - x0[[E, N]]
        assert abs(moved @ np.array(u)) < 1e-6  # nothing along the leg
        assert moved @ np.array(n) == pytest.approx(true_ct - est_ct, abs=0.05)
    else:
        assert report.why is RoadFixWhy.GATE  # an offset beyond 3 sigma of the uncertainty
        assert np.array_equal(est.x, x0)


def test_fit_line_is_the_principal_axis() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 12.0, 25)
    pts = np.stack([4.0 + t * math.cos(0.3), -1.0 + t * math.sin(0.3)], axis=1)
    pts += rng.normal(0.0, 0.05, pts.shape)
    fit = fit_line(pts, 0.0, 100.0)
    assert fit is not None and fit.points == 25
    centred = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(centred)
    axis = vt[0] * np.sign(vt[0] @ (pts[-1] - pts[0]))
    np.testing.assert_allclose(fit.direction, axis, atol=1e-9)
    np.testing.assert_allclose(fit.centre, pts.mean(axis=0), atol=1e-12)
    normal = np.array([-axis[1], axis[0]])
    assert fit.residual_m == pytest.approx(np.abs(centred @ normal).max(), abs=1e-9)
    assert fit.offset_m == pytest.approx(-(normal @ pts.mean(axis=0)), abs=1e-9)
    # a window by arc length: the first 5 m of the polyline
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    part = fit_line(pts, 0.0, 5.0)
    assert part is not None and part.points == int((arc <= 5.0).sum())
    at, d, length, foot = foot_on_line(pts, 8.0, 3.0)
    assert length == pytest.approx(arc[-1]) and 0.0 < at < length
    assert d == pytest.approx(math.dist((8.0, 3.0), foot))
    seg = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert foot_on_line(seg, 4.0, -2.0) == (4.0, 2.0, 10.0, (4.0, 0.0))


@pytest.mark.parametrize(("road", "why"), [
    # a T-junction the road turns left at, 9 m ahead: no straight centre line
    ([(0.0, 0.0), (59.0, 0.0), (59.0, 100.0)], RoadFixWhy.CURVED),
    # a crossing road alone in view (the one the route is on out of the camera's view)
    ([(62.0, -100.0), (62.0, 100.0)], RoadFixWhy.DIRECTION),
    # a road branching off at 30 degrees
    ([(50.0, 0.0), (50.0 + 100 * math.cos(0.52), 100 * math.sin(0.52))], RoadFixWhy.DIRECTION),
    # a road seen only at the view's edge, 3 m of it
    ([(62.0, 13.0), (65.0, 14.5)], RoadFixWhy.SHORT),
])
def test_a_junction_or_another_road_is_refused(
    road: list[tuple[float, float]], why: RoadFixWhy
) -> None:
    points = seen(road, 50.0, 0.0, 0.0)
    assert len(points) >= 2
    est = estimator_at(50.0, 4.0, 0.0)
    tracker = tracker_at(local_route(EAST), 50.0, 4.0, 0.0)
    x0, P0 = est.x.copy(), est.P.copy()
    report, _ = fix_once(est, tracker, points)
    assert (report.status, report.why) == (RoadFixStatus.REFUSED, why)
    assert np.array_equal(est.x, x0) and np.array_equal(est.P, P0)
    assert est.stats[f"road_refused_{why}"] == 1 and est.stats["road_used"] == 0


def test_a_road_beside_is_refused_once_the_road_was_used() -> None:
    """The estimate, 4 m off, is corrected by the route's road; then the camera sees another
    road 6 m to the left (a parallel lane, a road the route does not take): outside the gate
    of the now certain cross-track, refused and counted, the state untouched."""
    est = estimator_at(50.0, 4.0, 0.0)
    tracker = tracker_at(local_route(EAST), 50.0, 4.0, 0.0)
    report, key = fix_once(est, tracker, seen(EAST, 50.0, 0.0, 0.0))
    assert report.status is RoadFixStatus.USED and abs(est.x[N]) < 0.05
    beside = seen([(0.0, 6.0), (200.0, 6.0)], 50.0, 0.0, 0.0)
    x0 = est.x.copy()
    report, key = correct_from_road(1.0, est, tracker, RoadCentroids(beside, 1.0, 2), (beside,),
                                    key, CFG)
    assert (report.status, report.why) == (RoadFixStatus.REFUSED, RoadFixWhy.GATE)
    assert report.innovation_m == pytest.approx(-6.0, abs=0.05) and report.mahalanobis2 > 9.0
    assert np.array_equal(est.x, x0) and est.stats["road_refused_gate"] == 1
    # and beyond max_offset_m it is refused whatever the uncertainty
    fresh = estimator_at(50.0, 0.0, 0.0)
    far = seen([(0.0, 12.0), (200.0, 12.0)], 50.0, 0.0, 0.0)
    report, _ = fix_once(fresh, tracker, far, dataclasses.replace(CFG, max_offset_m=10.0))
    assert (report.status, report.why) == (RoadFixStatus.REFUSED, RoadFixWhy.OFFSET)


def test_the_same_image_is_measured_once() -> None:
    est = estimator_at(50.0, 4.0, 0.0)
    tracker = tracker_at(local_route(EAST), 50.0, 4.0, 0.0)
    points = seen(EAST, 50.0, 0.0, 0.0)
    image = RoadCentroids(points, 1.0, 7)
    first, key = correct_from_road(1.0, est, tracker, image, (points,), None, CFG)
    again, key2 = correct_from_road(1.0, est, tracker, image, (points,), key, CFG)
    assert first.status is RoadFixStatus.USED and key2 == key
    assert (again.status, again.why) == (RoadFixStatus.IDLE, RoadFixWhy.SAME_IMAGE)
    assert est.stats["road_used"] == 1


def test_what_the_route_file_says_of_a_leg() -> None:
    points = seen(EAST, 50.0, 0.0, 0.0)
    for marks, rule, want in [
        ((False, None, None), "auto", RoadFixWhy.OFF_ROAD),
        ((None, None, None), "marked", RoadFixWhy.OFF_ROAD),
        ((True, None, None), "marked", RoadFixWhy.NONE),
        ((None, None, None), "auto", RoadFixWhy.NONE),
    ]:
        est = estimator_at(50.0, 4.0, 0.0)
        tracker = tracker_at(local_route(EAST, marks), 50.0, 4.0, 0.0)
        report, _ = fix_once(est, tracker, points, dataclasses.replace(CFG, legs=rule))
        assert report.why is want, (marks, rule)
        assert (report.status is RoadFixStatus.USED) == (want is RoadFixWhy.NONE)


def test_nothing_to_measure() -> None:
    points = seen(EAST, 50.0, 0.0, 0.0)
    tracker = tracker_at(local_route(EAST), 50.0, 4.0, 0.0)
    est = estimator_at(50.0, 4.0, 0.0)
    off = dataclasses.replace(CFG, enabled=False)
    assert fix_once(est, tracker, points, off)[0].why is RoadFixWhy.OFF
    assert correct_from_road(1.0, est, None, RoadCentroids(points, 1.0, 1), (points,), None,
                             CFG)[0].why is RoadFixWhy.NO_ROUTE
    assert fix_once(PoseEstimator(FRAME), tracker, points)[0].why is RoadFixWhy.NO_POSE
    assert correct_from_road(1.0, est, tracker, RoadCentroids(points, 1.0, 1), (), None,
                             CFG)[0].why is RoadFixWhy.NO_ROAD
    assert est.stats["road_used"] == 0


def test_the_next_leg_on_the_road_seen_before_the_turn() -> None:
    """Cross-country towards a road that the route then follows east: the road ahead agrees
    with the next leg, not with the one being driven, and measures across the next leg."""
    route = [(0.0, 40.0), (50.0, 0.0), (150.0, 0.0)]
    road = [(30.0, 0.0), (200.0, 0.0)]
    heading = math.degrees(math.atan2(-40.0, 50.0))
    truth = (40.0, 8.0)  # 8 m north of the road, on the way to the turn
    points = seen(road, *truth, heading)
    est = estimator_at(truth[0], truth[1] + 3.0, heading)
    tracker = tracker_at(local_route(route), truth[0], truth[1] + 3.0, heading)
    assert tracker.index == 1
    report, _ = fix_once(est, tracker, points)
    assert (report.status, report.kind, report.index) == (RoadFixStatus.USED, RoadFixKind.LEG, 1)
    # the vehicle frame is turned 38.7 deg from the road: the offset is still the truth's
    assert report.offset_m == pytest.approx(8.0, abs=1e-6)
    assert report.innovation_m == pytest.approx(-3.0, abs=1e-6)


def test_the_road_after_a_turn_seen_beyond_it() -> None:
    """The road turns left 90 degrees 9 m ahead, and the route with it: the near part of the
    line bends (no straight line along the leg being driven), the far part runs along the next
    leg and measures across it, which is along the leg being driven: where the turn is."""
    road = [(-50.0, 0.0), (59.0, 0.0), (59.0, 100.0)]
    route = [(0.0, 0.0), (59.0, 0.0), (59.0, 100.0)]
    truth = (50.0, 0.0)
    guess = (47.0, 0.5)  # 3 m short of where the vehicle is, 0.5 m north
    points = seen(road, *truth, 0.0)
    est = estimator_at(*guess, 0.0)
    tracker = tracker_at(local_route(route), *guess, 0.0)
    x0 = est.x.copy()
    report, _ = fix_once(est, tracker, points)
    assert (report.status, report.kind, report.index) == (RoadFixStatus.USED, RoadFixKind.LEG, 1)
    # 9 m left of the road ahead (its direction north): the truth's cross-track from leg 1
    assert report.offset_m == pytest.approx(9.0, abs=1e-6)
    assert report.innovation_m == pytest.approx(9.0 - (59.0 - 47.0), abs=1e-6)
    assert est.x[E] - x0[E] == pytest.approx(3.0, abs=0.05)  # east: along the leg driven
    assert abs(est.x[N] - x0[N]) < 1e-9


def test_a_waypoint_on_a_curved_road_rounded_by_chords() -> None:
    """A road curving 90 deg left on a 40 m radius, the route's points on it joined by chords
    (each 15 deg off the road where it meets it: no leg runs along the road). The road seen
    beside the next waypoint measures the estimate's error across the road there."""
    arc = [(100.0 + 40.0 * math.sin(a), 40.0 - 40.0 * math.cos(a))
           for a in np.linspace(0.0, math.pi / 2, 61)]
    road = [(0.0, 0.0), *arc, (140.0, 200.0)]
    wps = [(0.0, 0.0), (100.0, 0.0), arc[20], arc[40], (140.0, 40.0), (140.0, 200.0)]
    a_true = math.pi / 12  # the truth on the road, between waypoints 1 and 2
    truth = (100.0 + 40.0 * math.sin(a_true) - 0.3, 40.0 - 40.0 * math.cos(a_true))
    heading = math.degrees(a_true) + 5.0
    # the road's normal at waypoint 2 (30 deg round the curve), by hand; the estimate is off by
    # 2.5 m along it and, as the filter takes it, 1.5 m along the road as well
    normal = np.array([-math.sin(math.pi / 6), math.cos(math.pi / 6)])
    along = np.array([normal[1], -normal[0]])
    guess = tuple(np.array(truth) + 2.5 * normal)
    est = estimator_at(*guess, heading)
    tracker = tracker_at(local_route(wps), *guess, heading)
    assert tracker.index == 2
    x0, P0 = est.x.copy(), est.P.copy()
    report, _ = fix_once(est, tracker, seen(road, *truth, heading))
    assert (report.status, report.kind, report.index) == (
        RoadFixStatus.USED, RoadFixKind.WAYPOINT, 2)
    assert report.angle_deg == pytest.approx(0.0, abs=0.5)  # the legs' bisector is the road's
    assert report.innovation_m == pytest.approx(-2.5, abs=0.02)
    h = np.zeros(NX)
    h[[E, N]] = normal
    want_x, want_P = kalman_1d(P0, x0, h, -2.5, CFG.offset_sigma_m**2)
    np.testing.assert_allclose(est.x[[E, N]], want_x[[E, N]], atol=0.03)
    np.testing.assert_allclose(est.P[[E, N]][:, [E, N]], want_P[[E, N]][:, [E, N]],
                               rtol=0.02, atol=1e-3)
    moved = est.x[[E, N]] - x0[[E, N]]
    assert abs(moved @ along) < 0.03  # nothing along the road
    # a waypoint the road does not pass (5 m off it, beside the curve) is refused by the gate
    # once the estimate is certain across the road (here by the leg rule: the leg to the
    # moved waypoint happens to lie along the road seen near)
    off = local_route([*wps[:2], tuple(np.array(arc[20]) + 5.0 * normal), *wps[3:]])
    certain = estimator_at(*truth, heading)
    ok_tracker = tracker_at(local_route(wps), *truth, heading)
    for seq in range(5):  # certain across the road at waypoint 2
        fix_once(certain, ok_tracker, seen(road, *truth, heading), seq=seq)
    report, _ = fix_once(certain, tracker_at(off, *truth, heading), seen(road, *truth, heading),
                         seq=9)
    assert (report.status, report.why) == (RoadFixStatus.REFUSED, RoadFixWhy.GATE)


def test_a_leg_that_is_a_chord_of_a_curve_measures_with_the_sagitta() -> None:
    """A road curving 90 deg left on a 40 m radius, the route rounding it by two chords of 45
    deg (the loop's corners): the leg rule on a chord sees the road up to its sagitta beside
    the leg, and says so in the measurement's standard deviation. A leg between points where
    the route runs straight on or turns a corner is taken as the road itself."""
    r = 40.0
    arc = [(100.0 + r * math.sin(a), r - r * math.cos(a)) for a in np.linspace(0, math.pi / 2, 31)]
    road = [(-50.0, 0.0), *arc, (140.0, 200.0)]
    route = local_route([(0.0, 0.0), (100.0, 0.0), arc[15], (140.0, 40.0), (140.0, 150.0)])
    a = math.radians(12.0)  # the truth on the road, on the first chord
    truth = np.array([100.0 + r * math.sin(a), r - r * math.cos(a)])
    est = estimator_at(truth[0] + 5.0, truth[1] - 1.0, 12.0)
    tracker = tracker_at(route, truth[0] + 5.0, truth[1] - 1.0, 12.0)
    P0, x0 = est.P.copy(), est.x.copy()
    report, _ = fix_once(est, tracker, seen(road, *truth, 12.0))
    assert (report.status, report.kind, report.index) == (RoadFixStatus.USED, RoadFixKind.LEG, 1)
    # the route turns 22.5 deg into the chord (where the curve begins: the road leaves the
    # chord at the whole turn) and 45 deg out of it into the next chord (at half of it); the
    # chord is 30.6 m long, its true sagitta 3.04 m
    length = 2.0 * r * math.sin(math.pi / 8)
    assert report.chord_m == pytest.approx(length * (math.pi / 8 + math.pi / 8) / 8.0, rel=1e-9)
    assert report.chord_m == pytest.approx(r * (1.0 - math.cos(math.pi / 8)), abs=0.05)
    # the fitted part (3 to 13 m ahead) bends away: extended back it misses the vehicle too
    assert 0.3 < report.bend_m < 1.0
    assert report.sigma_m == pytest.approx(
        math.hypot(CFG.offset_sigma_m, report.chord_m + report.bend_m), rel=1e-9)
    normal = np.array([-math.sin(math.pi / 8), math.cos(math.pi / 8)])
    h = np.zeros(NX)
    h[[E, N]] = normal
    want_x, want_P = kalman_1d(P0, x0, h, report.innovation_m, report.sigma_m**2)
    np.testing.assert_allclose(est.x, want_x, atol=1e-9)
    np.testing.assert_allclose(est.P, want_P, atol=1e-9)
    # the measurement's own error (3.1 m here) is inside its sigma, where the camera's 0.3 m
    # alone would put it ten sigma off
    error = report.innovation_m - normal @ (truth - x0[[E, N]])
    assert 2.0 < abs(error) <= report.sigma_m
    # straight on through a point, or a corner: no chord
    straight = tracker_at(local_route(EAST), 50.0, 4.0, 0.0)
    report, _ = fix_once(estimator_at(50.0, 4.0, 0.0), straight, seen(EAST, 50.0, 0.0, 0.0))
    assert (report.chord_m, report.sigma_m) == (0.0, CFG.offset_sigma_m)
    corner = dataclasses.replace(CFG, corner_turn_deg=20.0)  # 22.5 and 45 deg: corners now
    est = estimator_at(truth[0] + 5.0, truth[1] - 1.0, 12.0)
    report, _ = fix_once(est, tracker_at(route, truth[0] + 5.0, truth[1] - 1.0, 12.0),
                         seen(road, *truth, 12.0), corner)
    assert report.chord_m == 0.0
    # the leg before the curve is none: the road runs along it up to the curve
    before = tracker_at(route, 60.0, 1.0, 0.0)
    report, _ = fix_once(estimator_at(60.0, 1.0, 0.0), before, seen(road, 60.0, 0.0, 0.0))
    assert (report.index, report.chord_m, report.sigma_m) == (0, 0.0, CFG.offset_sigma_m)


def test_the_estimate_is_predicted_to_the_frame_time_first() -> None:
    """The line is in the vehicle frame at the frame's time: the estimator goes there first,
    and a time before the estimator's refuses the measurement (counted)."""
    est = estimator_at(50.0, 4.0, 0.0)
    tracker = tracker_at(local_route(EAST), 50.0, 4.0, 0.0)
    points = seen(EAST, 50.0, 0.0, 0.0)
    report, _ = correct_from_road(1.5, est, tracker, RoadCentroids(points, 1.5, 1), (points,),
                                  None, CFG)
    assert report.status is RoadFixStatus.USED and est.t == 1.5
    used, _, _ = est.update_position_component(1.2, (0.0, 1.0), 0.0, 0.3, 9.0)
    assert not used and est.t == 1.5 and est.stats["time_backwards"] == 1


def test_config_is_strict() -> None:
    cfg = load_section(RoadFixConfig, {"offset_sigma_m": 0.5, "legs": "marked"}, "f.toml")
    assert cfg.offset_sigma_m == 0.5 and cfg.legs == "marked"
    with pytest.raises(ConfigError, match=r"legs.*'sometimes'.*auto"):
        load_section(RoadFixConfig, {"legs": "sometimes"}, "f.toml [road_fix]")
    with pytest.raises(ConfigError, match="offset_sigma"):
        load_section(RoadFixConfig, {"offset_sigma": 0.5}, "f.toml [road_fix]")
    with pytest.raises(ConfigError, match="gate_chi2"):
        load_section(RoadFixConfig, {"gate_chi2": 0.0}, "f.toml [road_fix]")
    with pytest.raises(ConfigError, match=r"min_length_m' = 12.0.*<= fit_length_m \(10.0\)"):
        load_section(RoadFixConfig, {"min_length_m": 12.0}, "f.toml [road_fix]")
    with pytest.raises(ConfigError, match=r"corner_turn_deg' = 3.0.*>= max_angle_deg \(5.0\)"):
        load_section(RoadFixConfig, {"corner_turn_deg": 3.0}, "f.toml [road_fix]")


def test_the_section_in_the_configuration_file(tmp_path: Path) -> None:
    assert load_config().nav.road_fix == RoadFixConfig()  # the shipped file keeps the defaults
    f = tmp_path / "augv.toml"
    f.write_text('base = "%s"\n[road_fix]\nlegs = "marked"\ncorner_turn_deg = 45.0\n'
                 % (Path(__file__).parents[1] / "config" / "augv.toml"))
    cfg = load_config(f)
    assert (cfg.nav.road_fix.legs, cfg.nav.road_fix.corner_turn_deg) == ("marked", 45.0)
    f.write_text("[road_fix]\nenable = false\n")
    with pytest.raises(ConfigError, match=r"road_fix.*'enable'.*enabled"):
        load_config(f)
