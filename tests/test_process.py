"""``augv run`` with ``config/augv-sim.toml`` (under an overlay naming the simulators' links) as
the vehicle runs it: a separate process against the simulated GPS (pty), LMS2xx (pty) and CoLa
scanner (TCP on 127.0.0.1), with the simulated VCU (``augv sim-vcu``, its
own process) on CAN: ``udp_multicast`` inside one private network namespace (``unshare -n``:
the multicast route never leaves this machine), or ``socketcan`` on a ``vcan0`` made in that
namespace where the kernel has CAN.

The helper below runs inside the namespace (this file, run as a script). It starts the devices,
the VCU and the process, listens to the bus, and: waits for DRIVE; reads the status socket with
gpsd's own clients (gpspipe and the Python gps module, through socat); cuts each device in turn
and times the STOP that names it; restores the device and waits for DRIVE again; then SIGTERM.
The tests assert on what it saw, and on every line the process wrote on stdout and stderr. The
run is made once per interface and shared by the tests that read it."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import os
import shlex
import shutil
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
    inner_main,
)

CUTS = [  # device, how, the reason its loss must give
    ("gps", "STALE_GPS"),
    ("lasers.front", "STALE_LASER"),
    ("lasers.terrain", "STALE_LASER"),
    ("vehicle", "STALE_VEHICLE_STATE"),
]
PERIOD_S = 0.1


_VERDICTS: dict[str, dict[str, Any] | str] = {}  # interface -> what the run saw, or why none


def _verdict(interface: str, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The run against simulated devices on ``interface``, made once (skips with the reason
    where it cannot run here)."""
    if interface not in _VERDICTS:
        _VERDICTS[interface] = _run(interface, tmp_path_factory.mktemp(f"process-{interface}"))
    got = _VERDICTS[interface]
    if isinstance(got, str):
        pytest.skip(got)
    return got


def _run(interface: str, folder: Path) -> dict[str, Any] | str:
    problem = _unshare_problem()
    if problem:
        return problem
    setup = NETNS_SETUP
    if interface == "socketcan":
        problem = _af_can_problem()
        if problem:
            return problem
        setup = f"{NETNS_SETUP} && {{ {VCAN_SETUP} || exit {VCAN_FAILED_EXIT}; }}"
    out = folder / "verdict.json"
    helper = shlex.join([sys.executable, str(Path(__file__).resolve()), "--interface", interface,
                         "--dir", str(folder), "--out", str(out)])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(["unshare", "-n", "sh", "-c", f"{setup} && exec {helper}"],
                          capture_output=True, text=True, timeout=330, cwd=ROOT, env=env)
    if interface == "socketcan" and proc.returncode == VCAN_FAILED_EXIT:
        return f"kernel cannot create vcan0: {proc.stderr.strip()}"
    assert proc.returncode == 0, proc.stderr[-4000:]
    verdict: dict[str, Any] = json.loads(out.read_text())
    verdict["folder"] = str(folder)
    return verdict


@pytest.mark.slow
@pytest.mark.parametrize("interface", ["udp_multicast", "socketcan"])
def test_the_process_against_simulated_devices(
    interface: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    v = _verdict(interface, tmp_path_factory)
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


# Where the simulated receiver stands (the helper's stationary track), and how far the estimate
# of a standalone receiver's fixes may be from it: its 10 m errors and jumps, with room.
STANDS_AT = (1.3, 103.8)
NEAR_DEG = 60.0 / 111_000.0


@pytest.mark.slow
def test_gpsd_clients_read_the_running_process(tmp_path_factory: pytest.TempPathFactory) -> None:
    g = _verdict("udp_multicast", tmp_path_factory)["gpsd"]
    if "skipped" in g:
        pytest.skip(g["skipped"])
    lines = g["gpspipe"]
    assert len(lines) == 10 and [o["class"] for o in lines[:3]] == ["VERSION", "DEVICES", "WATCH"]
    paths = [d["path"] for d in lines[1]["devices"]]
    assert paths[-1] == "augv:estimate" and paths[0].endswith("gps")  # the pty of the config
    tpvs = [o for o in lines if o["class"] == "TPV"]
    assert len(tpvs) >= 3
    for t in tpvs + g["python_gps"]:
        assert t["device"] == "augv:estimate" and t["mode"] in (2, 3), t
        assert abs(t["lat"] - STANDS_AT[0]) < NEAR_DEG and abs(t["lon"] - STANDS_AT[1]) < NEAR_DEG
    assert len(g["python_gps"]) == 5


@pytest.mark.slow
def test_the_process_ran_under_the_units_system_call_filter(
    tmp_path_factory: pytest.TempPathFactory
) -> None:
    v = _verdict("udp_multicast", tmp_path_factory)
    if v["filter"]:
        pytest.skip(v["filter"])
    # the kernel says a filter was on the process (mode 2); the run itself, every cut and the
    # shutdown are test_the_process_against_simulated_devices's, made by this same run
    assert v["seccomp"] == 2
    assert v["first_drive_s"] is not None and v["run_exit"] == 0


@pytest.mark.slow
def test_every_line_the_process_writes_is_json(tmp_path_factory: pytest.TempPathFactory) -> None:
    v = _verdict("udp_multicast", tmp_path_factory)
    folder = Path(v["folder"])
    events = []
    for name in ("run.stdout", "run.stderr"):
        for n, line in enumerate((folder / name).read_text().splitlines(), 1):
            try:
                events.append(json.loads(line))
            except ValueError:
                raise AssertionError(f"{name} line {n} is not JSON: {line!r}") from None
    kinds = {e["event"] for e in events}
    # a whole session: start, each cut device's warnings, the shutdown
    assert {"ready", "shutdown", "status_closed"} <= kinds
    assert any(e["level"] == "warning" for e in events)


SYSTEM_PYTHON = "/usr/bin/python3"
UNIT = ROOT / "systemd" / "augv.service"


def _filter_problem() -> str | None:
    """Why the process cannot run under the unit's system call filter here, or None."""
    if shutil.which("systemd-analyze") is None:
        return "systemd-analyze is not installed (Debian package systemd): no group lists"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import seccomp"], capture_output=True,
                           check=False) if Path(SYSTEM_PYTHON).exists() else None
    if probe is None or probe.returncode != 0:
        return (f"libseccomp's Python module is not installed for {SYSTEM_PYTHON} (Debian "
                "package python3-seccomp; tools/apt-deps.sh installs it)")
    return None


