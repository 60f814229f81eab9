"""``augv bench sim``: the simulated world's cost.

- **Ray casts**: one 361-beam cast of the front LMS2xx and one 541-beam cast of the pitched
  CoLa scanner from the vehicle on the loop-1km world, on the north side among its obstacles
  (median and 99th percentile in microseconds, and the pair's share of the frame step's median
  measured in the same runs);
- **fast mode against real time**: ``augv sim --fast`` on loop-1km (the first 60 simulated
  seconds, 20 with ``--quick``), simulated seconds per wall-clock second and per second of this
  process's CPU time, median over three runs (one with ``--quick``); the frame step's own median
  is reported beside it, since it is most of the work.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Iterator

import numpy as np

from augv.app import log as log_setup
from augv.app.benchmarks import Progress, silent
from augv.app.sim.setup import configure
from augv.world.fast import FastRun, laser_models
from augv.world.plant import VehicleState
from augv.world.scenario import load_scenario
from augv.world.world import World

TARGET = "sim"
SCENARIO = "loop-1km"


def cast_rows(calls: int) -> list[dict[str, object]]:
    sc = load_scenario(SCENARIO)
    cfg, devices = configure(sc)
    world = World(sc, laser_models(cfg.nav, devices), cfg.nav.vehicle, devices.vcu.wheelbase_m)
    # heading west along the north side, the block, the trees and a ditch in range
    world.apply_vehicle(VehicleState(130.0, 160.0, math.pi), 1.0)
    front = np.deg2rad(np.linspace(-90.0, 90.0, 361))
    terrain = np.deg2rad(np.linspace(-135.0, 135.0, 541))
    for _ in range(20):  # compile or load the kernel
        world.ranges("front", front, 1.0)
        world.ranges("terrain", terrain, 1.0)
    took = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        a = world.ranges("front", front, 1.0)
        b = world.ranges("terrain", terrain, 1.0)
        took[i] = time.perf_counter() - t0
    assert np.isfinite(a).any() and np.isfinite(b).any()
    return [{
        "name": "ray cast: 361-beam front + 541-beam terrain (loop-1km)",
        "median_us": float(np.median(took) * 1e6),
        "p99_us": float(np.percentile(took, 99) * 1e6),
        "calls": calls,
    }]


def speed_rows(runs: int, seconds: float, progress: Progress) -> list[dict[str, object]]:
    log_setup.configure(level=logging.WARNING)  # as augv sim runs: the info events off
    full = load_scenario(SCENARIO)
    sc = dataclasses.replace(full, spec=dataclasses.replace(full.spec, time_limit_s=seconds))
    cfg, devices = configure(sc)
    warm = dataclasses.replace(full, spec=dataclasses.replace(full.spec, time_limit_s=2.0))
    FastRun(warm, cfg.nav, devices).run()  # every kernel compiled or loaded before the clock runs
    walls, cpus, steps = [], [], []
    simulated = 0.0
    for k in range(runs):
        progress(f"fast mode, run {k + 1} of {runs}: {seconds:.0f} simulated s of {SCENARIO}")
        c0, t0 = time.process_time(), time.perf_counter()
        log = FastRun(sc, cfg.nav, devices).run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        simulated = log.frames[-1].t_s
        steps.append(float(np.median([f.step_s for f in log.frames])))
    wall, cpu, step = float(np.median(walls)), float(np.median(cpus)), float(np.median(steps))
    return [{
        "name": f"fast mode ({SCENARIO}, every device's bytes, 10 Hz frames)",
        "simulated_s": simulated,
        "per_wall_s": simulated / wall,
        "per_cpu_s": simulated / cpu,
        "frame_step_median_ms": step * 1e3,
        "frame_step_share": round(step * simulated * 10 / wall, 3),
        "runs": runs,
    }]


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    progress("ray casts of both scanners")
    yield from cast_rows(200 if quick else 2000)
    yield from speed_rows(1 if quick else 3, 20.0 if quick else 60.0, progress)
