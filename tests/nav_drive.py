"""A simulated drive for the navigation tests: a kinematic vehicle (the truth), the GPS simulator
on its track (NMEA bytes through the real decoder), a VCU reporting speed and yaw rate with noise
and bias, and the estimator (and, if given, the waypoint tracker) fed in time order.

The truth is a unicycle: speed follows its command within an acceleration limit, the yaw rate
follows its command within a lateral-acceleration and a yaw-rate limit. It is independent of the
code under test: the estimator only ever sees the GPS bytes and the noisy VCU values.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from augv.core.estimator import EstimatorConfig, FixOutcome, PoseEstimator
from augv.core.geodesy import LocalFrame
from augv.core.protocols.nmea import NmeaDecoder
from augv.core.route import LocalRoute, Route, RouteConfig, RoutePoint, to_local
from augv.core.waypoints import Guidance, WaypointConfig, WaypointTracker
from drivers.sim.gps import GpsNoiseConfig, GpsSimConfig, GpsSimulator, SimEpoch

ORIGIN = (1.3000, 103.8000)
FRAME = LocalFrame(*ORIGIN)
VCU_DT = 0.02  # the VCU's 50 Hz state message
GPS_EVERY = 5  # 10 Hz


def wrap(a: float | np.ndarray) -> float | np.ndarray:
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Truth:
    east_m: float = 0.0
    north_m: float = 0.0
    heading_rad: float = 0.0
    speed_mps: float = 0.0
    yaw_rate_rps: float = 0.0
    odometer_m: float = 0.0

    def step(self, dt: float, speed_cmd: float, yaw_rate_cmd: float) -> None:
        dv = max(-1.0 * dt, min(1.0 * dt, speed_cmd - self.speed_mps))
        self.speed_mps += dv
        lim = math.radians(25.0)
        if abs(self.speed_mps) > 0.5:
            lim = min(lim, 2.5 / abs(self.speed_mps))  # lateral acceleration 2.5 m/s^2
        self.yaw_rate_rps = max(-lim, min(lim, yaw_rate_cmd))
        mid = self.heading_rad + 0.5 * self.yaw_rate_rps * dt
        self.east_m += self.speed_mps * math.cos(mid) * dt
        self.north_m += self.speed_mps * math.sin(mid) * dt
        self.heading_rad = float(wrap(self.heading_rad + self.yaw_rate_rps * dt))
        self.odometer_m += abs(self.speed_mps) * dt


def loop_points() -> list[tuple[float, float]]:
    """A closed loop of about 1 km in the local frame (east, north): a 300 m x 160 m rectangle
    with cut corners, waypoints at the corners and between them; it ends where it starts."""
    pts = [
        (0.0, 0.0), (100.0, 0.0), (200.0, 0.0), (270.0, 0.0), (300.0, 30.0), (300.0, 130.0),
        (270.0, 160.0), (150.0, 160.0), (30.0, 160.0), (0.0, 130.0), (0.0, 80.0), (0.0, 30.0),
        (0.0, 0.0),
    ]
    return pts


def zigzag_points() -> list[tuple[float, float]]:
    """Sharp turns: 90 degrees, a 135 degree hairpin, short legs."""
    return [
        (0.0, 0.0), (120.0, 0.0), (120.0, 80.0), (40.0, 20.0), (40.0, 120.0), (140.0, 140.0),
        (160.0, 60.0), (260.0, 60.0),
    ]


def route_from_local(points: Sequence[tuple[float, float]], name: str = "test") -> Route:
    lat, lon, _ = FRAME.to_geodetic([p[0] for p in points], [p[1] for p in points])
    rps = tuple(
        RoutePoint(float(a), float(b), f"wp{i}", None, f"point {i}")
        for i, (a, b) in enumerate(zip(lat, lon, strict=True))
    )
    return Route(rps, name)


def local_route(points: Sequence[tuple[float, float]]) -> LocalRoute:
    return to_local(
        route_from_local(points), RouteConfig(origin_lat_deg=ORIGIN[0], origin_lon_deg=ORIGIN[1])
    )


def polyline_carrot(
    pts: np.ndarray, seg: int, e: float, n: float, lookahead: float
) -> tuple[int, float, float]:
    """The truth's own pure pursuit (independent of the waypoint code): the segment index kept
    monotonic, the point ``lookahead`` metres along the polyline past the projection."""
    while seg < len(pts) - 2:
        a, b = pts[seg], pts[seg + 1]
        d = b - a
        s = ((e - a[0]) * d[0] + (n - a[1]) * d[1]) / float(d @ d)
        if s < 1.0:
            break
        seg += 1
    a, b = pts[seg], pts[seg + 1]
    d = b - a
    length = float(np.hypot(*d))
    s = max(0.0, ((e - a[0]) * d[0] + (n - a[1]) * d[1]) / length)
    left = lookahead
    i, pos = seg, s
    while True:
        a, b = pts[i], pts[i + 1]
        length = float(np.hypot(*(b - a)))
        if pos + left <= length or i == len(pts) - 2:
            f = min(1.0, (pos + left) / length)
            p = a + f * (b - a)
            return seg, float(p[0]), float(p[1])
        left -= length - pos
        i, pos = i + 1, 0.0


@dataclass
class DriveLog:
    t: list[float] = field(default_factory=list)
    truth: list[tuple[float, float, float, float]] = field(default_factory=list)
    est: list[tuple[float, float, float, bool, float]] = field(default_factory=list)
    jumping: list[bool] = field(default_factory=list)
    gps_error: list[tuple[float, float]] = field(default_factory=list)
    has_fix: list[bool] = field(default_factory=list)
    outcomes: list[FixOutcome] = field(default_factory=list)
    guidance: list[Guidance | None] = field(default_factory=list)  # per sample, as ``t``
    odometer_m: float = 0.0
    arrived_at_s: float | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        tr = np.array(self.truth)
        es = np.array(self.est, dtype=float)
        return {
            "t": np.array(self.t),
            "true_e": tr[:, 0], "true_n": tr[:, 1], "true_psi": tr[:, 2], "true_v": tr[:, 3],
            "e": es[:, 0], "n": es[:, 1], "psi": es[:, 2], "heading_known": es[:, 3] > 0.5,
            "sigma": es[:, 4],
            "jumping": np.array(self.jumping), "has_fix": np.array(self.has_fix),
        }

    def errors(self, moving_mps: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Position error at every sample; heading error (degrees) while moving."""
        a = self.arrays()
        pos = np.hypot(a["e"] - a["true_e"], a["n"] - a["true_n"])
        moving = (np.abs(a["true_v"]) > moving_mps) & a["heading_known"]
        head = np.degrees(np.abs(wrap(a["psi"] - a["true_psi"])))[moving]
        return pos, head