async def _seccomp_mode(pid: int) -> int | None:
    """The ``Seccomp:`` mode of the running process once it has started (2: a filter)."""
    for _ in range(100):
        with contextlib.suppress(OSError):
            status = Path(f"/proc/{pid}/status").read_text()
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
            if b"augv" in cmdline and b"unit_filter" not in cmdline:  # past the launcher
                return int(status.split("Seccomp:")[1].split()[0])
        await asyncio.sleep(0.1)
    return None


def _gpsd_clients(status_socket: Path) -> dict[str, Any]:
    """gpspipe and the Python gps module on the running process's status socket."""
    from tests import gpsd_clients as clients

    why = clients.missing("gpspipe", "gps", "socat")
    if why:
        return {"skipped": why}
    with clients.tcp_bridge(status_socket) as port:
        lines = clients.gpspipe(port, 10)
        reports = [r for r in clients.python_gps(port, 5) if "mode" in r]
    return {"gpspipe": lines, "python_gps": reports}


# --- the helper, run inside the namespace ------------------------------------------------------


SIM_CONFIG = ROOT / "config" / "augv-sim.toml"


def _write_config(interface: str, folder: Path) -> Path:
    """The shipped simulation configuration laid under an overlay in ``folder`` that names the
    simulators' links as augv-sim.toml does, ``sim/...``: relative to the overlay's folder, so
    where the simulators make them (and with ``socketcan``, the bus on vcan0)."""
    path = folder / f"augv-{interface}.toml"
    text = (f'base = "{SIM_CONFIG}"\n[gps.transport]\nport = "sim/gps"\n'
            '[lasers.front.lms2xx]\nport = "sim/lms2xx-front"\n')
    if interface != "udp_multicast":
        text += '[can]\ninterface = "socketcan"\nchannel = "vcan0"\n'
    path.write_text(text)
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
    # where the configuration looks for them: sim/ beside the overlay (_write_config)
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
    log = (folder / "run.stdout").open("w")
    err = (folder / "run.stderr").open("w")
    # under the unit's system call filter where it can be had (tests/unit_filter.py)
    verdict: dict[str, Any] = {"limits": limits, "cuts": [], "filter": _filter_problem()}
    launcher = [] if verdict["filter"] else [SYSTEM_PYTHON, str(ROOT / "tests" / "unit_filter.py"),
                                             str(UNIT), "--"]
    run = await asyncio.create_subprocess_exec(
        *launcher, sys.executable, "-m", "augv", "run", "--config", str(config),
        "--status-socket", str(folder / "status.sock"), stdout=log, stderr=err,
        cwd=folder, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        verdict["seccomp"] = await _seccomp_mode(run.pid)
        t0 = time.monotonic()
        # a bound on start-up (imports, warm-up), which takes a minute on a loaded machine
        first = await tap.wait(lambda m, r: m == "DRIVE", t0, 120.0)
        verdict["first_drive_s"] = None if first is None else first - t0
        verdict["startup_reasons"] = sorted({r for t, m, r, _, _ in tap.frames
                                             if first is not None and t < first and m == "STOP"})
        verdict["gpsd"] = await asyncio.to_thread(_gpsd_clients, folder / "status.sock")
        for device, reason in CUTS:
            await asyncio.sleep(1.0)  # driving for a while
            t_cut = time.monotonic()
            if device == "vehicle":
                vcu.send_signal(signal.SIGSTOP)  # the VCU goes silent
            else:
                await devices.cut(device)
            # a late frame on a loaded machine says STOP OVERRUN: a STOP, and no device's
            t_stop = await tap.wait(lambda m, r: m == "STOP" and r != "OVERRUN", t_cut, 5.0)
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
        with contextlib.closing(err):
            await end_run(run, vcu, log, listening, tap, devices)
    from tests.test_can_netns import _children

    verdict["leftover_children"] = _children()
    return verdict


def main() -> int:
    return inner_main("augv run against simulated devices", ["--interface"],
                      lambda a: _scenario(a.interface, Path(a.dir)), 260.0)


if __name__ == "__main__":
    sys.exit(main())
