"""The CAN link between navigation and the vehicle control unit (VCU).

Three layers, from pure to I/O:

- :class:`CanCodec` encodes and decodes the messages of ``config/augv.dbc`` through cantools.
  Encoding is strict: a value outside the DBC range, a non-finite number or an unknown choice is
  a :class:`CanEncodeError` at the sender, never a wrapped value on the bus. Protected messages get
  their alive counter and CRC (:mod:`augv.core.protocols.e2e`) here.
- :class:`ProtectedReceiver` checks each received protected message (CRC, counter, timeout) and
  counts every verdict; it is pure (the host receive time is passed in), so the simulated VCU uses
  the same checks.
- :class:`VehicleLink` is the navigation side's asyncio shell: it opens the python-can bus from
  :class:`CanConfig`, receives through ``can.Notifier`` + ``AsyncBufferedReader``, reports bus
  errors and bus-off and reopens the bus with backoff. It has no periodic sender: the command's
  counter advances only in :meth:`VehicleLink.send_command`, called once per navigation frame,
  so a dead planner looks dead on the bus and the VCU stops the vehicle.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Database

from augv.core.config import spec
from augv.core.errors import ConfigError, InputError
from augv.core.log import get_logger
from augv.core.protocols import e2e
from augv.core.resources import shipped_path

log = get_logger(__name__)

DEFAULT_DBC_PATH = shipped_path("augv.dbc")

COMMAND = "NAV_Command"
STATE = "VCU_State"
STATUS = "NAV_Status"
PROTECTED = (COMMAND, STATE, STATUS)

# SocketCAN error-frame classes (linux/can/error.h) carried in the arbitration ID.
CAN_ERR_BUSOFF = 0x00000040
CAN_ERR_RESTARTED = 0x00000100
TX_FAILURES_BEFORE_REOPEN = 5  # consecutive refused sends: half a second of commands


@dataclass(frozen=True)
class CanConfig:
    """The ``[can]`` section: which bus, the data IDs of the protected messages, timeouts."""

    interface: str = field(
        default="socketcan",
        metadata=spec(choices=("socketcan", "virtual", "udp_multicast")),
    )
    channel: str = field(
        default="can0",
        metadata=spec(doc="can0 / vcan0; a virtual channel name; an IPv4 multicast group"),
    )
    bitrate: int = field(
        default=500_000,
        metadata=spec(
            min=10_000, max=1_000_000, doc="socketcan takes it from 'ip link'; checked there"
        ),
    )
    port: int = field(default=43113, metadata=spec(min=1, max=65535, doc="udp_multicast only"))
    dbc: str = field(default="", metadata=spec(doc="DBC file; empty means config/augv.dbc"))
    command_data_id: int = field(default=0x1200, metadata=spec(min=0, max=0xFFFF))
    state_data_id: int = field(default=0x1180, metadata=spec(min=0, max=0xFFFF))
    status_data_id: int = field(default=0x1300, metadata=spec(min=0, max=0xFFFF))
    state_timeout_ms: float = field(
        default=100.0,
        metadata=spec(min=20.0, max=10_000.0, doc="VCU_State older than this is not valid"),
    )
    max_delta_counter: int = field(
        default=2, metadata=spec(min=1, max=14, doc="largest accepted counter step")
    )
    frozen_after: int = field(
        default=3, metadata=spec(min=2, max=100, doc="same counter this often: frozen sender")
    )
    sync_frames: int = field(
        default=3,
        metadata=spec(min=1, max=14, doc="in-sequence frames after a resync before acting"),
    )
    reopen_min_s: float = field(default=0.1, metadata=spec(min=0.01, max=60.0))
    reopen_max_s: float = field(default=5.0, metadata=spec(min=0.01, max=600.0))

    def check(self, where: str) -> None:
        ids = (self.command_data_id, self.state_data_id, self.status_data_id)
        if len(set(ids)) != len(ids):
            raise ConfigError(f"{where}: the three data IDs must differ, got {ids}")
        # The CRC is linear: two data IDs with the same CRC over one payload have the same CRC
        # over every payload, so one message would pass for the other.
        crcs = [e2e.frame_crc(i, bytes(e2e.FRAME_LENGTH)) for i in ids]
        if len(set(crcs)) != len(crcs):
            raise ConfigError(
                f"{where}: data IDs {[hex(i) for i in ids]} collide under the CRC "
                "(a frame of one would pass as the other): choose other data IDs"
            )
        if self.reopen_max_s < self.reopen_min_s:
            raise ConfigError(
                f"{where}: key 'reopen_max_s' = {self.reopen_max_s!r} is invalid: "
                f"allowed is a number >= reopen_min_s ({self.reopen_min_s})"
            )

    def data_ids(self) -> dict[str, int]:
        return {
            COMMAND: self.command_data_id,
            STATE: self.state_data_id,
            STATUS: self.status_data_id,
        }

    def e2e_params(self) -> e2e.E2EParams:
        return e2e.E2EParams(
            max_delta=self.max_delta_counter,
            frozen_after=self.frozen_after,
            sync_frames=self.sync_frames,
        )


class CanEncodeError(InputError):
    """A signal value the DBC does not allow; raised at the sender, nothing is sent."""


@dataclass(frozen=True)
class Decoded:
    name: str
    signals: dict[str, float | int | str]
    out_of_range: tuple[str, ...] = ()  # signals whose value lies outside the DBC range


class CanCodec:
    """Strict cantools encoding and decoding of the DBC's messages."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        path = Path(dbc_path) if dbc_path else DEFAULT_DBC_PATH
        try:
            self.db: Database = cantools.database.load_file(str(path), strict=True)  # type: ignore[assignment]
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such DBC file") from None
        except Exception as exc:  # cantools raises several parser error types
            raise ConfigError(f"{path}: not a valid DBC file: {exc}") from None
        self.path = path
        self._by_name = {m.name: m for m in self.db.messages}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        for name in PROTECTED:
            if name not in self._by_name:
                raise ConfigError(f"{path}: message {name} is missing")

    def frame_id(self, name: str) -> int:
        return int(self._by_name[name].frame_id)

    def limits(self, name: str, signal: str) -> tuple[float, float]:
        """The DBC range of one signal."""
        sig = self._by_name[name].get_signal_by_name(signal)
        return (float(sig.minimum), float(sig.maximum))

    def name_of(self, frame_id: int) -> str | None:
        m = self._by_id.get(frame_id)
        return None if m is None else str(m.name)

    def encode(
        self,
        name: str,
        signals: Mapping[str, float | int | str],
        *,
        counter: int | None = None,
        data_id: int | None = None,
    ) -> bytes:
        """Encode ``signals``; for a protected message also set the counter and the CRC."""
        message = self._by_name.get(name)
        if message is None:
            raise CanEncodeError(f"no message {name!r} in {self.path}")
        data: dict[str, Any] = dict(signals)
        if name in PROTECTED:
            if counter is None or data_id is None:
                raise CanEncodeError(f"{name} is protected: counter and data ID are required")
            data["AliveCounter"] = counter
            data["CRC"] = 0
        for sig in message.signals:
            if sig.name not in data:
                raise CanEncodeError(f"{name}: signal {sig.name} missing")
            value = data[sig.name]
            if isinstance(value, str):
                if sig.choices is None:
                    raise CanEncodeError(f"{name}.{sig.name} = {value!r}: not a number")
                allowed = [str(c) for c in sig.choices.values()]
                if value not in allowed:
                    raise CanEncodeError(
                        f"{name}.{sig.name} = {value!r}: allowed is one of {allowed}"
                    )
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CanEncodeError(f"{name}.{sig.name} = {value!r}: not a number")
            if not math.isfinite(value):
                raise CanEncodeError(f"{name}.{sig.name} = {value!r}: not finite")
            if sig.choices is not None and value not in sig.choices:
                raise CanEncodeError(
                    f"{name}.{sig.name} = {value!r}: allowed is one of {list(sig.choices)}"
                )
            if sig.scale == 1 and sig.offset == 0 and value != int(value):
                # a count or a counter: rounding 3.5 to 4 would be a silent lie on the bus
                raise CanEncodeError(f"{name}.{sig.name} = {value!r}: a whole number is required")
            # The DBC range is what the receiver may rely on; no scaling slack is granted here.
            if (sig.minimum is not None and value < sig.minimum) or (
                sig.maximum is not None and value > sig.maximum
            ):
                raise CanEncodeError(
                    f"{name}.{sig.name} = {value!r}: allowed is {sig.minimum} to {sig.maximum}"
                    + (f" {sig.unit}" if sig.unit else "")
                )
        extra = set(data) - {s.name for s in message.signals}
        if extra:
            raise CanEncodeError(f"{name}: unknown signal(s) {sorted(extra)}")
        try:
            raw = bytes(message.encode(data, scaling=True, padding=False, strict=True))
        except (cantools.database.EncodeError, KeyError, ValueError) as exc:
            raise CanEncodeError(f"{name}: {exc}") from None
        if name in PROTECTED:
            assert data_id is not None
            raw = e2e.protect(raw, data_id)
        return raw

    def decode(self, frame_id: int, data: bytes) -> Decoded | None:
        """Decoded signals, or None for an unknown ID or a frame of the wrong length."""
        message = self._by_id.get(frame_id)
        if message is None or len(data) != message.length:
            return None
        try:
            values = message.decode(bytes(data), decode_choices=True, scaling=True)
        except Exception:  # cantools' decode errors vary; device bytes must never raise here
            return None
        signals: dict[str, float | int | str] = {}
        out: list[str] = []
        for sig in message.signals:
            v = values[sig.name]  # type: ignore[index]
            if isinstance(v, int | float):
                signals[sig.name] = v
                if (sig.minimum is not None and v < sig.minimum) or (
                    sig.maximum is not None and v > sig.maximum
                ):
                    out.append(sig.name)
            else:
                signals[sig.name] = str(v)
        return Decoded(str(message.name), signals, tuple(out))


