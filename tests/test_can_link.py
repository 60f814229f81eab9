"""The navigation link and the simulated VCU on python-can ``virtual`` buses, in-process."""

from __future__ import annotations

import asyncio
import threading
import uuid
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, TypeVar

import can
import pytest
from can.interfaces.virtual import VirtualBus

from augv.core.frame import Command, Mode, StopReason, stop_command
from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, STATE, STATUS, CanCodec
from augv.world.vcu import SimVcu, VcuConfig
from drivers.can_bus import CAN_ERR_BUSOFF, CanConfig, open_bus, replay_log
from drivers.vehicle_link import VehicleLink

T = TypeVar("T")
CODEC = CanCodec()




@pytest.fixture
def cfg() -> CanConfig:
    return CanConfig(
        interface="virtual",
        channel=f"test-{uuid.uuid4().hex}",
        backoff_initial_s=0.02,
        backoff_cap_s=0.1,
    )


class Tap:
    """A third node on the bus that records every frame (and can inject some)."""

    def __init__(self, cfg: CanConfig) -> None:
        self.bus = open_bus(cfg)
        self.frames: list[can.Message] = []
        self.notifier = can.Notifier(self.bus, [self.frames.append], timeout=0.02)

    def of(self, name: str) -> list[bytes]:
        fid = CODEC.frame_id(name)
        return [bytes(m.data) for m in list(self.frames) if m.arbitration_id == fid]

    def close(self) -> None:
        self.notifier.stop()
        self.bus.shutdown()


@pytest.fixture
def tap(cfg: CanConfig) -> Any:
    t = Tap(cfg)
    yield t
    t.close()


async def until(pred: Callable[[], bool], timeout_s: float = 5.0, step_s: float = 0.01) -> None:
    async def wait() -> None:
        while not pred():
            await asyncio.sleep(step_s)

    await asyncio.wait_for(wait(), timeout_s)


async def drive(
    link: VehicleLink,
    seconds: float,
    speed: float = 3.0,
    stop: Callable[[], Awaitable[None]] | None = None,
) -> None:
    """The navigation frame loop in miniature: one command every 100 ms."""
    loop = asyncio.get_running_loop()
    deadline = loop.time()
    end = deadline + seconds
    while loop.time() < end:
        link.send_command(Command(Mode.DRIVE, 0.0, speed))[1]
        deadline += 0.1
        await asyncio.sleep(max(0.0, deadline - loop.time()))


@pytest.mark.slow
def test_navigation_drives_the_simulated_vcu_and_silence_stops_it(run, cfg: CanConfig) -> None:
    async def scenario() -> None:
        vcfg = VcuConfig(max_accel_mps2=4.0)
        async with SimVcu(vcfg, cfg) as vcu, VehicleLink(cfg) as link:
            await link.wait_open(2.0)
            await vcu.session.opened.wait()
            await drive(link, 1.5, speed=3.0)
            # a loaded machine may hold one VCU_State past its 100 ms validity: the next comes
            await until(lambda: link.latest_state().valid, 1.0)
            s = link.latest_state()
            assert s.valid and s.state is not None
            assert s.state.supervision == "TRACKING" and s.state.speed_mps > 1.0
            # The planner dies: no more commands. The VCU must stop on its own.
            await until(lambda: vcu.state.supervision == "SAFE_STOP", 2.0)
            await until(lambda: (link.latest_state().state or s.state).speed_mps == 0.0, 5.0)
            latest = link.latest_state()
            assert latest.valid and latest.state is not None
            assert latest.state.supervision == "SAFE_STOP"
            h = link.counts
            assert h["vcu_state_ok"] > 50 and h["tx_frames"] >= 14
            assert h.get("vcu_state_crc_error", 0) == 0

    run(scenario())


