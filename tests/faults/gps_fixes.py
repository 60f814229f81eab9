"""Fixes for the pure GPS checks' tests: a receiver's epochs with their host receive times."""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Iterator

import numpy as np

from augv.core.protocols.nmea import GpsFix

DATE = dt.date(2026, 6, 1)


def epoch(host_s: float, utc_s: float, date: dt.date | None = DATE, **kw: object) -> GpsFix:
    """A valid epoch at receiver time ``utc_s`` (seconds of ``date``; past midnight rolls the
    date on) received at ``host_s``."""
    day, tod = divmod(utc_s, 86_400.0)
    d = None if date is None else date + dt.timedelta(days=int(day))
    base = GpsFix(host_time=host_s, time_us=round(tod * 1e6), date=d, valid=True, mode=3,
                  lat=1.3, lon=103.8, hdop=1.0, quality=1)
    return dataclasses.replace(base, **kw)  # type: ignore[arg-type]


def healthy(seconds: float, rate_hz: float = 10.0, seed: int = 1, utc0: float = 30_000.0,
            host0: float = 100.0, latency_s: float = 0.08) -> Iterator[GpsFix]:
    """A receiver at ``rate_hz`` whose epochs reach the host after a random latency (up to
    ``latency_s``) and, now and then, a host stall of a quarter of a second."""
    rng = np.random.default_rng(seed)
    for k in range(round(seconds * rate_hz)):
        t = k / rate_hz
        late = float(rng.uniform(0.0, latency_s))
        if rng.random() < 0.01:
            late += 0.25
        yield epoch(host0 + t + late, utc0 + t)
