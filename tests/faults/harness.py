"""Faults injected into the real ``augv run`` through its real simulated devices.

As in tests/test_process.py (whose bus tap and namespace set-up this reuses): inside one
private network namespace (``unshare -n``) the simulated GPS (pty) and scanners (an LMS2xx on a
pty, a CoLa scanner on TCP) run in this helper, the simulated VCU runs as ``augv sim-vcu``, and
``augv run --config config/augv-sim.toml`` runs unmodified. The bus is read independently:
every ``NAV_Command`` decoded with cantools on the DBC (``CanCodec``).

For each fault in turn, once the vehicle drives: the fault is injected at the device, held for
``FAULT_S``, ended; the helper notes when the input's limit passed (from what the devices sent),
the first STOP on the bus and its reason, every command while the fault lasted, and the first
DRIVE after it ended. :func:`run_faults` runs the helper and returns that verdict;
:func:`assert_fault` holds one fault's record to the rule: the STOP with its reason within two
frames past the limit, no DRIVE while the fault lasts, DRIVE again after it.

Faults (``FAULTS``):

- ``gps_frozen``: the receiver repeats its last epoch (time and position) every 100 ms; the
  limit is the last fresh epoch + ``[limits] gps_timeout_s``;
- ``gps_backwards``: its time runs backwards, 100 ms an epoch; the same limit;
- ``gps_jump``: its fixes 1 km north; the limit is the first jumped epoch;
- ``front_zero`` / ``front_largest`` / ``front_dazzle``: every beam of the LMS2xx 0 m, its
  largest range value, the dazzle code; ``terrain_zero``: every beam of the pitched CoLa
  scanner 0 (no return: it sees no ground); the limit is the first blinded scan +
  ``[scan_checks] blind_after_s``;
- ``vcu_replay``: the VCU stops (SIGSTOP) and the last 96 VCU_State frames it sent (six
  counter cycles: in sequence across every wrap) are looped onto the bus at 50 Hz; the limit is
  the stop + ``[limits] vcu_timeout_s``.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import datetime as dt
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.test_can_netns import NETNS_SETUP, _unshare_problem, inner_main  # noqa: E402
from tests.test_process import SIM_CONFIG, Tap, _write_config  # noqa: E402

PERIOD_S = 0.1
FAULT_S = 2.0  # how long each fault is held
SLACK_S = 0.05  # the bus tap's and the scheduler's share, as tests/test_process.py allows
REPLAY_FRAMES = 96  # VCU_State frames looped: six counter cycles


def run_faults(tmp_path: Path, faults: list[str], timeout_s: float = 240.0) -> dict[str, Any]:
    """Run the helper below inside ``unshare -n`` with these faults; its verdict."""
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    out = tmp_path / "verdict.json"
    helper = shlex.join([sys.executable, str(Path(__file__).resolve()), "--faults",
                         ",".join(faults), "--dir", str(tmp_path), "--out", str(out)])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(["unshare", "-n", "sh", "-c", f"{NETNS_SETUP} && exec {helper}"],
                          capture_output=True, text=True, timeout=timeout_s, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    verdict: dict[str, Any] = json.loads(out.read_text())
    assert verdict["first_drive_s"] is not None, "the vehicle never drove before the faults"
    assert [f["name"] for f in verdict["faults"]] == faults
    assert verdict["run_exit"] == 0 and verdict["leftover_children"] == []
    # no false STOP: outside the faults (from each injection to the DRIVE after it) none of the
    # reasons of inputs that lie; before the first DRIVE only STARTUP
    assert not set(verdict["stops_outside"]) & {"GPS_FROZEN", "GPS_JUMP", "LASER_BLIND"}, verdict
    assert verdict["startup_reasons"] == ["STARTUP"], verdict
    return verdict


def assert_fault(fault: dict[str, Any], reason: str) -> None:
    """The STOP naming the fault within two frames past the input's limit, nothing but that
    STOP while the fault lasts, DRIVE again once it has ended."""
    assert fault["driving_before"], fault
    assert fault["stop_reason_seen"] == reason, fault
    assert fault["stop_after_limit_s"] <= 2 * PERIOD_S + SLACK_S, fault
    assert fault["commands_during"] == [["STOP", reason]], fault
    assert fault["drive_again_after_s"] is not None, fault


# --- the helper, run inside the namespace ------------------------------------------------------


class BusTap(Tap):
    """tests/test_process.py's tap (every NAV_Command decoded, with its arrival time), which
    also keeps the newest VCU_State frames and can loop them onto the bus."""

    def __init__(self, interface: str, channel: str) -> None:
        super().__init__(interface, channel)
        self.states: collections.deque[bytes] = collections.deque(maxlen=REPLAY_FRAMES)
        self.recording = True
        self.last_state_s: float | None = None

    async def listen(self) -> None:
        while True:
            msg = await asyncio.to_thread(self.bus.recv, 0.1)
            if msg is None:
                continue
            if msg.arbitration_id == 0x180 and self.recording:
                self.states.append(bytes(msg.data))
                self.last_state_s = time.monotonic()
            if msg.arbitration_id != 0x200:
                continue
            d = self.codec.decode(0x200, bytes(msg.data))
            if d is not None:
                s = d.signals
                self.frames.append((time.monotonic(), str(s["Mode"]), str(s["StopReason"]),
                                    float(s["Speed"]), int(s["AliveCounter"])))

    async def replay(self, frames: list[bytes]) -> None:
        """``frames`` in a loop at 50 Hz on absolute deadlines, until cancelled."""
        import can

        k, start = 0, time.monotonic()
        while True:
            msg = can.Message(arbitration_id=0x180, data=frames[k % len(frames)],
                              is_extended_id=False)
            await asyncio.to_thread(self.bus.send, msg)
            k += 1
            await asyncio.sleep(max(0.0, start + 0.02 * k - time.monotonic()))


@dataclasses.dataclass
class GpsFault:
    """The simulated receiver's epochs, altered while ``mode`` is set."""

    mode: str | None = None
    last_good: Any = None  # the last epoch sent unaltered
    last_good_s: float | None = None  # when it was sent (monotonic)
    first_s: float | None = None  # when the first altered one was sent
    sent: int = 0

    def __call__(self, e: Any) -> Any:
        now = time.monotonic()
        if self.mode is None:
            self.last_good, self.last_good_s = e, now
            return e
        if self.first_s is None:
            self.first_s = now
        self.sent += 1
        good = self.last_good
        if self.mode == "frozen":  # the last epoch again: same time, same position
            return good
        if self.mode == "backwards":
            return dataclasses.replace(e, utc=good.utc - dt.timedelta(seconds=0.1 * self.sent))
        if self.mode == "jump":
            return dataclasses.replace(e, lat=e.lat + 1000.0 / 110_574.0)  # 1 km north
        raise ValueError(self.mode)