def test_counter_advances_only_when_a_command_is_sent(run, cfg: CanConfig, tap: Tap) -> None:
    async def scenario() -> None:
        async with VehicleLink(cfg) as link:
            await link.wait_open(2.0)
            for _ in range(20):
                assert link.send_command(Command(Mode.DRIVE, 1.5, 2.0))[1]
            await until(lambda: len(tap.of(COMMAND)) == 20)
            await asyncio.sleep(0.5)  # nobody calls send_command: nothing may appear
            assert len(tap.of(COMMAND)) == 20
            # a value the DBC refuses is an internal error: STOP INTERNAL_ERROR goes out
            for bad in (Command(Mode.DRIVE, 0.0, 31.0), Command(Mode.DRIVE, float("nan"), 1.0)):
                sent, ok = link.send_command(bad)
                assert ok and sent == stop_command(StopReason.INTERNAL_ERROR)
            link.send_command(stop_command(StopReason.SHUTDOWN))
            await until(lambda: len(tap.of(COMMAND)) == 23)

    run(scenario())
    frames = tap.of(COMMAND)
    assert [e2e.counter_of(f) for f in frames] == [i % 16 for i in range(23)]
    for f in frames:
        assert f[0] == e2e.frame_crc(CanConfig().command_data_id, f)
    decoded = [CODEC.decode(CODEC.frame_id(COMMAND), f) for f in frames]
    assert all(d is not None for d in decoded)
    assert [(d.signals["Mode"], d.signals["StopReason"]) for d in decoded[-3:]] == [  # type: ignore[union-attr]
        ("STOP", "INTERNAL_ERROR"), ("STOP", "INTERNAL_ERROR"), ("STOP", "SHUTDOWN")]


def _state_frame(counter: int, data_id: int, speed: float = 1.0, echo: int = 0) -> can.Message:
    """A VCU_State; ``echo``: the command counter it answers (the link's first command is 0)."""
    data = CODEC.encode(
        STATE,
        {
            "DriveMode": "AUTO",
            "EmergencyStop": "OFF",
            "Supervision": "TRACKING",
            "Speed": speed,
            "YawRate": 0.0,
            "SteeringAngle": 0.0,
            "CommandEcho": echo,
        },
        counter=counter,
        data_id=data_id,
    )
    return can.Message(arbitration_id=CODEC.frame_id(STATE), data=data, is_extended_id=False)


def test_received_state_is_checked_counted_and_times_out(run, cfg: CanConfig, tap: Tap) -> None:
    async def scenario() -> None:
        async with VehicleLink(cfg) as link:
            await link.wait_open(2.0)
            assert not link.latest_state().valid and link.latest_state().state is None
            link.send_command(stop_command(StopReason.STARTUP))  # counter 0: what they echo
            good = [_state_frame(i, cfg.state_data_id, speed=i / 10) for i in range(8)]
            for m in good[:6]:  # initial, sync_frames (3) syncing, then 2 ok
                tap.bus.send(m)
            bad = _state_frame(6, cfg.state_data_id)
            bad.data[4] ^= 0x10
            tap.bus.send(bad)  # corrupt
            tap.bus.send(_state_frame(6, cfg.status_data_id))  # masquerade: wrong data ID
            tap.bus.send(good[5])  # repeated
            tap.bus.send(good[7])  # skipped one: accepted, counted as lost
            tap.bus.send(_state_frame(12, cfg.state_data_id))  # wrong sequence
            await until(lambda: link.counts["vcu_state_wrong_sequence"] == 1)
            h = link.counts
            assert h["vcu_state_initial"] == 1 and h["vcu_state_syncing"] == cfg.sync_frames
            assert h["vcu_state_ok"] == 2
            assert h["vcu_state_crc_error"] == 2 and h["vcu_state_repeated"] == 1
            assert h["vcu_state_ok_some_lost"] == 1 and h["vcu_state_lost_frames"] == 1
            # rejected: the two CRC errors, the repeat and the jump (not the start-up frames)
            assert link.rejected_states() == 4
            latest = link.latest_state()
            assert latest.state is not None and latest.state.speed_mps == pytest.approx(0.7)
            assert latest.valid
            assert latest.rx_time is not None
            later = link.latest_state(now=latest.rx_time + 0.101)
            assert not later.valid and later.state == latest.state
            await asyncio.sleep(0.15)
            tap.bus.send(_state_frame(13, cfg.state_data_id))
            await until(lambda: link.counts["vcu_state_timeout"] == 1)

    run(scenario())


