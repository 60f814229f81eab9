"""``augv bench status``: what the status socket costs the frame loop, per frame.

Rows, with 0, 1 and 50 watching clients (each reading every line, in a separate process so its
reading does not run on the server's loop):

- ``publish``: the frame loop's synchronous call, ``server.publish(frame)`` with a FRAME as the
  process fills it: one encode, one queue put per client;
- ``loop``: the same call plus the writer tasks' work until every client's line is handed to
  the kernel, i.e. all the event loop spends on the status socket per frame.

Also ``set_map``: building the MAP of a 75 x 75 grid with a path (:func:`make_map`) and encoding
it, once per frame whatever the number of clients; and ``encode`` alone, the floor of
``publish``. Medians, 99th percentiles and maxima of single calls in microseconds;
``x_publish_0`` is each median over the 0-client publish median, and ``budget_pct`` the share of
the 100 ms frame period. ``delivered`` says every client received every frame and none was
dropped.
"""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from augv.app.vehicle.status.codec import MapClass, encode, make_map
from augv.app.vehicle.status.server import StatusServer
from augv.core import log
from augv.core.grid import Grid

TARGET = "status"
CLIENTS = (0, 1, 50)
FRAME_PERIOD_S = 0.1
# between two measured frames, so the reading clients keep up and none is dropped as slow
PACE_S = 0.004

FRAME: dict[str, Any] = {
    "seq": 0, "time": 5123.4567, "utc": "2026-12-15T03:00:00.100Z", "mode": "DRIVE",
    "stop_reason": "NONE",
    "command": {"heading_deg": -3.2, "speed_mps": 4.5, "mode": "DRIVE", "stop_reason": "NONE"},
    "pose": {"east_m": 12.3, "north_m": -4.5, "heading_deg": 87.0, "speed_mps": 4.4,
             "std_m": 3.1},
    "fix": {"valid": True, "lat": 1.3001, "lon": 103.8002, "hdop": 1.1, "age_s": 0.04},
    "waypoint": {"index": 3, "count": 12, "name": "wp3", "distance_m": 41.2},
    "inputs": {name: {"health": "OK", "age_s": 0.02}
               for name in ("gps", "lasers.front", "lasers.terrain", "vehicle", "roads")},
    "timings": {"compute_ms": {"last": 0.61, "median": 0.55, "p99": 1.2, "max": 2.0},
                "lateness_ms": {"last": 0.2, "median": 0.1, "p99": 0.9, "max": 1.5},
                "overruns": 0, "skipped": 0, "frames": 0},
}

# A reader process: N connections, each subscribed, every line read; prints the FRAME count of
# each connection when the server closes them.
_READERS = r"""
import json, selectors, socket, sys
path, n = sys.argv[1], int(sys.argv[2])
sel = selectors.DefaultSelector()
counts = {}
for i in range(n):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(path)
    s.sendall(b'?WATCH={"enable":true};')
    s.setblocking(False)
    sel.register(s, selectors.EVENT_READ, i)
    counts[i] = 0
open_ = n
while open_:
    for key, _ in sel.select():
        try:
            data = key.fileobj.recv(1 << 20)
        except ConnectionError:
            data = b""
        if not data:
            sel.unregister(key.fileobj)
            open_ -= 1
            continue
        counts[key.data] += data.count(b'"class":"FRAME"')
print(json.dumps(sorted(counts.values())))
"""


def _stats(times: np.ndarray) -> dict[str, float]:
    us = times * 1e6
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max())}


async def _paced(fn: Callable[[], object], repeats: int) -> np.ndarray:
    """Single calls ``PACE_S`` apart on the event loop, as the frame loop makes them (not in a
    tight loop, whose warm caches would flatter every figure alike)."""
    for _ in range(10):
        fn()
    times = np.empty(repeats)
    gc.disable()
    try:
        for i in range(repeats):
            t0 = time.perf_counter()
            fn()
            times[i] = time.perf_counter() - t0
            await asyncio.sleep(PACE_S)
    finally:
        gc.enable()
    return times


async def _with_clients(n_clients: int, frames: int, folder: Path) -> dict[str, Any]:
    path = folder / f"bench-{n_clients}.sock"
    server = StatusServer(path, max_clients=max(1, n_clients))
    await server.start()
    readers = None
    try:
        if n_clients:
            readers = subprocess.Popen(
                [sys.executable, "-c", _READERS, str(path), str(n_clients)],
                stdout=subprocess.PIPE, text=True,
            )
            end = time.monotonic() + 30
            while server.stats()["watching"] < n_clients:
                if time.monotonic() > end or readers.poll() is not None:
                    raise RuntimeError("the reader process did not subscribe")
                await asyncio.sleep(0.01)
        clients = list(server._clients.values())
        publish = np.empty(frames)
        loop = np.empty(frames)
        gc.disable()
        try:
            for seq in range(1, frames + 1):
                frame = dict(FRAME, seq=seq)
                t0 = time.perf_counter()
                server.publish(frame)
                t1 = time.perf_counter()
                # the writer tasks run when the loop is free: until every line is written
                while any(not c.queue.empty() for c in clients):
                    await asyncio.sleep(0)
                t2 = time.perf_counter()
                publish[seq - 1], loop[seq - 1] = t1 - t0, t2 - t0
                await asyncio.sleep(PACE_S)
        finally:
            gc.enable()
        dropped = server.stats()["dropped_slow"]
    finally:
        await server.close()
    delivered = dropped == 0
    if readers is not None:
        out, _ = readers.communicate(timeout=60)
        counts = json.loads(out)
        delivered = delivered and counts == [frames] * n_clients
    return {"publish": publish, "loop": loop, "delivered": delivered}


def run(quick: bool) -> list[dict[str, object]]:
    frames = 200 if quick else 2000
    rows: list[dict[str, object]] = []
    grid = Grid(75, 75, 0.2, 3.0, 7.5)
    rng = np.random.default_rng(0)
    classes = rng.choice(np.array(list(MapClass), dtype=np.uint8), size=grid.shape)
    path = [(r, 37) for r in range(75)]
    results = {}
    log.configure(level=logging.WARNING)  # not one line per benchmark client
    try:
        with tempfile.TemporaryDirectory(prefix="augv-bench-") as tmp:
            for n in CLIENTS:
                results[n] = asyncio.run(_with_clients(n, frames, Path(tmp)))
        server = StatusServer(Path("unused"))
        encode_times = asyncio.run(_paced(lambda: encode({"class": "FRAME", **FRAME}), frames))
        map_times = asyncio.run(_paced(
            lambda: server.set_map(make_map(1, classes, grid, path, (74, 37), (10, 37))), frames
        ))
    finally:
        log.configure()
    base = float(np.median(results[0]["publish"]))

    def row(name: str, clients: int | str, times: np.ndarray, **extra: object) -> None:
        s = _stats(times)
        rows.append({"name": name, "clients": clients, "calls": len(times), **s,
                     "x_publish_0": s["median_us"] / (base * 1e6),
                     "budget_pct": s["median_us"] / (FRAME_PERIOD_S * 1e6) * 100, **extra})

    row("encode FRAME", "-", encode_times)
    for n in CLIENTS:
        r = results[n]
        row("publish", n, r["publish"], delivered=r["delivered"])
        row("loop (publish + writes)", n, r["loop"], delivered=r["delivered"])
    row("make_map + set_map 75x75", "-", map_times)
    return rows
