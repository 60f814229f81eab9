"""``augv run --config config/augv-sim.toml`` as the vehicle runs it: a separate process
against the simulated GPS (pty), LMS2xx (pty) and CoLa scanner (TCP on 127.0.0.1), with
the simulated VCU (``augv sim-vcu``, its
own process) on CAN: ``udp_multicast`` inside one private network namespace (``unshare -n``:
the multicast route never leaves this machine), or ``socketcan`` on a ``vcan0`` made in that
namespace where the kernel has CAN.

The helper below runs inside the namespace (this file, run as a script). It starts the devices,
the VCU and the process, listens to the bus, and: waits for DRIVE; cuts each device in turn and
times the STOP that names it; restores the device and waits for DRIVE again; then SIGTERM. The
test asserts on what it saw."""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.driver_helpers import end_run  # noqa: E402
from tests.test_can_netns import (  # noqa: E402
    NETNS_SETUP,
    VCAN_FAILED_EXIT,
    VCAN_SETUP,
    _af_can_problem,
    _unshare_problem,
)

CUTS = [  # device, how, the reason its loss must give
    ("gps", "STALE_GPS"),
    ("lasers.front", "STALE_LASER"),
    ("lasers.terrain", "STALE_LASER"),
    ("vehicle", "STALE_VEHICLE_STATE"),
]
PERIOD_S = 0.1


@pytest.mark.slow
@pytest.mark.parametrize("interface", ["udp_multicast", "socketcan"])
def test_the_process_against_simulated_devices(interface: str, tmp_path: Path) -> None:
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    setup = NETNS_SETUP
    if interface == "socketcan":
        problem = _af_can_problem()
        if problem:
            pytest.skip(problem)
        setup = f"{NETNS_SETUP} && {{ {VCAN_SETUP} || exit {VCAN_FAILED_EXIT}; }}"
    out = tmp_path / "verdict.json"
    helper = shlex.join([sys.executable, str(Path(__file__).resolve()), "--interface", interface,
                         "--dir", str(tmp_path), "--out", str(out)])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(["unshare", "-n", "sh", "-c", f"{setup} && exec {helper}"],
                          capture_output=True, text=True, timeout=240, cwd=ROOT, env=env)
    if interface == "socketcan" and proc.returncode == VCAN_FAILED_EXIT:
        pytest.skip(f"kernel cannot create vcan0: {proc.stderr.strip()}")
    assert proc.returncode == 0, proc.stderr[-4000:]
    v = json.loads(out.read_text())
    limits = v["limits"]
    # it drives toward its waypoint once every input is there
    assert v["first_drive_s"] is not None and v["startup_reasons"] == ["STARTUP"]
    for cut in v["cuts"]:
        device, reason = cut["device"], cut["reason"]
        limit = limits[device]
        # the STOP names the lost device, within two frames of its age passing its limit
        assert cut["stop_reason_seen"] == reason, cut
        assert cut["stop_after_s"] <= limit + 2 * PERIOD_S + 0.05, cut
        assert cut["drive_again_after_s"] is not None, cut  # and driving resumes
    # SIGTERM: the last frame on the bus is a STOP saying SHUTDOWN; exit status 0
    assert v["last_frame"] == ["STOP", "SHUTDOWN"] and v["run_exit"] == 0
    assert v["counter_ok"], "NAV_Command's alive counter advanced by one every frame"
    assert v["leftover_children"] == []


# --- the helper, run inside the namespace ------------------------------------------------------


SIM_CONFIG = ROOT / "config" / "augv-sim.toml"


def _write_config(interface: str, folder: Path) -> Path:
    """The shipped simulation configuration as it is (udp_multicast), or laid under an overlay
    that puts the bus on vcan0."""
    if interface == "udp_multicast":
        return SIM_CONFIG
    path = folder / "augv-vcan.toml"
    path.write_text(f'base = "{SIM_CONFIG}"\n[can]\ninterface = "socketcan"\nchannel = "vcan0"\n')
    return path