def stats(x: np.ndarray) -> dict[str, float]:
    return {
        "median": float(np.median(x)),
        "p95": float(np.percentile(x, 95)),
        "max": float(np.max(x)),
    }


@dataclass(frozen=True)
class VcuNoise:
    speed_sigma_mps: float = 0.05
    speed_scale: float = 1.01
    yaw_rate_sigma_dps: float = 0.3
    yaw_rate_bias_dps: float = 0.3


Controller = Callable[[float, Truth, PoseEstimator, WaypointTracker | None], tuple[float, float]]
"""(t, truth, estimator, tracker) -> (speed command m/s, yaw-rate command rad/s)."""


def follow_truth_route(
    points: Sequence[tuple[float, float]], lookahead_m: float = 12.0
) -> Controller:
    """Steer the truth along the polyline from its true position (open loop for the filter)."""
    pts = np.array(points, dtype=float)
    state = {"seg": 0}

    def ctl(
        t: float, tr: Truth, est: PoseEstimator, trk: WaypointTracker | None
    ) -> tuple[float, float]:
        seg, ce, cn = polyline_carrot(pts, state["seg"], tr.east_m, tr.north_m, lookahead_m)
        state["seg"] = seg
        end = pts[-1]
        if seg == len(pts) - 2 and math.hypot(end[0] - tr.east_m, end[1] - tr.north_m) < 3.0:
            return 0.0, 0.0
        err = float(wrap(math.atan2(cn - tr.north_m, ce - tr.east_m) - tr.heading_rad))
        speed = 8.0 if abs(err) < math.radians(8) else 5.0
        return speed, 1.2 * err

    return ctl


