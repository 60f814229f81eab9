"""A fake frame loop around the real status server, for the status and watch tests.

The frames and the map are built here by hand, the way the process will fill them; the tests
know every value they hold.
"""

from __future__ import annotations

import asyncio
import copy
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np

from augv.app.vehicle.status import gpsd
from augv.app.vehicle.status.codec import MapClass, make_map
from augv.app.vehicle.status.server import StatusServer
from augv.core.grid import Grid

FRAME: dict[str, Any] = {
    "seq": 0,
    "time": 5123.4567,
    "utc": "2026-12-15T03:00:00.100Z",
    "mode": "DRIVE",
    "stop_reason": "NONE",
    "command": {"heading_deg": -3.2, "speed_mps": 4.5, "mode": "DRIVE", "stop_reason": "NONE"},
    "pose": {"east_m": 12.3, "north_m": -4.5, "heading_deg": 87.0, "speed_mps": 4.4,
             "std_m": 3.1, "lat": 1.299959304, "lon": 103.800110521},  # from an origin 1.3, 103.8
    "fix": {"valid": True, "lat": 1.3001, "lon": 103.8002, "hdop": 1.1, "age_s": 0.04, "mode": 3,
            "alt_m": 15.2, "satellites": 7},
    "waypoint": {"index": 3, "count": 12, "name": "wp3", "distance_m": 41.2},
    "inputs": {
        "gps": {"health": "OK", "age_s": 0.04},
        "gps_time": {"health": "OK", "age_s": 0.04},
        "gps_fix": {"health": "OK", "age_s": 0.04},
        "gps_jump": {"health": "OK", "age_s": None},
        "lasers.front": {"health": "OK", "age_s": 0.02},
        "lasers.terrain": {"health": "STALE", "age_s": 0.61},
        "vehicle": {"health": "OK", "age_s": 0.01},
        "roads": {"health": "ABSENT", "age_s": None},
    },
    "timings": {
        "compute_ms": {"last": 0.61, "median": 0.55, "p99": 1.2, "max": 2.0},
        "lateness_ms": {"last": 0.2, "median": 0.1, "p99": 0.9, "max": 1.5},
        "overruns": 0,
        "skipped": 0,
        "frames": 0,
    },
}


def frame(seq: int) -> dict[str, Any]:
    """FRAME number ``seq``: the example frame with its counters and time advanced."""
    f = copy.deepcopy(FRAME)
    f["seq"] = seq
    f["time"] = round(5000.0 + seq * 0.1, 4)
    f["timings"]["frames"] = seq
    return f


# A small grid, drawn one character per cell on a 120 x 50 terminal: cross-country everywhere,
# a road down the middle, an obstacle block on the left with its c-space ring, a trench on the
# right, an unknown patch, and a path up the road.
SMALL_GRID = Grid(rows=30, cols=40, resolution_m=0.2, x_min_m=3.0, y_max_m=4.0)
OBSTACLE_ROWS, OBSTACLE_COLS = range(15, 19), range(5, 10)
ROAD_COLS = range(18, 23)
PATH = [(r, 20) for r in range(0, 25)]
GOAL = (24, 20)
LOOKAHEAD = (8, 20)


def small_classes() -> np.ndarray:
    c = np.full(SMALL_GRID.shape, MapClass.CROSS_COUNTRY, dtype=np.uint8)
    c[:, ROAD_COLS.start : ROAD_COLS.stop] = MapClass.ROAD
    c[14:20, 4:11] = MapClass.CSPACE
    c[OBSTACLE_ROWS.start : OBSTACLE_ROWS.stop, OBSTACLE_COLS.start : OBSTACLE_COLS.stop] = (
        MapClass.OBSTACLE
    )
    c[5:7, 30:38] = MapClass.TRENCH
    c[26:30, 0:6] = MapClass.UNKNOWN
    return c


def small_map(seq: int) -> dict[str, Any]:
    return make_map(seq, small_classes(), SMALL_GRID, PATH, GOAL, LOOKAHEAD)


class ServerThread:
    """The real server on its own event loop in a thread, publishing a frame (and its map)
    every ``period_s``; for clients that run as separate processes."""

    def __init__(self, path: Path, period_s: float = 0.05, with_map: bool = True,
                 with_frames: bool = True, frames: list[dict[str, Any]] | None = None,
                 receiver: gpsd.Device | None = None, **server_kw: Any) -> None:
        self.path = path
        self.period_s = period_s
        self.with_map = with_map
        self.with_frames = with_frames
        self.frames = frames  # published in turn, over and over; None: the fake frame
        self.receiver = receiver  # the GPS receiver DEVICES lists
        self.server_kw = server_kw
        self.published = 0
        self.server: StatusServer | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def start(self) -> None:
        self._ready.clear()
        self._thread = threading.Thread(target=self._main, name="status-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(10):
            raise AssertionError("the status server did not start")
        if self._error is not None:
            raise self._error

    def stop(self) -> None:
        if self._thread is None:
            return
        assert self._loop is not None and self._stop is not None
        self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)
        assert not self._thread.is_alive(), "the status server did not stop"
        self._thread = None
        if self._error is not None:
            raise self._error

    def _main(self) -> None:
        asyncio.run(self._serve())

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        try:
            self.server = StatusServer(self.path, **self.server_kw)
            self.server.set_devices(self.receiver, self.period_s)
            await self.server.start()
        except BaseException as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            while not self._stop.is_set():
                if not self.with_frames:
                    await self._stop.wait()
                    break
                self.published += 1
                if self.with_map:
                    self.server.set_map(small_map(self.published))
                if self.frames is None:
                    self.server.publish(frame(self.published))
                else:
                    self.server.publish(self.frames[(self.published - 1) % len(self.frames)])
                with suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), self.period_s)
        except BaseException as exc:  # pragma: no cover - reported by stop()
            self._error = exc
        finally:
            await self.server.close()


@contextmanager
def serving(path: Path, **kw: Any) -> Iterator[ServerThread]:
    srv = ServerThread(path, **kw)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()
