"""``augv bench frame`` (fusion rows): laser fusion, grid sampling, and the core of a frame.

Rows, medians and 99th percentiles in milliseconds of single calls over thousands of frames of a
vehicle driving at 5 m/s with a slight turn (so the map window moves and ring rows are
forgotten): ``fusion_update`` with one 361-beam scan from the front scanner (a wall at 16 m,
a box, no return elsewhere: long clearing rays) and one 541-beam scan from the pitched terrain
scanner (flat ground with a trench across the line), ``sample_grid`` into the 75 x 75 grid, and
the chain fusion + sampling + cost map + fast MDT that a frame runs; and, for reading the 99th
percentiles, a busy loop as long as that chain's median, measured the same way: what the machine's
scheduling alone does to a call of that length. ``cpu_p99_ms`` is the 99th percentile of the
calling thread's CPU time per call, which time slices given to other processes do not count.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Iterator

import numpy as np

from augv.app.benchmarks import Progress, silent
from augv.core.config import NavConfig
from augv.core.costmap import CostMapParams, build_cost_map
from augv.core.fusion import FusionConfig, FusionState, fusion_update, new_fusion_state, sample_grid
from augv.core.grid import Grid
from augv.core.mounts import default_scanners
from augv.core.planner import Planner
from augv.core.protocols.scan import BeamReason, Scan

TARGET = "frame"
PERIOD_S = 0.1
SPEED_MPS = 5.0
YAW_RATE_RPS = 0.05


def _front_ranges(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A wall across at 16 m ahead of the bumper for |angle| < 15°, a box at 8 m straight ahead."""
    with np.errstate(divide="ignore"):
        r = np.where(np.abs(angles) < math.radians(15), 16.0 / np.cos(angles), np.nan)
    r[np.abs(angles) < math.radians(4)] = 8.0
    reasons = np.where(np.isnan(r), BeamReason.NO_RETURN, BeamReason.VALID).astype(np.uint8)
    return r, reasons


def _terrain_ranges(
    angles: np.ndarray, pitch_deg: float, height_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Flat ground where the beam points down; a 1 m deep hole over the right-hand part."""
    down = np.cos(angles) * math.sin(math.radians(pitch_deg))
    with np.errstate(divide="ignore"):
        r = np.where(down > 1e-6, height_m / down, np.nan)
    r[r > 20.0] = np.nan
    hole = (angles < -math.radians(20)) & (angles > -math.radians(60))
    r[hole] *= 1.3  # returns from below the ground plane
    reasons = np.where(np.isnan(r), BeamReason.NO_RETURN, BeamReason.VALID).astype(np.uint8)
    return r, reasons


def _measure(fn: Callable[[], object], calls: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-call wall times and the calling thread's CPU times (s): a call the scheduler
    interrupted is long in the first and not in the second."""
    for _ in range(20):  # compile, fill caches
        fn()
    wall, cpu = np.empty(calls), np.empty(calls)
    gc.disable()
    try:
        for i in range(calls):
            c0, t0 = time.thread_time(), time.perf_counter()
            fn()
            wall[i], cpu[i] = time.perf_counter() - t0, time.thread_time() - c0
    finally:
        gc.enable()
    return wall, cpu


def _row(name: str, times: tuple[np.ndarray, np.ndarray]) -> dict[str, object]:
    wall, cpu = times
    return {"name": name, "median_ms": float(np.median(wall) * 1e3),
            "p99_ms": float(np.percentile(wall, 99) * 1e3),
            "cpu_p99_ms": float(np.percentile(cpu, 99) * 1e3), "calls": len(wall)}


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    progress("fusion, sampling and the frame's core on two scans")
    yield from measure_rows(500 if quick else 5000)


def bench_scans(t: float) -> dict[str, Scan]:
    """The frame's two scans for frame time ``t`` (see the module docstring)."""
    pitched = default_scanners()["terrain"].mount
    front_angles = np.radians(np.linspace(-90.0, 90.0, 361))
    terrain_angles = np.radians(np.linspace(-135.0, 135.0, 541))
    front_r, front_why = _front_ranges(front_angles)
    terrain_r, terrain_why = _terrain_ranges(terrain_angles, pitched.pitch_deg, pitched.z_m)
    return {
        "front": Scan("lms2xx", t - 0.03, front_angles, front_r, front_why),
        "terrain": Scan("cola-b", t - 0.05, terrain_angles, terrain_r, terrain_why),
    }


def measure_rows(calls: int) -> list[dict[str, object]]:
    cfg = FusionConfig()
    scanners = default_scanners()
    aug = NavConfig()
    grid = Grid.from_config(aug.grid)
    params = CostMapParams.from_config(aug)
    planner = Planner(grid.shape, diagonal=aug.planner.diagonal)
    first = bench_scans(0.0)
    holder: list[FusionState] = [new_fusion_state(cfg, grid)]
    frames = [0]  # every update is the next frame, 0.1 s after the one before

    def update() -> None:
        frames[0] += 1
        t = frames[0] * PERIOD_S
        # the same arrays every frame with new times (making the two Scan objects, a
        # microsecond, is measured with the update)
        scans = {name: Scan(s.source, s.host_time + t, s.angles, s.ranges, s.reasons)
                 for name, s in first.items()}
        holder[0], _ = fusion_update(
            holder[0], scans, speed_mps=SPEED_MPS, yaw_rate_rps=YAW_RATE_RPS, now_s=t,
            cfg=cfg, scanners=scanners,
        )

    rows = [_row("fusion_update (361 + 541 beams, ray clearing)", _measure(update, calls))]
    rows.append(_row("sample_grid (75 x 75)", _measure(lambda: sample_grid(holder[0], grid),
                                                        calls)))
    goal, start = (grid.rows - 1, 2), (0, grid.cols // 2)  # the goal clear of the wall

    def frame() -> None:
        update()
        classes = sample_grid(holder[0], grid)
        cm = build_cost_map(params, grid, terrain=classes, speed_mps=SPEED_MPS)
        planner.solve(cm.cost, goal, start)
        planner.last_path()

    rows.append(_row("frame core: fusion + sample + cost map + MDT", _measure(frame, calls)))
    # what the machine does to a call of the same length that does nothing but wait: on a shared
    # machine the p99s above are mostly this, other processes' time slices
    spin_s = float(np.median(_measure(frame, 100)[0]))

    def busy() -> None:
        end = time.perf_counter() + spin_s
        while time.perf_counter() < end:
            pass

    rows.append(_row("reference: busy loop as long as the frame core's median", _measure(busy,
                                                                                         calls)))
    return rows
