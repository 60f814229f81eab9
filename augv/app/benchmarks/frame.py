"""``augv bench frame`` (the frame step's rows): the whole navigation frame, stage by stage.

The pure frame step (:func:`augv.core.frame.step`) over thousands of frames of the vehicle's
configuration driving at 5 m/s with a slight turn: one 361-beam scan from the front scanner and
one 541-beam scan from the pitched terrain scanner each frame (the fusion rows' scenes: a wall, a
box, ground with a hole), a GPS fix, a VCU state, a route ahead. Rows: the whole step's median,
99th percentile and maximum in milliseconds, and its 99th percentile of the thread's CPU time
(what time slices given to other processes do not count); and each stage's median and share of
the total (the step's own ``timings``: fusion with ray clearing, the estimate, grid sampling and
the cost map with C-space growth and the clearance band, goal selection and the MDT, guidance).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Iterator

import numpy as np

from augv.app.benchmarks import Progress, silent
from augv.app.benchmarks.fusion import PERIOD_S, SPEED_MPS, YAW_RATE_RPS, bench_scans
from augv.app.config import load_config
from augv.core.frame import FrameInputs, new_state, step
from augv.core.geodesy import LocalFrame
from augv.core.protocols.can import VcuState
from augv.core.protocols.nmea import GpsFix
from augv.core.route import parse_route, to_local

TARGET = "frame"
ORIGIN = (1.3, 103.8)
STAGES = ("fusion", "estimate", "costmap", "plan", "guidance", "safety")


def _frames(n: int) -> Iterator[FrameInputs]:
    local = LocalFrame(*ORIGIN)
    x = y = yaw = 0.0
    for k in range(n):
        t = 100.0 + k * PERIOD_S
        lat, lon, _ = local.to_geodetic(x, y)
        course = (90.0 - math.degrees(yaw)) % 360.0
        fix = GpsFix(host_time=t - 0.05, time_us=k * 100_000, date=None, valid=True, mode=3,
                     lat=float(lat), lon=float(lon), hdop=1.0, speed_mps=SPEED_MPS,
                     course_deg=course, quality=1)
        vcu = VcuState(SPEED_MPS, math.degrees(YAW_RATE_RPS), 0.0, "AUTO", False, "TRACKING",
                       k % 16)
        yield FrameInputs(t, bench_scans(t), fix, vcu, t - 0.01)
        x += SPEED_MPS * PERIOD_S * math.cos(yaw)
        y += SPEED_MPS * PERIOD_S * math.sin(yaw)
        yaw += YAW_RATE_RPS * PERIOD_S


def _route() -> object:
    local = LocalFrame(*ORIGIN)
    lat, lon, _ = local.to_geodetic([0.0, 5000.0], [0.0, 250.0])
    text = "lat,lon\n" + "".join(f"{a:.9f},{b:.9f}\n" for a, b in zip(lat, lon, strict=True))
    return to_local(parse_route(text, "bench.csv"))


def measure_rows(frames: int) -> list[dict[str, object]]:
    cfg = load_config().nav
    state = new_state(cfg, _route())
    inputs = list(_frames(frames + 50))
    for inp in inputs[:50]:  # compile or load every kernel, settle the estimate
        _, state, _ = step(inp, state, cfg, timer=time.perf_counter)
    wall = np.empty(frames)
    cpu = np.empty(frames)
    stages = {name: np.empty(frames) for name in STAGES}
    gc.collect()
    gc.disable()
    try:
        for i, inp in enumerate(inputs[50:]):
            c0, t0 = time.thread_time(), time.perf_counter()
            _, state, record = step(inp, state, cfg, timer=time.perf_counter)
            wall[i], cpu[i] = time.perf_counter() - t0, time.thread_time() - c0
            for name in STAGES:
                stages[name][i] = record.timings.get(name, math.nan)
    finally:
        gc.enable()
    total = float(np.median(wall))
    rows: list[dict[str, object]] = [{
        "name": "frame step (75x75, 361 + 541 beams)",
        "median_ms": total * 1e3,
        "p99_ms": float(np.percentile(wall, 99) * 1e3),
        "max_ms": float(wall.max() * 1e3),
        "cpu_p99_ms": float(np.percentile(cpu, 99) * 1e3),
        "frames": frames,
    }]
    for name in STAGES:
        med = float(np.median(stages[name]))
        rows.append({"name": f"  stage {name}", "median_ms": med * 1e3,
                     "share": round(med / total, 3)})
    return rows


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    progress("the frame step, stage by stage")
    yield from measure_rows(300 if quick else 3000)
