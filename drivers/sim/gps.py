"""A simulated standalone GPS receiver: NMEA (GGA, GSA, RMC, VTG with valid checksums) at 10 Hz.

The truth comes from a pluggable track ``t -> (lat, lon, speed m/s, course deg)``. The reported
position is the truth plus the error of a receiver without differential correction, as the
paper's Figure 2 shows it:

- a slowly wandering offset, a first-order Gauss-Markov process per axis (east, north) whose
  stationary spread gives the configured CEP (CEP = 1.1774 sigma for a circular Gaussian);
- sudden multipath jumps: at random (Poisson) instants the position steps by ``jump_m`` in a
  random direction, and steps back when the jump ends;
- periods without a fix (GGA quality 0, RMC V, GSA 1, empty fields), also at Poisson instants.

Everything draws from one seeded ``numpy.random.Generator``, so a seed gives the same bytes on
every run. :class:`GpsSimulator` is a pure generator (:meth:`GpsSimulator.step` for times in
increasing order, :meth:`GpsSimulator.nmea` for its bytes); :func:`run_on_pty` drives it in real
time into a pty master for end-to-end tests. Given a ``baud``, it is a receiver at that line
speed: while the driver's end of the pty is set to another speed, what it sends arrives as
noise (:mod:`drivers.sim.line`).
"""

from __future__ import annotations

import asyncio
import datetime as dt
import functools
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from augv.core.config import spec
from augv.core.geodesy import WGS84_A, WGS84_E2
from drivers.pty import PtyDevice
from drivers.sim.line import garble, line_baud

Track = Callable[[float], tuple[float, float, float, float]]
"""Seconds since the start -> (latitude deg, longitude deg, speed m/s, course deg true)."""

CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))  # 1.1774: median radius of a 2-D Gaussian
KNOT_MPS = 1852.0 / 3600.0
PDOP_PER_HDOP = 1.6  # a typical open-sky geometry: PDOP and VDOP a little above HDOP
VDOP_PER_HDOP = 1.3


@dataclass(frozen=True)
class GpsNoiseConfig:
    cep_m: float = field(default=10.0, metadata=spec(min=0.0, max=1000.0))
    correlation_s: float = field(
        default=120.0, metadata=spec(min=0.1, max=1e5, doc="Gauss-Markov time constant")
    )
    jump_m: float = field(default=5.0, metadata=spec(min=0.0, max=1000.0))
    jump_rate_hz: float = field(default=1 / 40, metadata=spec(min=0.0, max=10.0))
    jump_duration_s: float = field(default=6.0, metadata=spec(min=0.1, max=3600.0, doc="mean"))
    outage_rate_hz: float = field(default=1 / 300, metadata=spec(min=0.0, max=10.0))
    outage_duration_s: float = field(default=4.0, metadata=spec(min=0.1, max=3600.0, doc="mean"))
    speed_sigma_mps: float = field(default=0.05, metadata=spec(min=0.0, max=100.0))
    course_sigma_deg: float = field(default=1.0, metadata=spec(min=0.0, max=180.0))


@dataclass(frozen=True)
class GpsSimConfig:
    rate_hz: float = field(default=10.0, metadata=spec(min=0.1, max=50.0))
    start_utc: str = field(default="2026-06-01T08:00:00", metadata=spec(doc="ISO time, UTC"))
    talker: str = field(default="GP", metadata=spec(choices=("GP", "GN")))
    altitude_m: float = field(default=15.0, metadata=spec(min=-500.0, max=9000.0))
    geoid_sep_m: float = field(default=7.0, metadata=spec(min=-200.0, max=200.0))
    satellites: int = field(default=8, metadata=spec(min=0, max=64))
    hdop: float = field(default=1.2, metadata=spec(min=0.1, max=99.0))
    noise: GpsNoiseConfig = field(default_factory=GpsNoiseConfig)


def stationary(lat: float, lon: float) -> Track:
    return lambda t: (lat, lon, 0.0, 0.0)


