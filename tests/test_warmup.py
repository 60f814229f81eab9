"""After the start-up warm-up, no frame compiles a Numba kernel or loads one from the cache:
READY means ready."""

from __future__ import annotations

import importlib
from pathlib import Path

from augv.core.frame import warm_up
from tests.frame_world import VEHICLE, Loop
from tests.fusion_world import Box, Trench, World

EAST = [(0.0, 0.0), (60.0, 0.0), (120.0, 0.0)]
ROOT = Path(__file__).resolve().parents[1]
MODULES = ("costmap", "estimator", "fusion", "guidance", "mdt", "mounts", "odometry", "planner",
           "frame", "safety", "seen")


def _overloads() -> dict[str, int]:
    """How many typed versions each Numba kernel of the frame's modules holds: one more means a
    compilation or a load from the cache happened."""
    out: dict[str, int] = {}
    for name in MODULES:
        module = importlib.import_module(f"augv.core.{name}")
        for attr, value in vars(module).items():
            if hasattr(value, "overloads") and hasattr(value, "py_func"):
                out[f"{name}.{attr}"] = len(value.overloads)
    return out


def _loop() -> Loop:
    return Loop(
        World(boxes=[Box(30.0, 31.0, -2.0, 2.0, 1.5)],
              trenches=[Trench(15.0, 15.8, -20.0, 20.0, 1.0), Trench(45.0, 47.4, -3.0, 3.0, 1.0)]),
        route=EAST,
    )


def test_no_frame_compiles_after_the_warm_up() -> None:
    loop = _loop()
    warm_up(VEHICLE, loop.state.tracker.route if loop.state.tracker else None)
    before = _overloads()
    assert sum(before.values()) > 10  # the kernels are found
    loop.run(250)  # an obstacle to go round, a trench to cross, one to avoid
    after = _overloads()
    grew = {k: (before[k], v) for k, v in after.items() if v != before.get(k, 0)}
    assert grew == {}, f"kernels first run inside a frame: {grew}"
    assert loop.truth.x > 35.0  # past the obstacle


def test_no_frame_compiles_on_decoded_device_bytes() -> None:
    """The scans the drivers' decoders hand over (read-only arrays among them) and the fixes
    of the NMEA decoder take the warmed-up signatures too: the simulated mission, whose inputs
    are the devices' real bytes decoded, compiles nothing after the warm-up."""
    from augv.app.sim.setup import configure
    from augv.world.fast import FastRun
    from augv.world.scenario import load_scenario

    scenario = load_scenario("paper-fig8")
    cfg, devices = configure(scenario, str(ROOT / "config" / "augv-sim.toml"))
    run = FastRun(scenario, cfg.nav, devices, 1)
    warm_up(run.cfg, run.route)
    before = _overloads()
    log = run.run()
    grew = {k: (before[k], v) for k, v in _overloads().items() if v != before.get(k, 0)}
    assert grew == {}, f"kernels first run inside a frame: {grew}"
    assert log.frames, "the mission ran frames"