# --- receive checks (pure) ---------------------------------------------------------------------


@dataclass
class ProtectedReceiver:
    """Checks one protected message stream and counts every verdict and every timeout.

    A timeout is counted once per gap, as soon as the gap is seen: by any frame (accepted or not)
    or by :meth:`fresh`, arriving more than ``timeout_s`` after the last accepted frame. So a
    sender that dies for good is counted as soon as anyone asks.
    """

    name: str
    data_id: int
    params: e2e.E2EParams
    timeout_s: float
    state: e2e.CheckState = field(default_factory=e2e.CheckState)
    counts: Counter[str] = field(default_factory=Counter)
    last_accepted_s: float | None = None
    lost_frames: int = 0
    gap_counted: bool = False

    def observe(self, now: float) -> None:
        """Count the current gap as a timeout if it is longer than ``timeout_s``."""
        last = self.last_accepted_s
        if last is not None and not self.gap_counted and now - last > self.timeout_s:
            self.counts["timeout"] += 1
            self.gap_counted = True

    def on_frame(self, data: bytes, now: float) -> e2e.Verdict:
        self.observe(now)
        before = self.state.counter
        verdict, self.state = e2e.check(data, self.data_id, self.state, self.params)
        self.counts[verdict.value] += 1
        if verdict is e2e.Verdict.OK_SOME_LOST and before is not None:
            self.lost_frames += (self.state.counter - before) % e2e.COUNTER_MODULO - 1  # type: ignore[operator]
        if verdict.accepted:
            self.last_accepted_s = now
            self.gap_counted = False
        return verdict

    def fresh(self, now: float) -> bool:
        self.observe(now)
        return self.last_accepted_s is not None and now - self.last_accepted_s <= self.timeout_s