class Tap:
    """Every NAV_Command on the bus, decoded, with its arrival time."""

    def __init__(self, interface: str, channel: str) -> None:
        import can

        from augv.core.protocols.can import CanCodec

        kwargs: dict[str, Any] = {"interface": interface, "channel": channel}
        if interface == "udp_multicast":
            kwargs.update(port=43113, fd=False)
        self.bus = can.Bus(**kwargs)
        self.codec = CanCodec()
        self.frames: list[tuple[float, str, str, float, int]] = []

    async def listen(self) -> None:
        while True:
            msg = await asyncio.to_thread(self.bus.recv, 0.1)
            if msg is None or msg.arbitration_id != 0x200:
                continue
            d = self.codec.decode(0x200, bytes(msg.data))
            if d is not None:
                s = d.signals
                self.frames.append((time.monotonic(), str(s["Mode"]), str(s["StopReason"]),
                                    float(s["Speed"]), int(s["AliveCounter"])))

    async def wait(self, pred: Any, after: float, timeout_s: float) -> float | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for t, mode, reason, _, _ in self.frames:
                if t >= after and pred(mode, reason):
                    return t
            await asyncio.sleep(0.02)
        return None


async def _scenario(interface: str, folder: Path) -> dict[str, Any]:
    from augv.app.config import load_config
    from augv.app.sim.devices import SIM_COLA_PORT, open_ground_devices
    from drivers.sim.gps import stationary

    config = _write_config(interface, folder)
    cfg = load_config(config)
    channel = cfg.can.channel
    # where the simulation configuration looks for them, relative to the process's folder
    devices = open_ground_devices(folder / "sim", stationary(1.3, 103.8), SIM_COLA_PORT)
    await devices.start()
    lim = cfg.nav.limits
    limits = {"gps": lim.gps_timeout_s, "lasers.front": lim.laser_timeout_s,
              "lasers.terrain": lim.laser_timeout_s, "vehicle": lim.vcu_timeout_s}
    tap = Tap(interface, channel)
    listening = asyncio.create_task(tap.listen())
    vcu = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "sim-vcu", "--interface", interface, "--channel", channel,
        "--duration", "200", stdout=asyncio.subprocess.DEVNULL, cwd=ROOT)
    log = (folder / "run.log").open("w")
    run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "run", "--config", str(config),
        "--status-socket", str(folder / "status.sock"), stdout=log, stderr=subprocess.STDOUT,
        cwd=folder, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    verdict: dict[str, Any] = {"limits": limits, "cuts": []}
    try:
        t0 = time.monotonic()
        first = await tap.wait(lambda m, r: m == "DRIVE", t0, 60.0)
        verdict["first_drive_s"] = None if first is None else first - t0
        verdict["startup_reasons"] = sorted({r for t, m, r, _, _ in tap.frames
                                             if first is not None and t < first and m == "STOP"})
        for device, reason in CUTS:
            await asyncio.sleep(1.0)  # driving for a while
            t_cut = time.monotonic()
            if device == "vehicle":
                vcu.send_signal(signal.SIGSTOP)  # the VCU goes silent
            else:
                await devices.cut(device)
            t_stop = await tap.wait(lambda m, r: m == "STOP", t_cut, 5.0)
            seen = next((r for t, m, r, _, _ in tap.frames if t == t_stop), None)
            await asyncio.sleep(1.0)
            if device == "vehicle":
                vcu.send_signal(signal.SIGCONT)
            else:
                await devices.restore(device)
            t_back = time.monotonic()
            t_drive = await tap.wait(lambda m, r: m == "DRIVE", t_back, 30.0)
            verdict["cuts"].append({
                "device": device, "reason": reason, "stop_reason_seen": seen,
                "stop_after_s": None if t_stop is None else t_stop - t_cut,
                "drive_again_after_s": None if t_drive is None else t_drive - t_back,
            })
        n_before = len(tap.frames)
        run.send_signal(signal.SIGTERM)
        verdict["run_exit"] = await asyncio.wait_for(run.wait(), 30.0)
        await asyncio.sleep(0.3)
        last = tap.frames[-1] if len(tap.frames) > n_before else None
        verdict["last_frame"] = None if last is None else [last[1], last[2]]
        counters = [f[4] for f in tap.frames]
        verdict["counter_ok"] = all(
            (b - a) % 16 == 1 for a, b in itertools.pairwise(counters)
        )
    finally:
        await end_run(run, vcu, log, listening, tap, devices)
    from tests.test_can_netns import _children

    verdict["leftover_children"] = _children()
    return verdict


def main() -> int:
    p = argparse.ArgumentParser(description="augv run against simulated devices (in unshare -n)")
    p.add_argument("--interface", required=True)
    p.add_argument("--dir", required=True)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    from augv.app import log

    log.configure(sys.stderr)
    verdict = asyncio.run(asyncio.wait_for(_scenario(args.interface, Path(args.dir)), 200.0))
    Path(args.out).write_text(json.dumps(verdict))
    return 0


if __name__ == "__main__":
    sys.exit(main())