class Context:
    """What the faults act on inside the namespace."""

    def __init__(self, devices: Any, tap: BusTap, vcu: asyncio.subprocess.Process,
                 gps: GpsFault, limits: Any, scan_checks: Any) -> None:
        self.devices, self.tap, self.vcu, self.gps = devices, tap, vcu, gps
        self.limits, self.scan_checks = limits, scan_checks
        self._replay: asyncio.Task[None] | None = None
        self._saved: Any = None

    def laser_sim(self, name: str) -> Any:
        return self.devices._laser(f"lasers.{name}").sim


# each fault: (inject, end); inject returns the monotonic time the input's limit passes, as
# soon as it can be known (a coroutine that may wait for the first altered message)
Inject = Callable[[Context], Awaitable[float]]
End = Callable[[Context], Awaitable[None]]


def _gps(mode: str) -> tuple[Inject, End]:
    async def inject(ctx: Context) -> float:
        ctx.gps.first_s, ctx.gps.sent = None, 0
        ctx.gps.mode = mode
        while ctx.gps.first_s is None:
            await asyncio.sleep(0.01)
        if mode == "jump":
            return ctx.gps.first_s
        assert ctx.gps.last_good_s is not None
        return ctx.gps.last_good_s + ctx.limits.gps_timeout_s

    async def end(ctx: Context) -> None:
        ctx.gps.mode = None

    return inject, end


def _blind(laser: str, what: str) -> tuple[Inject, End]:
    from augv.core.protocols import lms2xx as L

    async def inject(ctx: Context) -> float:
        sim = ctx.laser_sim(laser)
        seen: list[float] = []
        ctx._saved = sim.ranges_fn
        original = sim.ranges_fn

        def blinded(angles: np.ndarray) -> np.ndarray:
            if not seen:
                seen.append(time.monotonic())
            return np.zeros(angles.shape) if what == "zero" and laser == "terrain" else (
                original(angles))

        if laser == "front":
            mode, unit = sim.config[L.CONFIG_MODE_INDEX], sim.config[L.CONFIG_UNIT_INDEX]
            bits = L.range_bits(mode)
            largest = L.max_range_m(unit, mode)
            assert bits is not None and largest is not None
            scale = 0.001 if unit == L.Unit.MM else 0.01
            sim.raw_value = {"zero": 0, "largest": round(largest / scale),
                             "dazzle": (1 << bits) - 2}[what]
        sim.ranges_fn = blinded
        while not seen:
            await asyncio.sleep(0.005)
        return seen[0] + ctx.scan_checks.blind_after_s

    async def end(ctx: Context) -> None:
        sim = ctx.laser_sim(laser)
        sim.ranges_fn = ctx._saved
        if laser == "front":
            sim.raw_value = None

    return inject, end


async def _replay_inject(ctx: Context) -> float:
    ctx.vcu.send_signal(signal.SIGSTOP)  # the VCU falls silent; its last frames come back
    stopped = time.monotonic()
    ctx.tap.recording = False
    await asyncio.sleep(0.03)  # what was on its way has arrived
    frames = list(ctx.tap.states)
    assert len(frames) == REPLAY_FRAMES, len(frames)
    ctx._replay = asyncio.create_task(ctx.tap.replay(frames))
    last = ctx.tap.last_state_s or stopped
    return min(last, stopped) + ctx.limits.vcu_timeout_s