@dataclass(frozen=True)
class VcuState:
    speed_mps: float
    yaw_rate_dps: float
    steering_deg: float
    drive_mode: str  # MANUAL / AUTO
    emergency_stop: bool
    supervision: str  # NO_COMMAND / TRACKING / SAFE_STOP / RESUMING
    counter: int

    @classmethod
    def from_signals(cls, s: Mapping[str, float | int | str]) -> VcuState:
        return cls(
            speed_mps=float(s["Speed"]),
            yaw_rate_dps=float(s["YawRate"]),
            steering_deg=float(s["SteeringAngle"]),
            drive_mode=str(s["DriveMode"]),
            emergency_stop=str(s["EmergencyStop"]) == "ACTIVE",
            supervision=str(s["Supervision"]),
            counter=int(s["AliveCounter"]),
        )


@dataclass(frozen=True)
class LatestState:
    """What the frame loop knows about the vehicle: the newest accepted VCU_State."""

    state: VcuState | None
    rx_time: float | None  # host time.monotonic() of its reception
    valid: bool  # received, accepted and younger than the state timeout
    age_s: float | None


# --- the bus -----------------------------------------------------------------------------------


def open_bus(cfg: CanConfig) -> can.BusABC:
    """A python-can bus for ``cfg``; raises ``can.CanError``, ``OSError`` or ``ValueError``."""
    kwargs: dict[str, Any] = {"interface": cfg.interface, "channel": cfg.channel}
    if cfg.interface == "udp_multicast":
        # Classic frames only: the DBC describes 8-byte CAN 2.0 messages.
        kwargs.update(port=cfg.port, fd=False)
    elif cfg.interface == "virtual":
        kwargs.update(receive_own_messages=False)
    else:
        kwargs.update(bitrate=cfg.bitrate)
    return can.Bus(**kwargs)


