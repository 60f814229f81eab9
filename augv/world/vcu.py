"""A simulated vehicle control unit (VCU) that behaves like a careful real one.

Core: :func:`vcu_step`, pure: (configuration, state, time, received frames) -> (state, frames to
send). It checks every ``NAV_Command`` (CRC over the data ID, alive counter), follows only accepted
ones, and supervises the stream:

- ``NO_COMMAND`` at power-up, ``SAFE_STOP`` when no valid command came for ``command_timeout_ms``:
  the vehicle brakes to standstill at ``safe_stop_decel_mps2``;
- ``RESUMING`` once valid commands return: it keeps braking until ``resume_after_valid`` accepted
  commands in a row arrived (a rejected frame starts the count again), then ``TRACKING``;
- an emergency stop latches: the vehicle brakes at ``estop_decel_mps2`` and ignores commands
  until released, then needs a fresh valid stream like after a safe stop.

It reports ``VCU_State`` every ``state_period_ms`` from a kinematic bicycle model. The shell,
:class:`SimVcu`, runs the step on a fixed tick on a python-can bus (in-process ``virtual`` or its
own process through ``augv sim-vcu``).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import can

from augv.core.config import spec
from augv.core.log import get_logger
from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, STATE, CanCodec
from augv.world.plant import VehicleLimits, VehicleState, steer_for_heading, step
from drivers.can_bus import BusSession, CanConfig

log = get_logger(__name__)

Frame = tuple[int, bytes]  # (arbitration ID, data)


@dataclass(frozen=True)
class VcuConfig:
    """The ``[sim_vcu]`` section."""

    command_timeout_ms: float = field(
        default=300.0, metadata=spec(min=20.0, max=10_000.0, doc="safe stop after this silence")
    )
    safe_stop_decel_mps2: float = field(default=2.0, metadata=spec(min=0.1, max=15.0))
    estop_decel_mps2: float = field(default=6.0, metadata=spec(min=0.1, max=15.0))
    service_decel_mps2: float = field(
        default=1.5, metadata=spec(min=0.1, max=15.0, doc="braking while tracking a command")
    )
    max_accel_mps2: float = field(default=1.0, metadata=spec(min=0.05, max=10.0))
    max_speed_mps: float = field(default=15.0, metadata=spec(min=0.1, max=30.0))
    wheelbase_m: float = field(default=3.5, metadata=spec(min=0.5, max=20.0))
    max_steer_deg: float = field(default=30.0, metadata=spec(min=1.0, max=45.0))
    max_steer_rate_dps: float = field(default=30.0, metadata=spec(min=1.0, max=360.0))
    lookahead_m: float = field(
        default=6.0, metadata=spec(min=0.5, max=100.0, doc="pure-pursuit distance of the heading")
    )
    resume_after_valid: int = field(
        default=3, metadata=spec(min=1, max=100, doc="valid commands in a row to drive again")
    )
    state_period_ms: float = field(default=20.0, metadata=spec(min=5.0, max=1000.0))
    tick_ms: float = field(default=5.0, metadata=spec(min=1.0, max=100.0, doc="shell step period"))
    drive_mode: str = field(default="AUTO", metadata=spec(choices=("AUTO", "MANUAL")))

    def limits(self) -> VehicleLimits:
        return VehicleLimits(
            wheelbase_m=self.wheelbase_m,
            max_speed_mps=self.max_speed_mps,
            max_accel_mps2=self.max_accel_mps2,
            max_steer_deg=self.max_steer_deg,
            max_steer_rate_dps=self.max_steer_rate_dps,
        )


@dataclass(frozen=True)
class VcuSimState:
    vehicle: VehicleState = field(default_factory=VehicleState)
    check: e2e.CheckState = field(default_factory=e2e.CheckState)
    supervision: str = "NO_COMMAND"
    valid_in_row: int = 0
    last_valid_s: float | None = None
    speed_target_mps: float = 0.0
    steer_target_rad: float = 0.0
    estop: bool = False
    drive_mode: str = "AUTO"
    time_s: float | None = None
    next_report_s: float | None = None
    counter: int = e2e.COUNTER_MODULO - 1  # the first VCU_State carries 0
    # the AliveCounter of the last NAV_Command accepted, echoed in VCU_State's CommandEcho (15
    # before the first: the navigation's first command carries 0)
    echo: int = e2e.COUNTER_MODULO - 1
    counts: tuple[tuple[str, int], ...] = ()  # verdict counts, sorted, for the status output

    def count(self, key: str) -> int:
        return dict(self.counts).get(key, 0)


def press_estop(state: VcuSimState) -> VcuSimState:
    """Latched at once: the VCU brakes and reports SAFE_STOP until released and re-armed."""
    return replace(state, estop=True, supervision="SAFE_STOP", valid_in_row=0)


def release_estop(state: VcuSimState) -> VcuSimState:
    """Released at the vehicle: drives again only after a fresh run of valid commands."""
    if not state.estop:
        return state
    return replace(state, estop=False, supervision="SAFE_STOP", valid_in_row=0)


def _bump(counts: Counter[str], key: str) -> None:
    counts[key] += 1


def vcu_step(
    cfg: VcuConfig,
    can_cfg: CanConfig,
    codec: CanCodec,
    state: VcuSimState,
    now_s: float,
    received: Sequence[Frame],
) -> tuple[VcuSimState, list[Frame]]:
    """One step at time ``now_s`` with the frames received since the last step."""
    counts: Counter[str] = Counter(dict(state.counts))
    params = can_cfg.e2e_params()
    cmd_id = codec.frame_id(COMMAND)
    s = state if state.time_s is not None else replace(state, time_s=now_s, next_report_s=now_s)
    check, supervision, valid_in_row, echo = s.check, s.supervision, s.valid_in_row, s.echo
    last_valid, v_target, d_target = s.last_valid_s, s.speed_target_mps, s.steer_target_rad

    for frame_id, data in received:
        if frame_id != cmd_id:
            continue
        verdict, check = e2e.check(data, can_cfg.command_data_id, check, params)
        _bump(counts, verdict.value)
        if not verdict.accepted:
            valid_in_row = 0
            continue
        decoded = codec.decode(frame_id, data)
        if decoded is None or decoded.out_of_range:
            _bump(counts, "out_of_range")
            valid_in_row = 0
            continue
        echo = e2e.counter_of(data)  # heard, whether or not it may be followed now
        if s.estop or s.drive_mode != "AUTO":
            _bump(counts, "ignored")  # intact, but nobody may drive the vehicle now
            continue
        last_valid = now_s
        valid_in_row += 1
        if supervision in ("NO_COMMAND", "SAFE_STOP"):
            supervision = "RESUMING"
        if supervision == "RESUMING" and valid_in_row >= cfg.resume_after_valid:
            supervision = "TRACKING"
        if decoded.signals["Mode"] == "DRIVE":
            v_target = float(decoded.signals["Speed"])
            d_target = steer_for_heading(
                math.radians(float(decoded.signals["Heading"])), cfg.wheelbase_m, cfg.lookahead_m
            )
        else:
            v_target, d_target = 0.0, s.vehicle.steer_rad

    timeout_s = cfg.command_timeout_ms / 1000.0
    if supervision in ("TRACKING", "RESUMING") and (
        last_valid is None or now_s - last_valid > timeout_s
    ):
        supervision = "SAFE_STOP"
        valid_in_row = 0
        _bump(counts, "safe_stops")

    if s.estop:
        speed, steer, decel = 0.0, s.vehicle.steer_rad, cfg.estop_decel_mps2
    elif supervision == "TRACKING" and s.drive_mode == "AUTO":
        speed, steer, decel = v_target, d_target, cfg.service_decel_mps2
    else:
        speed, steer, decel = 0.0, s.vehicle.steer_rad, cfg.safe_stop_decel_mps2

    vehicle = s.vehicle
    assert s.time_s is not None
    t = s.time_s
    limits = cfg.limits()
    while t < now_s - 1e-12:  # integrate in steps of at most 5 ms whatever the caller's tick
        dt = min(0.005, now_s - t)
        vehicle = step(vehicle, limits, dt, speed, steer, decel)
        t += dt

    out: list[Frame] = []
    counter = s.counter
    next_report = s.next_report_s
    assert next_report is not None
    period = cfg.state_period_ms / 1000.0
    if now_s >= next_report - 1e-6:  # 1 µs: float sums of the period must not slip a tick
        counter = e2e.next_counter(counter)
        out.append(
            (codec.frame_id(STATE),
             _encode_state(codec, can_cfg, vehicle, s, supervision, counter, echo))
        )
        next_report += period
        if next_report <= now_s:  # late by a whole period or more: skip, never burst
            next_report = now_s + period
    new = replace(
        s,
        vehicle=vehicle,
        check=check,
        supervision=supervision,
        valid_in_row=valid_in_row,
        last_valid_s=last_valid,
        speed_target_mps=v_target,
        steer_target_rad=d_target,
        time_s=now_s,
        next_report_s=next_report,
        counter=counter,
        echo=echo,
        counts=tuple(sorted(counts.items())),
    )
    return new, out


def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


def _encode_state(
    codec: CanCodec,
    can_cfg: CanConfig,
    vehicle: VehicleState,
    s: VcuSimState,
    supervision: str,
    counter: int,
    echo: int,
) -> bytes:
    # Measured values are clipped to the DBC range: a sensor reading beyond it is reported at
    # the limit rather than the VCU falling silent.
    measured = {
        "Speed": vehicle.speed_mps,
        "YawRate": math.degrees(vehicle.yaw_rate_rps),
        "SteeringAngle": math.degrees(vehicle.steer_rad),
    }
    return codec.encode(
        STATE,
        {
            "DriveMode": s.drive_mode,
            "EmergencyStop": "ACTIVE" if s.estop else "OFF",
            "Supervision": supervision,
            "CommandEcho": echo,
            **{k: _clip(round(x, 2), *codec.limits(STATE, k)) for k, x in measured.items()},
        },
        counter=counter,
        data_id=can_cfg.state_data_id,
    )


class SimVcu:
    """The asyncio shell: a bus session, a fixed tick on absolute deadlines, the pure step."""

    def __init__(
        self,
        cfg: VcuConfig,
        can_cfg: CanConfig,
        codec: CanCodec | None = None,
        *,
        log_path: str | None = None,
        vehicle: VehicleState | None = None,
        on_tick: Callable[[VcuSimState, float], None] | None = None,
        on_frame: Callable[[int, bytes, float], None] | None = None,
    ) -> None:
        """``vehicle``: the plant's state at the start (default: at rest at the origin);
        ``on_tick(state, t)`` after every step, with the step's monotonic time (a simulated
        world follows the plant through it). While :attr:`silent` is set the VCU steps on but
        sends nothing (a VCU whose transmitter has failed). ``on_frame(id, data, t)`` sees every
        frame the VCU receives, as it receives it (a simulation's record of the commands)."""
        self.cfg = cfg
        self.can_cfg = can_cfg
        self.codec = codec or CanCodec(can_cfg.dbc or None)
        self.state = VcuSimState(vehicle=vehicle or VehicleState(), drive_mode=cfg.drive_mode)
        self.on_tick = on_tick
        self.on_frame = on_frame
        self.silent = False
        self._inbox: list[Frame] = []
        self._estop_requests: list[bool] = []  # in order: a press and a release in one tick
        self.failure: BaseException | None = None
        self.session = BusSession(
            can_cfg,
            self._on_message,
            log_path=log_path,
            name="vcu",
            receive_ids=(self.codec.frame_id(COMMAND),),
        )
        self._task: asyncio.Task[None] | None = None
        self.ticks = 0
        self.overruns = 0

    def _on_message(self, msg: can.Message, now: float) -> None:
        if not msg.is_extended_id:
            self._inbox.append((msg.arbitration_id, bytes(msg.data)))
            if self.on_frame is not None:
                self.on_frame(msg.arbitration_id, bytes(msg.data), now)

    def trigger_estop(self) -> None:
        self._estop_requests.append(True)

    def release_estop(self) -> None:
        self._estop_requests.append(False)

    @property
    def task(self) -> asyncio.Task[None] | None:
        return self._task

    def _on_done(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None:
            self.failure = task.exception()
            log.error("vcu_task_failed", error=repr(self.failure))

    async def __aenter__(self) -> SimVcu:
        await self.session.start()
        self._task = asyncio.create_task(self._run(), name="sim-vcu")
        self._task.add_done_callback(self._on_done)
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        await self.session.stop()

    async def _run(self) -> None:
        period = self.cfg.tick_ms / 1000.0
        deadline = time.monotonic()
        while True:
            requests, self._estop_requests = self._estop_requests, []
            for active in requests:
                self.state = press_estop(self.state) if active else release_estop(self.state)
                log.warning("vcu_estop", active=active)
            frames, self._inbox = self._inbox, []
            before = self.state.supervision
            now = time.monotonic()
            self.state, out = vcu_step(self.cfg, self.can_cfg, self.codec, self.state, now, frames)
            if self.state.supervision != before:
                log.info("vcu_supervision", was=before, now=self.state.supervision)
            if self.on_tick is not None:
                self.on_tick(self.state, now)
            for frame_id, data in out if not self.silent else ():
                self.session.send(
                    can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
                )
            self.ticks += 1
            deadline += period
            delay = deadline - time.monotonic()
            if delay < 0:  # overrun: skip to the next deadline
                self.overruns += 1
                deadline += math.ceil(-delay / period) * period
                delay = deadline - time.monotonic()
            await asyncio.sleep(max(delay, 0.0))
