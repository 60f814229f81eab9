"""sd_notify: READY=1 only after the warm-up, WATCHDOG=1 from the frame loop while it runs and
none once it is stuck, and sends that never block."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
import uuid
from pathlib import Path

import can
import cantools
import pytest

from augv.app.config import config_from_table
from augv.app.vehicle import process as process_module
from augv.app.vehicle.notify import Notifier, watchdog_period_s
from augv.app.vehicle.process import Process
from augv.core.resources import shipped_path


class BusListener:
    """Every NAV_Command on a virtual CAN channel, stamped on arrival by a thread and decoded with
    cantools from the DBC itself (not the process's codec)."""

    def __init__(self, channel: str) -> None:
        self.db = cantools.database.load_file(str(shipped_path("augv.dbc")))
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.commands: list[tuple[float, str, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        cmd = self.db.get_message_by_name("NAV_Command")
        while not self._stop.is_set():
            msg = self.bus.recv(0.1)
            if msg is not None and msg.arbitration_id == cmd.frame_id:
                sig = cmd.decode(msg.data)
                self.commands.append((time.monotonic(), str(sig["Mode"]), str(sig["StopReason"])))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.bus.shutdown()


class Receiver:
    """A notify socket, read by a thread (the process's loop may be stuck)."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            for line in data.decode().splitlines():
                self.messages.append((time.monotonic(), line))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def test_path_and_abstract_addresses_and_no_socket(tmp_path: Path) -> None:
    rx = Receiver(tmp_path / "notify")
    try:
        n = Notifier(str(tmp_path / "notify"))
        assert n.enabled and n.ready("up") and n.watchdog() and n.stopping()
        time.sleep(0.3)
        assert [m for _, m in rx.messages] == ["READY=1", "STATUS=up", "WATCHDOG=1", "STOPPING=1"]
    finally:
        rx.close()
    name = f"augv-test-{uuid.uuid4().hex}"
    abstract = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    abstract.bind("\0" + name)
    try:
        assert Notifier("@" + name).watchdog()
        assert abstract.recv(100) == b"WATCHDOG=1"
    finally:
        abstract.close()
    assert not Notifier("").enabled and not Notifier("").watchdog()  # not under systemd


def test_a_full_queue_drops_instead_of_blocking(tmp_path: Path) -> None:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
    sock.bind(str(tmp_path / "full"))  # nobody reads it
    try:
        n = Notifier(str(tmp_path / "full"))
        t0 = time.monotonic()
        results = [n.watchdog() for _ in range(5000)]
        assert time.monotonic() - t0 < 30  # a bound on a hang, not a measurement
        assert not all(results) and n.counts["dropped_full"] > 0
    finally:
        sock.close()


def test_watchdog_period_follows_systemd(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    assert watchdog_period_s() == 1.0
    monkeypatch.setenv("WATCHDOG_PID", "1")  # armed for another process
    assert watchdog_period_s() is None


def test_ready_after_warm_up_watchdog_from_frames_none_when_stuck(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    table = {
        "gps": {"transport": {"kind": "serial", "port": str(tmp_path / "no-gps")}},
        "lasers": {},
        "can": {"interface": "virtual", "channel": f"notify-{uuid.uuid4().hex}"},
        "process": {"realtime_priority": 0, "lock_memory": False},
    }
    cfg = config_from_table(table, "test")
    rx = Receiver(tmp_path / "notify")
    bus = BusListener(cfg.can.channel)
    marks: dict[str, float] = {}
    real_warm_up = process_module.warm_up
    real_step = process_module.step

    def timed_warm_up(*a: object, **k: object) -> None:
        real_warm_up(*a, **k)  # type: ignore[arg-type]
        marks["warm_up_done"] = time.monotonic()

    frames = 0

    def stalling_step(*a: object, **k: object) -> object:
        nonlocal frames
        frames += 1
        if frames == 30:
            marks["stuck"] = time.monotonic()
            time.sleep(1.5)  # the frame loop is stuck: the event loop with it
            marks["unstuck"] = time.monotonic()
        return real_step(*a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(process_module, "warm_up", timed_warm_up)
    monkeypatch.setattr(process_module, "step", stalling_step)
    proc = Process(cfg, None, notifier=Notifier(str(tmp_path / "notify")))

    async def body() -> None:
        task = asyncio.create_task(proc.run())
        while "unstuck" not in marks:
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.5)
        proc.stop()
        assert await task == 0

    try:
        asyncio.run(body())
    finally:
        rx.close()
        bus.close()
    # the stuck frame computed for 1.5 s: it went out as STOP OVERRUN, the first command after
    # the gap, and it was the only overrun
    after = [c for c in bus.commands if c[0] > marks["stuck"] + 0.05]
    assert after and after[0][1:] == ("STOP", "OVERRUN"), after[:3]
    assert [c[2] for c in bus.commands].count("OVERRUN") == 1
    assert not [c for c in bus.commands if marks["stuck"] + 0.05 < c[0] < marks["unstuck"]]
    msgs = rx.messages
    ready = [t for t, m in msgs if m == "READY=1"]
    assert len(ready) == 1 and ready[0] >= marks["warm_up_done"]
    dogs = [t for t, m in msgs if m == "WATCHDOG=1"]
    assert all(t > ready[0] for t in dogs) and len(dogs) >= 30
    # none while stuck; they resume after
    assert not [t for t in dogs if marks["stuck"] + 0.05 < t < marks["unstuck"]]
    assert [t for t in dogs if t > marks["unstuck"]]
    assert msgs[-1][1].startswith("STOPPING=1") or any(m == "STOPPING=1" for _, m in msgs[-3:])