class _Reader(can.AsyncBufferedReader):
    """The notifier's asyncio buffer; errors of the receive side enter the same queue, so the
    receive loop sees a dead bus in order with its frames."""

    def on_error(self, exc: Exception) -> None:
        self.buffer.put_nowait(exc)  # type: ignore[arg-type]


class _Notifier(can.Notifier):
    """``can.Notifier`` whose file-descriptor reader reports errors to the listeners, as its
    thread reader already does; otherwise an exception in a socket read only reaches the event
    loop's default handler and the bus is never reopened."""

    def _rx_thread(self, bus: can.BusABC) -> None:
        # The base class hands the error to the listeners (on the loop), then re-raises it in
        # this thread, where nobody can handle it; the listeners' report is what counts.
        with contextlib.suppress(Exception):
            super()._rx_thread(bus)

    def _on_message_available(self, bus: can.BusABC) -> None:
        try:
            super()._on_message_available(bus)
        except Exception as exc:  # reported to the listeners: the receive loop reopens the bus
            self.exception = exc
            with contextlib.suppress(Exception):
                loop = self._loop
                if loop is not None:
                    loop.remove_reader(bus.fileno())
            self._on_error(exc)


_REOPEN = object()  # queued behind the received frames when the bus must be reopened


class BusSession:
    """Keeps one bus open: opens it, feeds received frames to ``on_message``, reports errors,
    reopens with exponential backoff. Shared by the navigation link and the simulated VCU."""

    def __init__(
        self,
        cfg: CanConfig,
        on_message: Callable[[can.Message, float], None],
        *,
        bus_factory: Callable[[CanConfig], can.BusABC] = open_bus,
        log_path: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        name: str = "can",
        receive_ids: tuple[int, ...] = (),
    ) -> None:
        self.cfg = cfg
        self.counts: Counter[str] = Counter()
        self._on_message = on_message
        self._receive_ids = receive_ids
        self._bus_factory = bus_factory
        self._clock = clock
        self._name = name
        self._bus: can.BusABC | None = None
        self._logger: can.Listener | None = can.Logger(str(log_path)) if log_path else None
        self._task: asyncio.Task[None] | None = None
        self._reader: _Reader | None = None  # the open bus's receive queue
        self._tx_fail_run = 0
        self.opened = asyncio.Event()

    @property
    def bus_open(self) -> bool:
        return self._bus is not None

    async def start(self) -> None:
        self._task = asyncio.create_task(self._run(), name=f"{self._name}-bus")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._logger is not None:
            self._logger.stop()
            self._logger = None

    def send(self, msg: can.Message) -> bool:
        """Send one frame now; False (counted, logged, bus reopened) if the bus refused it."""
        bus = self._bus
        if bus is None:
            self.counts["tx_bus_closed"] += 1
            return False
        try:
            bus.send(msg, timeout=0.0)
        except (can.CanError, OSError) as exc:
            self.counts["tx_errors"] += 1
            self._tx_fail_run += 1
            log.warning("can_send_failed", bus=self._name, error=str(exc), run=self._tx_fail_run)
            # One refused frame is a full queue; a run of them is a dead interface.
            if self._tx_fail_run >= TX_FAILURES_BEFORE_REOPEN and self._reader is not None:
                # in order with the frames: the receive loop closes the bus when it gets here
                self._reader.buffer.put_nowait(_REOPEN)  # type: ignore[arg-type]
            return False
        self._tx_fail_run = 0
        self.counts["tx_frames"] += 1
        if self._logger is not None:
            msg.timestamp = time.time()
            msg.channel = self.cfg.channel
            msg.is_rx = False  # candump marks it T: this node sent it
            self._logger.on_message_received(msg)
        return True

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        backoff = self.cfg.reopen_min_s
        first = True
        while True:
            try:
                bus = self._bus_factory(self.cfg)
            except Exception as exc:  # any failure to open is retried, never the end of the task
                self.counts["open_failures"] += 1
                log.error("can_open_failed", bus=self._name, error=repr(exc), retry_s=backoff)
                await asyncio.sleep(backoff)
                backoff = min(2 * backoff, self.cfg.reopen_max_s)
                continue
            if not first:
                self.counts["reopens"] += 1
                log.info("can_reopened", bus=self._name, interface=self.cfg.interface)
            first = False
            # the doubling is for consecutive failures; a bus that opened starts afresh
            backoff = self.cfg.reopen_min_s
            reader = _Reader()
            notifier = _Notifier(bus, [reader], timeout=0.05, loop=loop)
            self._bus = bus
            self.opened.set()
            self._reader = reader
            if self.cfg.interface == "socketcan" and self._receive_ids:
                # kernel filters: a busy vehicle bus never reaches this process's event loop
                bus.set_filters(
                    [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in self._receive_ids]
                )
            self._tx_fail_run = 0
            try:
                reason = await self._receive(reader)
            except asyncio.CancelledError:
                raise
            except Exception:
                # frame handling has its own guard (_handle); this is a failure of the receive
                # machinery itself: logged, counted, and the bus reopened rather than the task lost
                self.counts["internal_errors"] += 1
                log.exception("can_receive_failed", bus=self._name)
                reason = "internal_error"
            finally:
                self._bus = None
                self._reader = None
                self.opened.clear()
                # joining the notifier's thread blocks: not on the event loop
                await asyncio.shield(asyncio.to_thread(notifier.stop, 1.0))
                with contextlib.suppress(Exception):
                    bus.shutdown()
            log.warning("can_bus_closed", bus=self._name, reason=reason, reopen_in_s=backoff)
            await asyncio.sleep(backoff)
            backoff = min(2 * backoff, self.cfg.reopen_max_s)

    def _handle(self, msg: can.Message) -> None:
        try:
            self._on_message(msg, self._clock())
        except Exception:
            # A bug in frame handling must not end reception, nor close the bus: it is logged
            # with its traceback and counted, and the next frame is handled as usual. A frame
            # lost this way shows up as a stale VCU_State, which the frame loop turns into a stop.
            self.counts["internal_errors"] += 1
            log.exception("can_frame_handler_failed", bus=self._name)

    async def _receive(self, reader: _Reader) -> str:
        while True:
            item: object = await reader.get_message()
            if item is _REOPEN:
                return "send_failed"
            if isinstance(item, Exception):
                self.counts["bus_errors"] += 1
                log.error("can_bus_error", bus=self._name, error=str(item))
                return "bus_error"
            msg: can.Message = item  # type: ignore[assignment]
            if self._logger is not None:
                self._logger.on_message_received(msg)
            if msg.is_error_frame:
                self.counts["error_frames"] += 1
                if msg.arbitration_id & CAN_ERR_RESTARTED:
                    self.counts["controller_restarts"] += 1
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self.counts["bus_off"] += 1
                    log.error("can_bus_off", bus=self._name)
                    return "bus_off"
                continue
            self.counts["rx_frames"] += 1
            self._handle(msg)