def follow_guidance(max_speed_mps: float = 7.0) -> Controller:
    """Steer toward the tracker's look-ahead bearing (closed loop through the estimate)."""

    def ctl(
        t: float, tr: Truth, est: PoseEstimator, trk: WaypointTracker | None
    ) -> tuple[float, float]:
        assert trk is not None
        p = est.pose()
        if not p.initialised:
            return 0.0, 0.0
        if not p.heading_known:
            return 3.0, 0.0  # drive straight until the course gives a heading
        g = trk.update(p.east_m, p.north_m, p.heading_rad)
        if g.arrived:
            return 0.0, 0.0
        b = g.lookahead_bearing_rad
        speed = max_speed_mps if abs(b) < math.radians(10) else 5.0
        return speed, 1.2 * b

    return ctl


def drive(
    controller: Controller,
    duration_s: float,
    seed: int,
    start: Truth | None = None,
    noise: GpsNoiseConfig | None = None,
    est_cfg: EstimatorConfig | None = None,
    route: LocalRoute | None = None,
    wp_cfg: WaypointConfig | None = None,
    vcu: VcuNoise | None = None,
    epoch_filter: Callable[[SimEpoch], SimEpoch] | None = None,
    vcu_filter: Callable[[float, float, float], tuple[float, float]] | None = None,
    stop_when_arrived: bool = True,
    irregular: bool = True,
) -> tuple[DriveLog, PoseEstimator, WaypointTracker | None]:
    """Run the closed system for ``duration_s`` (or until ARRIVED). ``epoch_filter`` may alter
    what the receiver reports (a jump, an outage); ``vcu_filter`` what the VCU reports."""
    truth = dataclasses.replace(start) if start is not None else Truth()
    vn = vcu or VcuNoise()
    rng = np.random.default_rng(10_000 + seed)

    def track(t: float) -> tuple[float, float, float, float]:
        lat, lon, _ = FRAME.to_geodetic(truth.east_m, truth.north_m)
        speed = abs(truth.speed_mps)
        if speed < 0.3:
            course = float(rng.uniform(0.0, 360.0))  # a receiver's course at a standstill
        else:
            h = truth.heading_rad + (math.pi if truth.speed_mps < 0 else 0.0)
            course = (90.0 - math.degrees(h)) % 360.0
        return float(lat), float(lon), speed, course

    sim = GpsSimulator(track, GpsSimConfig(noise=noise or GpsNoiseConfig()), seed=seed)
    dec = NmeaDecoder()
    est = PoseEstimator(FRAME, est_cfg)
    trk = WaypointTracker(route, wp_cfg) if route is not None else None
    log = DriveLog()
    pending: list[tuple[int, bytes]] = []
    steps = round(duration_s / VCU_DT)
    for k in range(1, steps + 1):
        t = k * VCU_DT
        speed_cmd, rate_cmd = controller(t, truth, est, trk)
        truth.step(VCU_DT, speed_cmd, rate_cmd)
        speed_m = truth.speed_mps * vn.speed_scale + rng.normal(0.0, vn.speed_sigma_mps)
        rate_m = math.degrees(truth.yaw_rate_rps) + vn.yaw_rate_bias_dps
        rate_m += rng.normal(0.0, vn.yaw_rate_sigma_dps)
        if vcu_filter is not None:
            speed_m, rate_m = vcu_filter(t, speed_m, rate_m)
        est.update_vcu(t, speed_m, rate_m)
        if k % GPS_EVERY == 0:
            ep = sim.step(t)
            if epoch_filter is not None:
                ep = epoch_filter(ep)
            log.jumping.append(ep.jumping)
            log.gps_error.append((ep.error_east_m, ep.error_north_m))
            log.has_fix.append(ep.has_fix)
            # irregular arrival: 0 to 2 VCU periods late, sometimes two epochs at once
            delay = int(rng.integers(0, 3)) if irregular else 0
            pending.append((k + delay, sim.nmea(ep)))
        due = [b for kk, b in pending if kk <= k]
        pending = [(kk, b) for kk, b in pending if kk > k]
        for data in due:
            for fix in dec.feed(data, t):
                log.outcomes.append(est.update_gps(fix))
        if k % GPS_EVERY == 0:
            p = est.pose()
            log.t.append(t)
            log.truth.append((truth.east_m, truth.north_m, truth.heading_rad, truth.speed_mps))
            log.est.append(
                (p.east_m, p.north_m, p.heading_rad, p.heading_known, p.position_sigma_m)
            )
            if trk is not None:
                log.guidance.append(trk.last)
                if trk.last is not None and trk.last.arrived and log.arrived_at_s is None:
                    log.arrived_at_s = t
                    if stop_when_arrived:
                        break
    log.odometer_m = truth.odometer_m
    return log, est, trk