def test_status_is_sent_protected_and_saturates(run, cfg: CanConfig, tap: Tap) -> None:
    async def scenario() -> None:
        async with VehicleLink(cfg) as link:
            await link.wait_open(2.0)
            link.send_status(
                {
                    "GpsFixQuality": "GPS",
                    "GpsHealth": "OK",
                    "Laser1Health": "OK",
                    "Laser2Health": "STALE",
                    "VehicleStateHealth": "OK",
                    "RoadHealth": "ABSENT",
                    "FrameOverruns": 70000,
                    "CanRejects": 3,
                }
            )
            await until(lambda: len(tap.of(STATUS)) == 1)

    run(scenario())
    data = tap.of(STATUS)[0]
    assert data[0] == e2e.frame_crc(CanConfig().status_data_id, data)
    d = CODEC.decode(CODEC.frame_id(STATUS), data)
    assert d is not None
    assert d.signals["FrameOverruns"] == 65535 and d.signals["Laser2Health"] == "STALE"


def test_bus_off_is_reported_and_the_bus_reopened(run, cfg: CanConfig, tap: Tap) -> None:
    async def scenario() -> None:
        async with VehicleLink(cfg) as link:
            await link.wait_open(2.0)
            tap.bus.send(
                can.Message(
                    arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8, data=bytes(8)
                )
            )
            await until(lambda: link.counts["reopens"] == 1)
            await link.wait_open(2.0)
            h = link.counts
            assert h["bus_off"] == 1 and h["error_frames"] == 1
            tap.bus.send(_state_frame(0, cfg.state_data_id))
            await until(lambda: link.counts["vcu_state_initial"] == 1)
            assert link.send_command(stop_command(StopReason.OPERATOR))[1]
            await until(lambda: len(tap.of(COMMAND)) == 1)

    run(scenario())


class FlakyBus(VirtualBus):  # type: ignore[misc]
    """A virtual bus whose receive fails once on request, like a socket after a driver reset."""

    fail = threading.Event()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if FlakyBus.fail.is_set():
            FlakyBus.fail.clear()
            raise can.CanOperationError("simulated controller failure")
        return super()._recv_internal(timeout)


def test_receive_error_is_reported_and_the_bus_reopened(run, cfg: CanConfig, tap: Tap) -> None:
    opened: list[int] = []
    attempts = {"n": 0}

    def factory(c: CanConfig) -> can.BusABC:
        attempts["n"] += 1
        if attempts["n"] in (2, 3):
            raise can.CanInitializationError("simulated: interface not ready")
        opened.append(attempts["n"])
        return FlakyBus(channel=c.channel)

    async def scenario() -> None:
        async with VehicleLink(cfg, bus_factory=factory) as link:
            await link.wait_open(2.0)
            FlakyBus.fail.set()
            await until(lambda: link.counts["reopens"] == 1)
            await link.wait_open(2.0)
            h = link.counts
            assert h["bus_errors"] == 1 and h["open_failures"] == 2
            tap.bus.send(_state_frame(0, cfg.state_data_id))
            await until(lambda: link.counts["vcu_state_initial"] == 1)

    run(scenario())
    assert opened == [1, 4]


@pytest.mark.slow
def test_traffic_logs_to_candump_and_replays(run, cfg: CanConfig, tmp_path: Path) -> None:
    log_path = tmp_path / "nav.log"

    async def scenario() -> None:
        async with SimVcu(VcuConfig(), cfg) as vcu, VehicleLink(cfg, log_path=log_path) as link:
            await link.wait_open(2.0)
            await vcu.session.opened.wait()
            for _ in range(5):  # five frames of the navigation loop
                link.send_command(Command(Mode.DRIVE, 0.0, 3.0))[1]
                await asyncio.sleep(0.1)
            await until(lambda: link.counts["rx_frames"] >= 15)  # VCU_State at 50 Hz

    run(scenario())
    text = log_path.read_text()
    first = text.splitlines()[0]
    assert first.startswith("(") and f" {cfg.channel} " in first and "#" in first
    logged = list(can.LogReader(str(log_path)))
    ids = [m.arbitration_id for m in logged]
    assert ids.count(CODEC.frame_id(COMMAND)) == 5
    assert ids.count(CODEC.frame_id(STATE)) >= 15
    # Received frames carry the interface's timestamp, sent ones the host's at send: each
    # direction is in time order (the two may interleave by a scheduling delay).
    for rx_dir in (True, False):
        stamps = [m.timestamp for m in logged if m.is_rx == rx_dir]
        assert stamps and stamps == sorted(stamps)

    replay_cfg = CanConfig(interface="virtual", channel=f"replay-{uuid.uuid4().hex}")
    rx = Tap(replay_cfg)
    tx = open_bus(replay_cfg)
    try:
        assert replay_log(log_path, tx) == len(logged)

        async def settle() -> None:
            await until(lambda: len(rx.frames) == len(logged))

        run(settle())
    finally:
        tx.shutdown()
        rx.close()
    assert [(m.arbitration_id, bytes(m.data)) for m in rx.frames] == [
        (m.arbitration_id, bytes(m.data)) for m in logged
    ]