class VehicleLink:
    """The navigation side of the CAN link, for the frame loop.

    ``send_command`` once per frame; ``latest_state()`` for the vehicle state and its validity;
    ``health()`` for the status socket. Use as ``async with VehicleLink(cfg) as link:``.
    """

    def __init__(
        self,
        cfg: CanConfig,
        codec: CanCodec | None = None,
        *,
        bus_factory: Callable[[CanConfig], can.BusABC] = open_bus,
        log_path: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg = cfg
        self.codec = codec or CanCodec(cfg.dbc or None)
        self._clock = clock
        self._ids = cfg.data_ids()
        # the first frame of each message carries counter 0
        self._counters = {COMMAND: e2e.COUNTER_MODULO - 1, STATUS: e2e.COUNTER_MODULO - 1}
        self.state_rx = ProtectedReceiver(
            STATE, cfg.state_data_id, cfg.e2e_params(), cfg.state_timeout_ms / 1000.0
        )
        self._latest: VcuState | None = None
        self._last_verdict: e2e.Verdict | None = None
        self._latest_rx: float | None = None
        self.counts: Counter[str] = Counter()
        self._state_frame_id = self.codec.frame_id(STATE)
        self.session = BusSession(
            cfg,
            self._on_message,
            bus_factory=bus_factory,
            log_path=log_path,
            clock=clock,
            name="nav",
            receive_ids=(self._state_frame_id,),
        )

    async def __aenter__(self) -> VehicleLink:
        await self.session.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.session.stop()

    async def wait_open(self, timeout_s: float) -> None:
        async with asyncio.timeout(timeout_s):
            await self.session.opened.wait()

    def _on_message(self, msg: can.Message, now: float) -> None:
        if msg.arbitration_id != self._state_frame_id or msg.is_extended_id:
            self.counts["rx_other"] += 1
            return
        data = bytes(msg.data)
        verdict = self.state_rx.on_frame(data, now)
        if verdict is not self._last_verdict:  # transitions only: a bad stream is 50 lines/s
            if verdict.accepted or verdict is e2e.Verdict.INITIAL:
                log.info("vcu_state_stream", verdict=verdict.value)
            else:
                log.warning("vcu_state_rejected", verdict=verdict.value)
            self._last_verdict = verdict
        if not verdict.accepted:
            return
        decoded = self.codec.decode(msg.arbitration_id, data)
        if decoded is None or decoded.out_of_range:
            self.counts["state_undecodable"] += 1
            log.warning("vcu_state_undecodable", out_of_range=decoded and decoded.out_of_range)
            return
        self._latest = VcuState.from_signals(decoded.signals)
        self._latest_rx = now

    def _send_protected(self, name: str, signals: Mapping[str, float | int | str]) -> bool:
        """Advance ``name``'s counter, encode strictly, send. An encoding error raises before
        the counter moves (nothing was sent); a refused frame still used its counter value, so
        the receiver sees the gap."""
        counter = e2e.next_counter(self._counters[name])
        data = self.codec.encode(name, signals, counter=counter, data_id=self._ids[name])
        self._counters[name] = counter
        msg = can.Message(arbitration_id=self.codec.frame_id(name), data=data, is_extended_id=False)
        return self.session.send(msg)

    def send_command(
        self, heading_deg: float, speed_mps: float, mode: str, stop_reason: str = "NONE"
    ) -> bool:
        """Advance the counter, encode strictly, send. Raises CanEncodeError for a value the DBC
        does not allow (nothing is sent then); returns False if the bus refused the frame."""
        return self._send_protected(
            COMMAND,
            {"Heading": heading_deg, "Speed": speed_mps, "Mode": mode, "StopReason": stop_reason},
        )

    def send_status(self, signals: Mapping[str, float | int | str]) -> bool:
        """Send NAV_Status; the caller passes the health signals (counters saturate at 65535)."""
        values = dict(signals)
        for key in ("FrameOverruns", "CanRejects"):
            if key in values and isinstance(values[key], int):
                values[key] = min(int(values[key]), 0xFFFF)
        return self._send_protected(STATUS, values)

    def latest_state(self, now: float | None = None) -> LatestState:
        t = self._clock() if now is None else now
        self.state_rx.observe(t)
        if self._latest is None or self._latest_rx is None:
            return LatestState(None, None, False, None)
        age = t - self._latest_rx
        return LatestState(self._latest, self._latest_rx, age <= self.state_rx.timeout_s, age)

    def rejected_states(self) -> int:
        c = self.state_rx.counts
        # start-up and re-synchronisation frames are not faults of the frame itself
        not_rejects = ("ok", "ok_some_lost", "timeout", "initial", "syncing")
        return sum(v for k, v in c.items() if k not in not_rejects)

    def health(self) -> dict[str, int]:
        """Flat counters for the status socket: bus events, tx/rx and every VCU_State verdict."""
        out: dict[str, int] = {}
        out.update(self.session.counts)
        out.update(self.counts)
        for k, v in self.state_rx.counts.items():
            out[f"vcu_state_{k}"] = v
        out["vcu_state_lost_frames"] = self.state_rx.lost_frames
        out["bus_open"] = int(self.session.bus_open)
        return out


def replay_log(path: str | Path, bus: can.BusABC, *, skip_s: float = 60.0) -> int:
    """Send the frames of a log (candump ``.log``, ``.asc``, ``.blf``...) onto ``bus`` at their
    recorded timing (blocking: run it in a thread from asyncio). Returns the frames sent."""
    sent = 0
    for msg in can.MessageSync(can.LogReader(str(path)), timestamps=True, skip=skip_s):
        if msg.is_error_frame:
            continue
        bus.send(msg)
        sent += 1
    return sent
