"""The machinery of the tests of the process's own faults (bus conflict, instance lock,
signals, late frames, a failing disk, internal errors; the inputs' faults have theirs in
``tests/faults/harness.py``): the real ``augv run`` against its real devices, the bus heard
independently of the process's codec.

As in ``tests/test_process.py``: each test spawns a private network namespace (``unshare -n``:
the ``udp_multicast`` route never leaves this machine; with ``socketcan`` a ``vcan0`` made there
where the kernel has CAN) and runs this file inside it as a script, which imports the test's
module and runs its ``scenario(h)`` with a :class:`Harness`: the simulated GPS, LMS2xx and CoLa
scanner, ``augv sim-vcu``, a bus :class:`Tap`, and ``augv run`` started through
``tests/faults/launch.py`` (the faults that need a bug to happen are triggered there by a file).
The scenario returns a JSON verdict; the test asserts on it.

The tap decodes every frame with cantools on ``config/augv.dbc`` and checks its CRC with its own
CRC-8 (SAE J1850, as docs/can.md gives it), not with the process's codec: a codec bug cannot
hide itself. Verdicts count frames, not seconds ("within two frames"): a loaded machine slows
the process and the tap alike.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import itertools
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.test_can_netns import (  # noqa: E402
    NETNS_SETUP,
    VCAN_FAILED_EXIT,
    VCAN_SETUP,
    _af_can_problem,
    _unshare_problem,
    inner_main,
)

DBC = ROOT / "config" / "augv.dbc"
SIM_CONFIG = ROOT / "config" / "augv-sim.toml"
LAUNCH = Path(__file__).resolve().parent / "launch.py"
PERIOD_S = 0.1
COMMAND_ID, DIAG_ID, STATUS_ID = 0x200, 0x301, 0x300
DATA_IDS = {COMMAND_ID: 0x1200, STATUS_ID: 0x1300, DIAG_ID: 0x1301}  # docs/can.md's defaults


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF), written here from docs/can.md."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def crc_ok(frame_id: int, data: bytes) -> bool:
    did = DATA_IDS[frame_id]
    return len(data) == 8 and data[0] == crc8_j1850(bytes((did & 0xFF, did >> 8)) + data[1:])


def protect(frame_id: int, data: bytearray) -> bytes:
    did = DATA_IDS[frame_id]
    data[0] = crc8_j1850(bytes((did & 0xFF, did >> 8)) + bytes(data[1:]))
    return bytes(data)


# --- the test side ---------------------------------------------------------------------------


def run_in_netns(module: str, tmp_path: Path, interface: str = "udp_multicast",
                 timeout_s: float = 400.0) -> dict[str, Any]:
    """Run ``module``'s ``scenario`` inside a private network namespace; its verdict. Skips
    (with the reason) where the namespace or the kernel's CAN is not available."""
    import pytest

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
    helper = shlex.join([sys.executable, str(Path(__file__).resolve()), "--module", module,
                         "--interface", interface, "--dir", str(tmp_path), "--out", str(out)])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # a session of its own: on a timeout the whole tree goes (augv run, the VCU, the helper),
    # not only the namespace's first process
    with subprocess.Popen(["unshare", "-n", "sh", "-c", f"{setup} && exec {helper}"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                          env=env, start_new_session=True) as popen:
        try:
            stdout, stderr = popen.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(popen.pid, signal.SIGKILL)
            popen.communicate()
            raise
    proc = subprocess.CompletedProcess(popen.args, popen.returncode, stdout, stderr)
    if interface == "socketcan" and proc.returncode == VCAN_FAILED_EXIT:
        pytest.skip(f"kernel cannot create vcan0: {proc.stderr.strip()}")
    assert proc.returncode == 0, proc.stderr[-6000:]
    return json.loads(out.read_text())  # type: ignore[no-any-return]


# --- inside the namespace --------------------------------------------------------------------


@dataclass
class Frame:
    t: float
    frame_id: int
    data: bytes
    signals: dict[str, Any]
    crc_ok: bool
    injected: bool  # sent by the test, not by the process

    @property
    def mode(self) -> str:
        return str(self.signals.get("Mode"))

    @property
    def reason(self) -> str:
        return str(self.signals.get("StopReason"))


class Tap:
    """Every frame on the bus, decoded with cantools on the DBC; the frames the test itself
    sends are marked ``injected`` (by their bytes)."""

    def __init__(self, interface: str, channel: str) -> None:
        import can
        import cantools

        kwargs: dict[str, Any] = {"interface": interface, "channel": channel}
        if interface == "udp_multicast":
            kwargs.update(port=43113, fd=False)
        self.kwargs = kwargs
        self.bus = can.Bus(**kwargs)
        self.db = cantools.database.load_file(str(DBC))
        self.frames: list[Frame] = []
        self.injected: set[bytes] = set()

    async def listen(self) -> None:
        while True:
            msg = await asyncio.to_thread(self.bus.recv, 0.1)
            if msg is None or msg.is_error_frame:
                continue
            data = bytes(msg.data)
            if msg.arbitration_id not in (COMMAND_ID, DIAG_ID, STATUS_ID):
                continue
            try:
                signals = self.db.decode_message(msg.arbitration_id, data, decode_choices=True)
            except Exception:
                signals = {}
            self.frames.append(Frame(time.monotonic(), msg.arbitration_id, data,
                                     {k: (v if isinstance(v, int | float) else str(v))
                                      for k, v in signals.items()},
                                     crc_ok(msg.arbitration_id, data),
                                     msg.arbitration_id == COMMAND_ID and data in self.injected))

    def commands(self, after: float = 0.0) -> list[Frame]:
        """The process's NAV_Command frames (not the test's) after ``after``."""
        return [f for f in self.frames
                if f.frame_id == COMMAND_ID and not f.injected and f.t >= after]

    def diags(self, after: float = 0.0) -> list[Frame]:
        return [f for f in self.frames if f.frame_id == DIAG_ID and f.t >= after]

    async def wait(self, pred: Callable[[Frame], bool], after: float, timeout_s: float,
                   kind: int = COMMAND_ID) -> Frame | None:
        end = time.monotonic() + timeout_s
        seen = 0
        while time.monotonic() < end:
            frames = self.frames
            for f in frames[seen:]:
                if f.t >= after and f.frame_id == kind and not f.injected and pred(f):
                    return f
            seen = len(frames)
            await asyncio.sleep(0.02)
        return None

    def close(self) -> None:
        self.bus.shutdown()


def frames_until(frames: list[Frame], pred: Callable[[Frame], bool]) -> int | None:
    """How many frames came before the first one for which ``pred`` holds (0: the first one);
    None if none does."""
    return next((i for i, f in enumerate(frames) if pred(f)), None)


def counters_advance(frames: list[Frame]) -> bool:
    """The alive counter advanced by one from each frame to the next."""
    counts = [int(f.signals.get("AliveCounter", -1)) for f in frames]
    return all((b - a) % 16 == 1 for a, b in itertools.pairwise(counts))


@dataclass
class AugvRun:
    """One ``augv run`` (through ``launch.py``), its log and its status socket."""

    proc: asyncio.subprocess.Process
    log_path: Path
    socket: Path
    faults: Path  # where a trigger file fires a fault (launch.py)
    log_file: Any = field(repr=False, default=None)

    def trigger(self, fault: str) -> None:
        (self.faults / fault).touch()

    def events(self) -> list[dict[str, Any]]:
        out = []
        for line in self.log_path.read_text(errors="replace").splitlines():
            with contextlib.suppress(ValueError):
                out.append(json.loads(line))
        return out

    def poll(self) -> dict[str, Any] | None:
        """The latest FRAME from the status socket."""
        from augv.app.vehicle.status.client import StatusClient

        client = StatusClient(self.socket)
        try:
            client.connect()
            got = client.request("?POLL;", "POLL")
        finally:
            client.close()
        return got.get("frame")  # type: ignore[no-any-return]

    async def apoll(self) -> dict[str, Any] | None:
        return await asyncio.to_thread(self.poll)

    async def wait_event(self, event: str, timeout_s: float) -> dict[str, Any] | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for e in self.events():
                if e.get("event") == event:
                    return e
            if self.proc.returncode is not None:
                return None
            await asyncio.sleep(0.05)
        return None


class Harness:
    """The devices, the VCU, the tap; ``augv_run`` starts the process under test."""

    def __init__(self, interface: str, folder: Path) -> None:
        self.interface = interface
        self.folder = folder
        self.config = self._write_config()
        from augv.app.config import load_config

        self.cfg = load_config(self.config)
        self.channel = self.cfg.can.channel
        self.tap = Tap(interface, self.channel)
        self.devices: Any = None
        self.vcu: asyncio.subprocess.Process | None = None
        self.runs: list[AugvRun] = []
        self._tasks: list[asyncio.Task[Any]] = []

    def _write_config(self, extra: str = "") -> Path:
        # the simulators' links named as augv-sim.toml does, sim/...: relative to this file's
        # folder, where the simulators make them
        path = self.folder / "augv-test.toml"
        text = (f'base = "{SIM_CONFIG}"\n[gps.transport]\nport = "sim/gps"\n'
                '[lasers.front.lms2xx]\nport = "sim/lms2xx-front"\n')
        if self.interface == "socketcan":
            text += '[can]\ninterface = "socketcan"\nchannel = "vcan0"\n'
        path.write_text(text + extra)
        return path

    def config_with(self, name: str, text: str) -> Path:
        """A configuration laid over the test's one."""
        path = self.folder / name
        path.write_text(f'base = "{self.config}"\n{text}')
        return path

    async def start(self, devices: bool = True, vcu: bool = True) -> None:
        self._tasks.append(asyncio.create_task(self.tap.listen()))
        if devices:
            from augv.app.sim.devices import SIM_COLA_PORT, open_ground_devices
            from drivers.sim.gps import stationary

            self.devices = open_ground_devices(self.folder / "sim", stationary(1.3, 103.8),
                                               SIM_COLA_PORT)
            await self.devices.start()
        if vcu:
            self.vcu = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "augv", "sim-vcu", "--interface", self.interface,
                "--channel", self.channel, "--duration", "400",
                stdout=asyncio.subprocess.DEVNULL, cwd=ROOT)

    async def augv_run(self, name: str = "run", *args: str, config: Path | None = None,
                       env: dict[str, str] | None = None, socket: Path | None = None) -> AugvRun:
        faults = self.folder / f"{name}-faults"
        faults.mkdir(exist_ok=True)
        runtime = self.folder / "runtime"
        runtime.mkdir(exist_ok=True)
        log_path = self.folder / f"{name}.log"
        log_file = log_path.open("w")
        sock = socket or self.folder / f"{name}.sock"
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(LAUNCH), "run", "--config", str(config or self.config),
            "--status-socket", str(sock), *args, stdout=log_file, stderr=subprocess.STDOUT,
            cwd=self.folder,
            env=dict(os.environ, PYTHONPATH=str(ROOT), AUGV_FAULT_DIR=str(faults),
                     RUNTIME_DIRECTORY=str(runtime), **(env or {})))
        run = AugvRun(proc, log_path, sock, faults, log_file)
        self.runs.append(run)
        return run

    async def first_drive(self, run: AugvRun, timeout_s: float = 90.0) -> Frame | None:
        return await self.tap.wait(lambda f: f.mode == "DRIVE", 0.0, timeout_s)

    async def stop_run(self, run: AugvRun, sig: int = signal.SIGTERM,
                       timeout_s: float = 30.0) -> int | None:
        if run.proc.returncode is None:
            run.proc.send_signal(sig)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(run.proc.wait(), timeout_s)
        return run.proc.returncode

    async def close(self) -> None:
        from tests.driver_helpers import end_processes

        await end_processes(*(r.proc for r in self.runs), *([self.vcu] if self.vcu else []))
        for r in self.runs:
            if r.log_file is not None:
                r.log_file.close()
        for t in self._tasks:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t
        self.tap.close()
        if self.devices is not None:
            await self.devices.stop()


async def _main(module: str, interface: str, folder: Path) -> dict[str, Any]:
    scenario: Callable[[Harness], Awaitable[dict[str, Any]]] = importlib.import_module(
        module).scenario
    h = Harness(interface, folder)
    try:
        verdict = await scenario(h)
    finally:
        await h.close()
    from tests.test_can_netns import _children

    verdict["leftover_children"] = _children()
    return verdict


def main() -> int:
    return inner_main("a fault scenario against augv run", ["--module", "--interface"],
                      lambda a: _main(a.module, a.interface, Path(a.dir)), 380.0)


if __name__ == "__main__":
    sys.exit(main())
