"""The receiver corrected across the road: where the route runs along a road, the road's centre
line that the camera sees gives the vehicle's offset across the route leg, which no standalone
receiver gives to better than its wander of metres.

**The measurement.** The road-detection camera sees the centre line in the vehicle frame
(:mod:`augv.core.roads`, carried to the frame's time ``now_s``, to which the estimator is
predicted first). A straight line is fitted to its near
part (the first ``fit_length_m`` of it, by total least squares: the principal axis of the
points), and the vehicle's signed distance from that line, positive when the vehicle is to the
line's left, is ``z``. It does not depend on the heading (a distance from the origin of the
frame the points are in) and not on the GPS. If the route leg being driven lies on the road's
centre line, ``z`` *is* the vehicle's cross-track offset from the leg: with ``n`` the leg's
left normal and ``a`` its start, ``n . p = z + n . a`` for the true position ``p``. The
estimator takes that as one axis of a position fix (:meth:`PoseEstimator.
update_position_component`, H = n on east and north, noise ``offset_sigma_m``): nothing is
measured along the leg, where a straight road looks the same everywhere. The estimate moves
along the leg only as far as its covariance correlates the two axes; the GPS bias takes up
the correction (the receiver's fixes are position + bias, known to decimetres), so the fixes
that follow agree with it.

**Which leg is on a road** (no map of roads is needed, none being on board): a route file may
say so per leg (``on_road`` in :mod:`augv.core.route`); a leg marked ``no`` is never on a road,
and with ``legs = "marked"`` neither is an unmarked one. Otherwise (``legs = "auto"``) a leg is
taken to run on the road the camera sees when all of these hold, each refusal counted by its
reason in the estimator's ``stats`` (``road_refused_<reason>``) and said in the frame record:

1. ``short``: at least ``min_length_m`` of line is seen;
2. ``curved``: no fitted point is farther than ``max_residual_m`` from the fitted line (a bend,
   a junction, or two roads in one view are not a straight centre line);
3. ``direction``: the line's direction in the local frame (the estimate's heading plus the
   line's angle in the vehicle frame) agrees with the active leg's, or else the next leg's
   (the road after a turn, seen before the turn), within ``max_angle_deg``. A crossing or a
   branching road, a road the route leaves or one it turns onto later are refused here: their
   direction is not the leg's;
4. ``offset``: the innovation (``z`` minus the estimate's own cross-track from the leg) is at
   most ``max_offset_m``, and ``gate``: within ``gate_chi2`` (chi-square, one degree of
   freedom) of the innovation's covariance. While the estimate is as uncertain as the
   receiver (about 8.5 m per axis) this admits the road the route is on wherever the receiver
   has put the vehicle; once the road has been used, the cross-track is known to decimetres
   and another road beside it (a parallel lane, a road the route only runs near) is refused.

**The road after a turn** (the *leg* rule again): where the near part is refused as short,
curved or in another direction, the far part of the line (its last ``fit_length_m``) is tried
against the next leg: beyond a corner the road the route turns onto is seen before the turn,
and the offset across the next leg is the position *along* the leg being driven, the one axis
no straight road gives.

**A route point on a curve** (the *waypoint* rule): still refused, the line is tried where it
passes the active waypoint (the waypoint put in the vehicle frame by the estimate): the
part of the line within ``fit_length_m / 2`` of the waypoint's foot on it must agree with the
road's direction there (the bisector of the waypoint's two legs, within ``max_angle_deg``:
the route points of a curve rounded by chords lie on the curve), and the waypoint's distance
from the line itself (not from a fitted line, which a curve would cut inside) is the
estimate's error across the road there.

**What the geometry adds to the camera's noise** (the leg rule; ``sigma_m``, ``chord_m`` and
``bend_m`` in the report). A leg the route turns into and out of gently and the same way
(``max_angle_deg`` to ``corner_turn_deg``: a curve rounded by chords) is a *chord*: the road
runs beside it by up to its sagitta, about L (a + b) / 8 for a chord of length L that the road
leaves at angles a and b (half the turn where the next leg is a chord too, the whole turn where
the curve begins). And the line fitted to a part of the road that bends misses the vehicle by
about r (6 d^2 / c^2 - 1/2), the part's largest residual r, extent c, centre d ahead. Both go
into the measurement's standard deviation, ``hypot(offset_sigma_m, chord + bend)``: an error
across a leg turned a little from one whose cross-track is already known moves the estimate
*along* that one by the error over the sine of the angle, and the error is the same in image
after image. Legs along a straight road, and a corner's legs, keep ``offset_sigma_m``.

What these rules cannot tell apart: a route leg that runs *beside* a straight road, parallel to
it and within the gate (about 25 m before any road was used), from one that runs on it. Such
a leg must be marked ``on_road = no`` in the route file. A route point on a road is taken to
be on its centre line: a route surveyed off the centre moves the vehicle onto the centre.

**Off the road** nothing here acts: off-road waypoints get the receiver's accuracy, improved
only for as long as the dead reckoning holds a correction made on a road before (the bias
state keeps it while the receiver's wander stays correlated).

One camera image is used once (``same_image``): the frame rate and the camera's need not
agree, and a repeated measurement would count its error twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numba import njit

from augv.core.config import spec
from augv.core.errors import ConfigError
from augv.core.estimator import PSI, E, N, PoseEstimator, wrap_angle
from augv.core.roads import RoadCentroids
from augv.core.waypoints import WaypointTracker

LEG_RULES = ("auto", "marked")


@dataclass(frozen=True)
class RoadFixConfig:
    """``[road_fix]``: when the road the camera sees corrects the estimate across the route."""

    enabled: bool = field(default=True, metadata=spec(doc="use the road to correct the estimate"))
    legs: str = field(
        default="auto",
        metadata=spec(choices=LEG_RULES,
                      doc="auto: any leg the seen road agrees with; marked: on_road legs only"),
    )
    offset_sigma_m: float = field(
        default=0.3,
        metadata=spec(min=0.01, max=10.0, doc="the camera's centre line, across, one image"),
    )
    gate_chi2: float = field(
        default=9.0, metadata=spec(min=1.0, max=1000.0, doc="gate, chi-square, 1 dof (3 sigma)")
    )
    max_offset_m: float = field(
        default=30.0,
        metadata=spec(min=0.1, max=1000.0, doc="a larger innovation is refused however uncertain"),
    )
    max_angle_deg: float = field(
        default=5.0, metadata=spec(min=0.1, max=45.0, doc="seen line against the leg's direction")
    )
    fit_length_m: float = field(
        default=10.0, metadata=spec(min=1.0, max=100.0, doc="the near part of the line fitted")
    )
    min_length_m: float = field(
        default=5.0, metadata=spec(min=0.5, max=100.0, doc="less line seen: refused (short)")
    )
    max_residual_m: float = field(
        default=0.3,
        metadata=spec(min=0.01, max=10.0, doc="a fitted point farther off the line: curved"),
    )
    corner_turn_deg: float = field(
        default=60.0,
        metadata=spec(min=0.0, max=180.0,
                      doc="the route turning less at a point rounds a curve by chords"),
    )

    def check(self, where: str) -> None:
        if self.min_length_m > self.fit_length_m:
            raise ConfigError(
                f"{where}: key 'min_length_m' = {self.min_length_m!r} is invalid: allowed is a "
                f"number <= fit_length_m ({self.fit_length_m}): no fitted part is longer"
            )
        if self.corner_turn_deg < self.max_angle_deg:
            raise ConfigError(
                f"{where}: key 'corner_turn_deg' = {self.corner_turn_deg!r} is invalid: allowed "
                f"is a number >= max_angle_deg ({self.max_angle_deg}), below which a route runs "
                "straight on"
            )


class RoadFixStatus(StrEnum):
    USED = "used"
    REFUSED = "refused"  # a line was seen and not used: ``why`` says which rule
    IDLE = "idle"  # nothing to measure this frame: ``why`` says what was missing


class RoadFixWhy(StrEnum):
    NONE = ""  # used
    OFF = "off"  # [road_fix] enabled = false
    NO_ROUTE = "no_route"
    NO_POSE = "no_pose"  # no position or no heading yet
    NO_ROAD = "no_road"  # no centre line seen this frame (none, stale or an empty image)
    SAME_IMAGE = "same_image"  # this image was measured already
    SHORT = "short"
    CURVED = "curved"
    DIRECTION = "direction"
    OFF_ROAD = "off_road"  # the leg the line agrees with is not on a road by the route file
    OFFSET = "offset"
    GATE = "gate"


class RoadFixKind(StrEnum):
    NONE = ""
    LEG = "leg"  # the line along a route leg
    WAYPOINT = "waypoint"  # the line through a route point


@dataclass(frozen=True)
class RoadFixReport:
    """What the road did to the estimate this frame (in the frame record)."""

    status: RoadFixStatus
    why: RoadFixWhy = RoadFixWhy.NONE
    kind: RoadFixKind = RoadFixKind.NONE  # by which rule
    index: int | None = None  # the leg's first route point, or the waypoint
    angle_deg: float = math.nan  # seen line's direction minus the leg's (the legs' bisector)
    offset_m: float = math.nan  # the vehicle's offset from the seen line, left +
    innovation_m: float = math.nan  # measured minus the estimate's, along the normal
    mahalanobis2: float = math.nan
    seen_m: float = math.nan  # length of the fitted part of the line
    residual_m: float = math.nan  # farthest fitted point from the fitted line
    seq: int | None = None  # the camera image's sequence number
    sigma_m: float = math.nan  # the measurement's standard deviation, chord and bend in it
    chord_m: float = 0.0  # how far the road may run beside the leg (a chord of a curve)
    bend_m: float = 0.0  # how far the fitted line may miss the road at the vehicle (a bend)


@dataclass(frozen=True)
class LineFit:
    """A straight line through a part of a centre line, vehicle frame."""

    points: int
    centre: tuple[float, float]
    direction: tuple[float, float]  # unit, from the near points towards the far ones
    seen_m: float  # extent of the fitted points along the direction
    residual_m: float  # the largest distance of a fitted point from the line

    @property
    def offset_m(self) -> float:
        """The vehicle frame's origin's signed distance from the line, left of it +."""
        (cx, cy), (ux, uy) = self.centre, self.direction
        return uy * cx - ux * cy


@njit(cache=True, boundscheck=False, nogil=True)
def _fit_window(points: np.ndarray, s_lo: float, s_hi: float) -> tuple[float, ...]:
    """Total least squares over the points whose arc length along the polyline (from its first
    point) lies in [s_lo, s_hi]: (count, centre x, y, direction x, y, extent, largest
    residual), count 0 for fewer than two. The direction is the covariance's principal axis,
    oriented from the first point used towards the last."""
    n = points.shape[0]
    first = -1
    last = -1
    arc = 0.0
    cx = 0.0
    cy = 0.0
    for i in range(n):
        if i > 0:
            arc += math.hypot(points[i, 0] - points[i - 1, 0], points[i, 1] - points[i - 1, 1])
        if arc > s_hi:
            break
        if arc >= s_lo:
            if first < 0:
                first = i
            last = i
            cx += points[i, 0]
            cy += points[i, 1]
    m = last - first + 1
    if first < 0 or m < 2:
        return 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0
    cx /= m
    cy /= m
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(first, last + 1):
        dx = points[i, 0] - cx
        dy = points[i, 1] - cy
        sxx += dx * dx
        syy += dy * dy
        sxy += dx * dy
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    ux = math.cos(angle)
    uy = math.sin(angle)
    if ux * (points[last, 0] - points[first, 0]) + uy * (points[last, 1] - points[first, 1]) < 0:
        ux = -ux
        uy = -uy
    lo = math.inf
    hi = -math.inf
    worst = 0.0
    for i in range(first, last + 1):
        dx = points[i, 0] - cx
        dy = points[i, 1] - cy
        s = ux * dx + uy * dy
        lo = min(lo, s)
        hi = max(hi, s)
        worst = max(worst, abs(ux * dy - uy * dx))
    return float(m), cx, cy, ux, uy, hi - lo, worst


@njit(cache=True, boundscheck=False, nogil=True)
def _foot(points: np.ndarray, qx: float, qy: float) -> tuple[float, float, float, float, float]:
    """The point of the polyline nearest (qx, qy): (its arc length from the first point, the
    distance, the polyline's whole length, the point's x, y)."""
    best_d = math.inf
    best_s = 0.0
    fx = points[0, 0]
    fy = points[0, 1]
    arc = 0.0
    for i in range(points.shape[0] - 1):
        ax = points[i, 0]
        ay = points[i, 1]
        ex = points[i + 1, 0] - ax
        ey = points[i + 1, 1] - ay
        seg = math.hypot(ex, ey)
        f = 0.0
        if seg > 0.0:
            f = min(1.0, max(0.0, ((qx - ax) * ex + (qy - ay) * ey) / (seg * seg)))
        d = math.hypot(qx - ax - f * ex, qy - ay - f * ey)
        if d < best_d:
            best_d = d
            best_s = arc + f * seg
            fx = ax + f * ex
            fy = ay + f * ey
        arc += seg
    return best_s, best_d, arc, fx, fy


def _as_points(points: np.ndarray) -> np.ndarray | None:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    return pts if pts.ndim == 2 and pts.shape[0] >= 2 and pts.shape[1] == 2 else None


def fit_line(points: np.ndarray, s_lo: float, s_hi: float) -> LineFit | None:
    """The straight line through the part of a centre line (near to far, vehicle frame) from
    arc length ``s_lo`` to ``s_hi``; None for fewer than 2 points there."""
    pts = _as_points(points)
    if pts is None:
        return None
    m, cx, cy, ux, uy, extent, worst = _fit_window(pts, float(s_lo), float(s_hi))
    return LineFit(int(m), (cx, cy), (ux, uy), extent, worst) if m >= 2 else None


def foot_on_line(
    points: np.ndarray, x: float, y: float
) -> tuple[float, float, float, tuple[float, float]]:
    """The nearest point of a centre line to (x, y): (its arc length along the line, its
    distance, the line's length, the point)."""
    pts = _as_points(points)
    if pts is None:
        return 0.0, math.inf, 0.0, (math.nan, math.nan)
    at, d, length, fx, fy = _foot(pts, float(x), float(y))
    return at, d, length, (fx, fy)


def _legs(tracker: WaypointTracker) -> list[int]:
    """The legs (by the index of their first point) the vehicle may be on: the one ending at
    the active waypoint, then the next; the last leg once arrived."""
    n = tracker.route.count
    if tracker.arrived:
        return [n - 2]
    k = tracker.index
    return [j for j in (k - 1, k) if 0 <= j <= n - 2]


def _leg_geometry(tracker: WaypointTracker, j: int) -> tuple[float, float, float]:
    """(start east, start north, direction) of leg j (from point j to j + 1)."""
    r = tracker.route
    ae, an = float(r.east_m[j]), float(r.north_m[j])
    return ae, an, math.atan2(float(r.north_m[j + 1]) - an, float(r.east_m[j + 1]) - ae)


def _on_road(tracker: WaypointTracker, legs: list[int], cfg: RoadFixConfig) -> bool:
    """May the road run along these legs, by the route file and ``legs``: one marked yes, or
    (auto) one not marked no."""
    marks = [tracker.route.leg_on_road(j) for j in legs]
    return any(m is True for m in marks) or (
        cfg.legs == "auto" and any(m is None for m in marks))


def correct_from_road(
    now_s: float,
    estimator: PoseEstimator | None,
    tracker: WaypointTracker | None,
    centroids: RoadCentroids | None,
    lines: tuple[np.ndarray, ...],
    last_key: tuple[int, float] | None,
    cfg: RoadFixConfig,
) -> tuple[RoadFixReport, tuple[int, float] | None]:
    """Correct ``estimator`` (in place) across the route from the road's centre line ``lines``
    (:func:`augv.core.roads.roads_in_vehicle_frame` of ``centroids``: in the vehicle frame at
    ``now_s``, to which the estimator is predicted first), by the rules of the module
    docstring. Returns the report and the key of the last image measured (to be given back
    next frame)."""
    if not cfg.enabled:
        return RoadFixReport(RoadFixStatus.IDLE, RoadFixWhy.OFF), last_key
    if tracker is None:
        return RoadFixReport(RoadFixStatus.IDLE, RoadFixWhy.NO_ROUTE), last_key
    if estimator is None or not (estimator.initialised and estimator.heading_known):
        return RoadFixReport(RoadFixStatus.IDLE, RoadFixWhy.NO_POSE), last_key
    estimator.advance(now_s)  # the heading and position the line's vehicle frame is at
    line = _as_points(lines[0]) if centroids is not None and lines else None
    if centroids is None or line is None:
        return RoadFixReport(RoadFixStatus.IDLE, RoadFixWhy.NO_ROAD), last_key
    key = (centroids.seq, centroids.time_s)
    if key == last_key:
        return RoadFixReport(RoadFixStatus.IDLE, RoadFixWhy.SAME_IMAGE, seq=centroids.seq), key
    seq = centroids.seq
    legs = _legs(tracker)
    near = fit_line(line, 0.0, cfg.fit_length_m)
    assert near is not None  # two points at least, the first at arc 0
    report = _by_leg(now_s, estimator, tracker, near, legs, cfg, seq)
    retry = (RoadFixWhy.SHORT, RoadFixWhy.CURVED, RoadFixWhy.DIRECTION)
    length = float(np.hypot(*np.diff(line, axis=0).T).sum())
    if report.why in retry and length > cfg.fit_length_m and len(legs) == 2:
        # the road after a turn, seen beyond the turn: the far part along the next leg
        far = fit_line(line, length - cfg.fit_length_m, length)
        if far is not None:
            ahead = _by_leg(now_s, estimator, tracker, far, legs[1:], cfg, seq)
            report = ahead if ahead.why not in retry else report
    if report.why in retry:
        report = _by_waypoint(now_s, estimator, tracker, line, cfg, seq) or report
    estimator.stats[
        "road_used" if report.status is RoadFixStatus.USED else f"road_refused_{report.why}"
    ] += 1
    return report, key


def _turns(tracker: WaypointTracker, cfg: RoadFixConfig) -> list[float]:
    """The route's turn at each point (radians, left +; 0 at the ends), and 0 where it runs
    straight on (less than ``max_angle_deg``, the rules' own tolerance) or turns a corner
    (``corner_turn_deg`` or more): what is left are the gentle turns of a curve rounded by
    chords."""
    n = tracker.route.count
    heading = [_leg_geometry(tracker, j)[2] for j in range(n - 1)]
    turns = [0.0] * n
    for k in range(1, n - 1):
        t = wrap_angle(heading[k] - heading[k - 1])
        if math.radians(cfg.max_angle_deg) <= abs(t) < math.radians(cfg.corner_turn_deg):
            turns[k] = t
    return turns


def _chord_m(tracker: WaypointTracker, j: int, cfg: RoadFixConfig) -> float:
    """How far the road may run beside leg j, the route points being on the road: zero unless
    the leg is a *chord*, a leg the route turns gently into and out of the same way (a curve
    rounded by chords). At a gentle turn between two chords the road's direction is their
    bisector: it leaves each at half the turn; between a chord and a leg that is none (where
    the curve begins) it leaves the chord at the whole turn and runs along the other leg. A
    circular arc leaving its chord of length L at angles a and b bulges by about L (a + b) / 8
    (the sagitta, for a = b)."""
    r = tracker.route
    turns = _turns(tracker, cfg)

    def chord(i: int) -> bool:
        return 0 <= i <= r.count - 2 and turns[i] * turns[i + 1] > 0.0

    if not chord(j):
        return 0.0
    leave = sum(abs(turns[k]) * (0.5 if chord(other) else 1.0)
                for k, other in ((j, j - 1), (j + 1, j + 1)))
    length = math.hypot(float(r.east_m[j + 1] - r.east_m[j]),
                        float(r.north_m[j + 1] - r.north_m[j]))
    return length * leave / 8.0


def _bend_m(fit: LineFit) -> float:
    """How far the fitted line, extended back to the vehicle, may miss the road there because
    the road bends: a parabola whose fit over an extent c, centred d ahead, leaves the largest
    residual r misses the origin by r (6 d^2 / c^2 - 1/2)."""
    d = fit.centre[0] * fit.direction[0] + fit.centre[1] * fit.direction[1]
    if fit.seen_m <= 0.0:
        return 0.0
    return fit.residual_m * max(0.0, 6.0 * (d / fit.seen_m) ** 2 - 0.5)


def _by_leg(now_s: float, estimator: PoseEstimator, tracker: WaypointTracker, fit: LineFit,
            legs: list[int], cfg: RoadFixConfig, seq: int) -> RoadFixReport:
    """The leg rule: the fitted part of the line along the first of ``legs`` it agrees with."""
    seen = float(estimator.x[PSI]) + math.atan2(fit.direction[1], fit.direction[0])
    angles = [wrap_angle(seen - _leg_geometry(tracker, j)[2]) for j in legs]
    agree = [i for i, a in enumerate(angles) if abs(a) <= math.radians(cfg.max_angle_deg)]
    i = agree[0] if agree else 0
    j = legs[i] if legs else None
    ae, an, theta = _leg_geometry(tracker, j) if j is not None else (0.0, 0.0, seen)
    normal = (-math.sin(theta), math.cos(theta))  # the leg's left
    # the vehicle's offset left of the seen line is its true cross-track from the leg: the
    # true position's component along the leg's normal
    value = fit.offset_m + normal[0] * ae + normal[1] * an
    # unless the leg is a chord of a curve (the road runs beside it by up to the sagitta) or
    # the road bends between the vehicle and the part fitted: errors of the measurement the
    # filter must know of, the same in image after image (an error across a leg turned a
    # little from one whose cross-track is known moves the estimate along that one by the
    # error over the sine of the angle between them)
    chord = _chord_m(tracker, j, cfg) if j is not None else 0.0
    bend = _bend_m(fit)
    return _apply(now_s, estimator, RoadFixKind.LEG, j, fit, angles[i] if angles else math.nan,
                  bool(agree), j is not None and _on_road(tracker, [j], cfg), normal, value,
                  fit.offset_m, (chord, bend), cfg, seq)


def _by_waypoint(now_s: float, estimator: PoseEstimator, tracker: WaypointTracker,
                 line: np.ndarray, cfg: RoadFixConfig, seq: int) -> RoadFixReport | None:
    """The waypoint rule: the line passes the active waypoint; None while the waypoint is not
    beside the part of the line in view."""
    if tracker.arrived:
        return None
    route, k = tracker.route, tracker.index
    x = estimator.x
    psi = float(x[PSI])
    c, s = math.cos(psi), math.sin(psi)
    de, dn = float(route.east_m[k]) - float(x[E]), float(route.north_m[k]) - float(x[N])
    wx, wy = c * de + s * dn, -s * de + c * dn  # the waypoint in the vehicle frame
    at, dist, length, (fx, fy) = foot_on_line(line, wx, wy)
    if not 0.0 < at < length:
        return None
    half = cfg.fit_length_m / 2.0
    fit = fit_line(line, at - half, at + half)
    if fit is None:
        return None
    legs = [j for j in (k - 1, k) if 0 <= j <= route.count - 2]
    directions = [_leg_geometry(tracker, j)[2] for j in legs]
    # the road's direction at a route point on it: the two legs' bisector (a route that
    # rounds a curve by chords has its points on the curve)
    bisector = directions[0] + (wrap_angle(directions[1] - directions[0]) / 2.0
                                if len(directions) == 2 else 0.0)
    angle = wrap_angle(psi + math.atan2(fit.direction[1], fit.direction[0]) - bisector)
    ux, uy = fit.direction
    nx, ny = -uy, ux  # the line's left, vehicle frame
    normal = (c * nx - s * ny, s * nx + c * ny)
    # the waypoint lies on the road: its distance from the seen line (the polyline itself,
    # which a fitted line would cut inside a curve), signed by the line's left, is the
    # estimate's error along the line's normal; the heading only turns the normal into the
    # local frame
    innovation = math.copysign(dist, nx * (wx - fx) + ny * (wy - fy))
    value = normal[0] * float(x[E]) + normal[1] * float(x[N]) + innovation
    return _apply(now_s, estimator, RoadFixKind.WAYPOINT, k, fit, angle,
                  abs(angle) <= math.radians(cfg.max_angle_deg), _on_road(tracker, legs, cfg),
                  normal, value, fit.offset_m, (0.0, 0.0), cfg, seq)


def _apply(now_s: float, estimator: PoseEstimator, kind: RoadFixKind, index: int | None,
           fit: LineFit, angle: float, agrees: bool, on_road: bool, normal: tuple[float, float],
           value: float, offset: float, errors: tuple[float, float], cfg: RoadFixConfig,
           seq: int) -> RoadFixReport:
    """The checks common to both rules, in order, then the update along ``normal`` with the
    camera's noise and the ``errors`` (chord, bend) the geometry may add, in the worst case
    together."""
    x = estimator.x
    chord, bend = errors
    sigma = math.hypot(cfg.offset_sigma_m, chord + bend)
    innovation = value - (normal[0] * float(x[E]) + normal[1] * float(x[N]))

    def report(status: RoadFixStatus, why: RoadFixWhy, d2: float = math.nan) -> RoadFixReport:
        return RoadFixReport(status, why, kind, index, math.degrees(angle), offset,
                             innovation, d2, fit.seen_m, fit.residual_m, seq, sigma, chord,
                             bend)

    if fit.seen_m < cfg.min_length_m:
        return report(RoadFixStatus.REFUSED, RoadFixWhy.SHORT)
    if fit.residual_m > cfg.max_residual_m:
        return report(RoadFixStatus.REFUSED, RoadFixWhy.CURVED)
    if not agrees:
        return report(RoadFixStatus.REFUSED, RoadFixWhy.DIRECTION)
    if not on_road:
        return report(RoadFixStatus.REFUSED, RoadFixWhy.OFF_ROAD)
    if not abs(innovation) <= cfg.max_offset_m:
        return report(RoadFixStatus.REFUSED, RoadFixWhy.OFFSET)
    used, _, d2 = estimator.update_position_component(now_s, normal, value, sigma,
                                                      cfg.gate_chi2)
    if not used:
        return report(RoadFixStatus.REFUSED, RoadFixWhy.GATE, d2)
    return report(RoadFixStatus.USED, RoadFixWhy.NONE, d2)