class DeadTxBus(VirtualBus):  # type: ignore[misc]
    """A virtual bus whose transmit path fails on request (interface down, no buffer space)."""

    dead = threading.Event()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if DeadTxBus.dead.is_set():
            raise can.CanOperationError("simulated: [Errno 105] No buffer space available")
        super().send(msg, timeout)


def test_a_run_of_refused_sends_reopens_the_bus(run, cfg: CanConfig, tap: Tap) -> None:
    async def scenario() -> None:
        factory = lambda c: DeadTxBus(channel=c.channel)  # noqa: E731
        async with VehicleLink(cfg, bus_factory=factory) as link:
            await link.wait_open(2.0)
            DeadTxBus.dead.set()
            try:
                results = [link.send_command(Command(Mode.DRIVE, 0.0, 1.0))[1] for _ in range(4)]
                assert results == [False] * 4
                await asyncio.sleep(0.1)
                assert link.counts["reopens"] == 0, "a few refused frames: no reopen"
                assert not link.send_command(Command(Mode.DRIVE, 0.0, 1.0))[1]
                await until(lambda: link.counts["reopens"] == 1)
            finally:
                DeadTxBus.dead.clear()
            await link.wait_open(2.0)
            assert link.send_command(Command(Mode.DRIVE, 0.0, 1.0))[1]
            await until(lambda: len(tap.of(COMMAND)) == 1)
            assert link.counts["tx_errors"] == 5

    run(scenario())
    # Five frames never reached the bus; the counter kept advancing, so the VCU sees the gap.
    assert e2e.counter_of(tap.of(COMMAND)[0]) == 5


def test_a_failing_frame_handler_is_counted_and_reception_continues(run,
    cfg: CanConfig, tap: Tap, monkeypatch: pytest.MonkeyPatch
) -> None:
    async def scenario() -> None:
        async with VehicleLink(cfg) as link:
            await link.wait_open(2.0)
            real = link.codec.decode
            calls = {"n": 0}

            def broken_once(frame_id: int, data: bytes) -> Any:
                calls["n"] += 1
                if calls["n"] == 1:
                    raise RuntimeError("simulated bug in frame handling")
                return real(frame_id, data)

            monkeypatch.setattr(link.codec, "decode", broken_once)
            link.send_command(stop_command(StopReason.STARTUP))  # counter 0: what they echo
            # decoded only once trusted: initial, sync_frames syncing, then the broken decode
            first_decoded = 1 + cfg.sync_frames
            for i in range(first_decoded + 1):
                tap.bus.send(_state_frame(i, cfg.state_data_id))
            await until(lambda: link.counts["internal_errors"] == 1)
            assert link.session.bus_open and link.counts["reopens"] == 0
            tap.bus.send(_state_frame(first_decoded + 1, cfg.state_data_id))
            await until(lambda: link.latest_state().valid)

    run(scenario())


def test_a_silent_vcu_steps_on_and_sends_nothing(run, cfg: CanConfig, tap: Tap) -> None:
    from augv.world.plant import VehicleState

    ticks: list[tuple[float, float]] = []

    async def scenario() -> None:
        start = VehicleState(x_m=10.0, y_m=-4.0, yaw_rad=0.5)
        vcu = SimVcu(VcuConfig(), cfg, vehicle=start,
                     on_tick=lambda s, t: ticks.append((t, s.vehicle.x_m)))
        async with vcu:
            await until(lambda: len(tap.of(STATE)) >= 5)
            vcu.silent = True
            await asyncio.sleep(0.05)
            heard = len(tap.of(STATE))
            n_ticks = len(ticks)
            await asyncio.sleep(0.3)
            assert len(tap.of(STATE)) == heard  # nothing more on the bus
            assert len(ticks) > n_ticks + 20  # while the plant is stepped on
            vcu.silent = False
            await until(lambda: len(tap.of(STATE)) > heard)

    run(scenario())
    times = [t for t, _ in ticks]
    assert times == sorted(times) and all(x == 10.0 for _, x in ticks)  # at rest where it began