def straight_line(lat0: float, lon0: float, speed_mps: float, course_deg: float) -> Track:
    """Constant speed and course from (lat0, lon0), on the local tangent plane."""
    m_per_deg_lat, m_per_deg_lon = _metres_per_degree(lat0)
    c = math.radians(course_deg)

    def track(t: float) -> tuple[float, float, float, float]:
        d = speed_mps * t
        return (
            lat0 + d * math.cos(c) / m_per_deg_lat,
            lon0 + d * math.sin(c) / m_per_deg_lon,
            speed_mps,
            course_deg,
        )

    return track


def _metres_per_degree(lat_deg: float) -> tuple[float, float]:
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1.0 - WGS84_E2 * s * s)
    meridian = WGS84_A * (1.0 - WGS84_E2) / w**3
    normal = WGS84_A / w
    return math.radians(1.0) * meridian, math.radians(1.0) * normal * math.cos(
        math.radians(lat_deg)
    )


@dataclass(frozen=True)
class SimEpoch:
    t: float  # seconds since start
    utc: dt.datetime
    true_lat: float
    true_lon: float
    lat: float  # reported (truth + error)
    lon: float
    error_east_m: float
    error_north_m: float
    speed_mps: float
    course_deg: float
    has_fix: bool
    jumping: bool


class GpsSimulator:
    def __init__(self, track: Track, cfg: GpsSimConfig | None = None, seed: int = 0) -> None:
        self.cfg = cfg or GpsSimConfig()
        self.track = track
        self.rng = np.random.default_rng(seed)
        n = self.cfg.noise
        self._sigma = n.cep_m / CEP_PER_SIGMA
        self._gm = self.rng.normal(0.0, self._sigma, 2) if self._sigma > 0 else np.zeros(2)
        self._jump = np.zeros(2)
        self._jump_left = 0.0
        self._outage_left = 0.0
        self._t: float | None = None
        self._start = dt.datetime.fromisoformat(self.cfg.start_utc).replace(tzinfo=dt.UTC)

    def step(self, t: float) -> SimEpoch:
        """Advance the error processes to ``t`` (seconds, increasing) and sample the receiver."""
        n = self.cfg.noise
        dt_s = 0.0 if self._t is None else t - self._t
        if dt_s < 0:
            raise ValueError(f"time went backwards: {self._t} -> {t}")
        self._t = t
        if dt_s > 0:
            phi = math.exp(-dt_s / n.correlation_s)
            self._gm = phi * self._gm + self._sigma * math.sqrt(1 - phi * phi) * self.rng.normal(
                0.0, 1.0, 2
            )
            self._jump_left -= dt_s
            if self._jump_left <= 0:
                self._jump[:] = 0.0
                if self.rng.random() < n.jump_rate_hz * dt_s:
                    a = self.rng.uniform(0, 2 * math.pi)
                    self._jump = n.jump_m * np.array([math.cos(a), math.sin(a)])
                    self._jump_left = self.rng.exponential(n.jump_duration_s)
            self._outage_left -= dt_s
            if self._outage_left <= 0 and self.rng.random() < n.outage_rate_hz * dt_s:
                self._outage_left = self.rng.exponential(n.outage_duration_s)
        lat0, lon0, speed, course = self.track(t)
        err = self._gm + self._jump
        m_lat, m_lon = _metres_per_degree(lat0)
        speed_out = max(0.0, speed + self.rng.normal(0.0, n.speed_sigma_mps))
        course_out = (course + self.rng.normal(0.0, n.course_sigma_deg)) % 360.0
        return SimEpoch(
            t=t,
            utc=self._start + dt.timedelta(seconds=round(t, 3)),
            true_lat=lat0,
            true_lon=lon0,
            lat=lat0 + err[1] / m_lat,
            lon=lon0 + err[0] / m_lon,
            error_east_m=float(err[0]),
            error_north_m=float(err[1]),
            speed_mps=speed_out,
            course_deg=course_out,
            has_fix=self._outage_left <= 0,
            jumping=self._jump_left > 0,
        )

    def sentences(self, e: SimEpoch) -> list[str]:
        c = self.cfg
        tk = c.talker
        hms = e.utc.strftime("%H%M%S") + f".{e.utc.microsecond // 10000:02d}"
        date = e.utc.strftime("%d%m%y")
        if not e.has_fix:
            return [
                _sentence(f"{tk}GGA,{hms},,,,,0,00,99.99,,,,,,"),
                _sentence(f"{tk}GSA,A,1,,,,,,,,,,,,,99.99,99.99,99.99"),
                _sentence(f"{tk}RMC,{hms},V,,,,,,,{date},,,N"),
                _sentence(f"{tk}VTG,,T,,M,,N,,K,N"),
            ]
        lat, ns = _dm(e.lat, 2), "N" if e.lat >= 0 else "S"
        lon, ew = _dm(e.lon, 3), "E" if e.lon >= 0 else "W"
        kn = e.speed_mps / KNOT_MPS
        gga = (
            f"{tk}GGA,{hms},{lat},{ns},{lon},{ew},1,{c.satellites:02d},{c.hdop:.1f},"
            f"{c.altitude_m:.1f},M,{c.geoid_sep_m:.1f},M,,"
        )
        used = min(c.satellites, 12)
        # GSA has exactly 12 satellite fields, empty ones included, then PDOP, HDOP, VDOP
        sats = ",".join([f"{p:02d}" for p in range(1, used + 1)] + [""] * (12 - used))
        pdop, vdop = c.hdop * PDOP_PER_HDOP, c.hdop * VDOP_PER_HDOP
        return [
            _sentence(gga),
            _sentence(f"{tk}GSA,A,3,{sats},{pdop:.1f},{c.hdop:.1f},{vdop:.1f}"),
            _sentence(
                f"{tk}RMC,{hms},A,{lat},{ns},{lon},{ew},{kn:.3f},{e.course_deg:.2f},{date},,,A"
            ),
            _sentence(f"{tk}VTG,{e.course_deg:.2f},T,,M,{kn:.3f},N,{e.speed_mps * 3.6:.3f},K,A"),
        ]

    def nmea(self, e: SimEpoch) -> bytes:
        return "".join(s + "\r\n" for s in self.sentences(e)).encode("ascii")

    def epochs(self, duration_s: float, t0: float = 0.0) -> list[SimEpoch]:
        """Every epoch of ``duration_s`` seconds at the configured rate (pure, for tests)."""
        n = round(duration_s * self.cfg.rate_hz)
        return [self.step(t0 + k / self.cfg.rate_hz) for k in range(n)]