async def _replay_end(ctx: Context) -> None:
    if ctx._replay is not None:
        ctx._replay.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await ctx._replay
    ctx.vcu.send_signal(signal.SIGCONT)
    ctx.tap.recording = True


FAULTS: dict[str, tuple[Inject, End]] = {
    "gps_frozen": _gps("frozen"),
    "gps_backwards": _gps("backwards"),
    "gps_jump": _gps("jump"),
    "front_zero": _blind("front", "zero"),
    "front_largest": _blind("front", "largest"),
    "front_dazzle": _blind("front", "dazzle"),
    "terrain_zero": _blind("terrain", "zero"),
    "vcu_replay": (_replay_inject, _replay_end),
}


async def _scenario(names: list[str], folder: Path) -> dict[str, Any]:
    from augv.app.config import load_config
    from augv.app.sim.devices import SIM_COLA_PORT, open_ground_devices
    from drivers.sim.gps import GpsNoiseConfig, GpsSimConfig, stationary
    from tests.driver_helpers import end_run
    from tests.test_can_netns import _children

    cfg = load_config(SIM_CONFIG)
    gps = GpsFault()
    devices = open_ground_devices(folder / "sim", stationary(1.3, 103.8), SIM_COLA_PORT)
    # the receiver's own wander, but none of its random jumps and outages: only the fault
    devices.gps_cfg = GpsSimConfig(noise=GpsNoiseConfig(jump_rate_hz=0.0, outage_rate_hz=0.0))
    devices.epoch_filter = gps
    await devices.start()
    tap = BusTap(cfg.can.interface, cfg.can.channel)
    listening = asyncio.create_task(tap.listen())
    vcu = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "sim-vcu", "--interface", cfg.can.interface, "--channel",
        cfg.can.channel, "--duration", "200", stdout=asyncio.subprocess.DEVNULL, cwd=ROOT)
    log = (folder / "run.log").open("w")
    # the simulators' links named relative to an overlay beside them (a configuration's
    # relative paths are relative to its own file)
    config = _write_config("udp_multicast", folder)
    run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "run", "--config", str(config),
        "--status-socket", str(folder / "status.sock"), stdout=log, stderr=subprocess.STDOUT,
        cwd=folder, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    ctx = Context(devices, tap, vcu, gps, cfg.nav.limits, cfg.nav.scan_checks)
    verdict: dict[str, Any] = {"faults": []}
    try:
        t0 = time.monotonic()
        first = await tap.wait(lambda m, r: m == "DRIVE", t0, 90.0)
        verdict["first_drive_s"] = None if first is None else first - t0
        verdict["startup_reasons"] = sorted({r for t, m, r, _, _ in tap.frames
                                             if first is not None and t < first and m == "STOP"})
        windows: list[tuple[float, float]] = []
        for name in names if first is not None else []:
            inject, end = FAULTS[name]
            await asyncio.sleep(1.0)
            driving = await tap.wait(lambda m, r: m == "DRIVE", time.monotonic(), 20.0)
            t_inject = time.monotonic()
            limit_at = await inject(ctx)
            await asyncio.sleep(max(0.0, t_inject + FAULT_S - time.monotonic()))
            t_end = time.monotonic()
            await end(ctx)
            t_back = await tap.wait(lambda m, r: m == "DRIVE", t_end, 30.0)
            windows.append((t_inject, t_back if t_back is not None else time.monotonic()))
            # a late frame on a loaded machine says STOP OVERRUN: a STOP, and no input's
            stops = [(t, r) for t, m, r, _, _ in tap.frames
                     if t >= t_inject and m == "STOP" and r != "OVERRUN"]
            t_stop, seen = stops[0] if stops and stops[0][0] <= t_end else (None, None)
            during = sorted({(m, r) for t, m, r, _, _ in tap.frames
                             if t_stop is not None and t_stop <= t < t_end
                             and (m, r) != ("STOP", "OVERRUN")})
            verdict["faults"].append({
                "name": name, "driving_before": driving is not None,
                "stop_reason_seen": seen,
                "stop_after_limit_s": None if t_stop is None else t_stop - limit_at,
                "commands_during": [list(p) for p in during],
                "drive_again_after_s": None if t_back is None else t_back - t_end,
            })
        end_s = time.monotonic()
        verdict["stops_outside"] = sorted({
            r for t, m, r, _, _ in tap.frames
            if m == "STOP" and first is not None and first < t < end_s
            and not any(a <= t <= b for a, b in windows)})
        run.send_signal(signal.SIGTERM)
        verdict["run_exit"] = await asyncio.wait_for(run.wait(), 30.0)
    finally:
        await end_run(run, vcu, log, listening, tap, devices)
    verdict["leftover_children"] = _children()
    return verdict


def main() -> int:
    return inner_main("faults into augv run", ["--faults"],
                      lambda a: _scenario(a.faults.split(","), Path(a.dir)), 220.0)


if __name__ == "__main__":
    sys.exit(main())