def _sentence(body: str) -> str:
    cs = functools.reduce(lambda a, ch: a ^ ord(ch), body, 0)
    return f"${body}*{cs:02X}"


def _dm(deg: float, width: int) -> str:
    """Degrees -> ddmm.mmmmm (lat, width 2) or dddmm.mmmmm (lon, width 3)."""
    a = abs(deg)
    d = int(a)
    m = round((a - d) * 60.0, 5)
    if m >= 60.0:
        d, m = d + 1, 0.0
    return f"{d:0{width}d}{m:08.5f}"


async def run_on_pty(
    sim: GpsSimulator,
    device: PtyDevice,
    duration_s: float | None = None,
    t0: float = 0.0,
    on_epoch: Callable[[SimEpoch], None] | None = None,
    baud: int | None = None,
) -> int:
    """Write epochs into ``device`` on absolute deadlines until ``duration_s`` (or cancelled);
    returns the number of epochs sent. Simulated time ``t0 + k / rate`` follows the loop clock.
    With ``baud``, an epoch is noise while the driver's end is set to another speed (a speed
    that cannot be read counts as matched)."""
    loop = asyncio.get_running_loop()
    rng = random.Random(0)
    period = 1.0 / sim.cfg.rate_hz
    start = loop.time()
    k = 0
    while duration_s is None or k * period < duration_s:
        deadline = start + k * period
        delay = deadline - loop.time()
        if delay > 0:
            await asyncio.sleep(delay)
        e = sim.step(t0 + k * period)
        if device.closed:
            break
        data = sim.nmea(e)
        line = line_baud(device.master) if baud is not None else None
        if baud is not None and line is not None and line != baud:
            data = garble(data, line, baud, rng)
        device.write_nowait(data)
        if on_epoch is not None:
            on_epoch(e)
        k += 1
    return k
