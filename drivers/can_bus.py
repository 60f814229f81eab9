"""The CAN bus as a device: python-can underneath, the one device lifecycle on top.

:class:`CanBusPort` is the transport: it opens the python-can bus that :class:`CanConfig`
describes, with a ``can.Notifier`` feeding an asyncio queue. :class:`BusSession` is the device:
its session feeds every received frame to a handler, reports error frames and bus-off, and lets
the lifecycle (:mod:`drivers.lifecycle`) close and reopen the bus with back-off. Sending is
immediate (:meth:`BusSession.send`); there is no periodic sender here: whoever sends decides the
rhythm, so a dead sender looks dead on the bus.

Receive times are the message timestamps python-can takes when it reads the frame (the kernel's
for socketcan), converted to the monotonic clock, not the moment the event loop gets round to it:
a stalled loop must not make a queued ``VCU_State`` look fresher than it is. They are whole
nanoseconds (:mod:`augv.core.timestamps`), and a :class:`FrameTap` attached to the session (a
recorder) hears every frame received and sent with the time the receiver was given and the time
the session handed it over.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import can

from augv.core.config import spec
from augv.core.errors import ConfigError, DeviceGone
from augv.core.log import get_logger
from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, STATE, STATUS
from augv.core.timestamps import whole_ns
from drivers.lifecycle import Backoff, Device, check_backoff

log = get_logger(__name__)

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
    echo_latency_ms: float = field(
        default=50.0,
        metadata=spec(
            min=5.0, max=1000.0,
            doc="a VCU_State may echo the command before the newest this long after it was sent",
        ),
    )
    backoff_initial_s: float = field(
        default=0.1, metadata=spec(min=0.01, max=60.0, doc="first reopen delay of a failed bus")
    )
    backoff_cap_s: float = field(default=5.0, metadata=spec(min=0.01, max=600.0))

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
        check_backoff(where, self.backoff_initial_s, self.backoff_cap_s)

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


# --- python-can workarounds ---------------------------------------------------------------------
# python-can's asyncio Notifier does not hand receive errors to its listeners when it reads the
# bus from the event loop (file-descriptor buses: socketcan, udp_multicast), and
# AsyncBufferedReader ignores errors: a bus that dies leaves the receiver waiting for ever and the
# bus is never reopened. Upstream: hardbyte/python-can#1865 ("Async notifier does not handle
# errors"; the thread reader's variant is #1912). The two subclasses below route the error into
# the receive queue. They rely on Notifier._rx_thread, Notifier._on_message_available,
# Notifier._on_error, Notifier._loop and AsyncBufferedReader.buffer, private parts of python-can
# 4.6 (pinned in pyproject.toml); tests/test_can_bus.py fails loudly if a new python-can changes
# them, or fixes #1865 so the workaround can go.


class _Reader(can.AsyncBufferedReader):
    """The notifier's asyncio buffer; errors of the receive side enter the same queue, so the
    receive loop sees a dead bus in order with its frames."""

    def on_error(self, exc: Exception) -> None:
        self.buffer.put_nowait(exc)  # type: ignore[arg-type]


class _Notifier(can.Notifier):
    """``can.Notifier`` whose file-descriptor reader reports errors to the listeners, as its
    thread reader already does (python-can#1865)."""

    def _rx_thread(self, bus: can.BusABC) -> None:
        # The base class hands the error to the listeners (on the loop), then re-raises it in
        # this thread, where nobody can handle it; the listeners' report is what counts.
        with contextlib.suppress(Exception):
            super()._rx_thread(bus)

    def _on_message_available(self, bus: can.BusABC) -> None:
        try:
            super()._on_message_available(bus)
        except Exception as exc:  # reported to the listeners: the session reopens the bus
            self.exception = exc
            with contextlib.suppress(Exception):
                loop = self._loop
                if loop is not None:
                    loop.remove_reader(bus.fileno())
            self._on_error(exc)


class BusError(DeviceGone):
    """The receive side of the bus failed (the interface went down, a socket error)."""

    kind = "bus_errors"
    event = "bus_error"


class FrameTap(Protocol):
    """Hears a bus session's frames in order: ``direction`` is ``rx`` (a frame handed to the
    receiver, or an error frame), ``tx`` (sent) or ``tx_refused`` (the bus refused it, or was
    not open). ``t`` is the frame's own time: when python-can received it (the receiver is
    given that), or when it was sent; ``heard_s`` when the session handed it over, on the event
    loop's clock. A received frame waits in python-can's queue until the loop gets to it, so a
    frame sent meanwhile has a later ``t``: the frames' own times are not in order, the times
    they were heard are. Called on the event loop: cheap, and never raising."""

    def frame(self, t: float, msg: can.Message, direction: str, heard_s: float) -> None: ...


_REOPEN = object()  # queued behind the received frames when the bus must be reopened


class CanBusPort:
    """The CAN bus as the lifecycle's transport: ``open`` makes the python-can bus with its
    notifier and receive queue, ``recv`` waits for the next frame (a dead bus raises
    :class:`~augv.core.errors.DeviceGone`), ``close`` shuts both down."""

    def __init__(
        self,
        cfg: CanConfig,
        *,
        bus_factory: Callable[[CanConfig], can.BusABC] = open_bus,
        receive_ids: tuple[int, ...] = (),
        name: str = "can",
    ) -> None:
        self.cfg = cfg
        self.name = name
        self._factory = bus_factory
        self._receive_ids = receive_ids
        self.bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self._reader: _Reader | None = None

    @property
    def is_open(self) -> bool:
        return self.bus is not None

    async def open(self) -> None:
        if self.bus is not None:
            return
        cfg = self.cfg
        try:
            bus = self._factory(cfg)
        except Exception as exc:  # python-can raises many types; every one is a failed open
            raise DeviceGone(
                f"{self.name}: cannot open {cfg.interface} channel {cfg.channel}: {exc!r}"
            ) from exc
        reader = _Reader()
        self._notifier = _Notifier(bus, [reader], timeout=0.05, loop=asyncio.get_running_loop())
        if cfg.interface == "socketcan" and self._receive_ids:
            # kernel filters: a busy vehicle bus never reaches this process's event loop
            bus.set_filters(
                [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in self._receive_ids]
            )
        self.bus, self._reader = bus, reader

    async def recv(self) -> can.Message:
        reader = self._reader
        if reader is None:
            raise DeviceGone(f"{self.name}: not open")
        item: object = await reader.get_message()
        if item is _REOPEN:
            raise DeviceGone(f"{self.name}: {TX_FAILURES_BEFORE_REOPEN} sends refused in a row")
        if isinstance(item, Exception):
            raise BusError(f"{self.name}: bus error: {item}") from item
        return item  # type: ignore[return-value]

    def request_reopen(self) -> None:
        """Make the session's next ``recv`` fail, in order behind the frames already queued."""
        if self._reader is not None:
            self._reader.buffer.put_nowait(_REOPEN)  # type: ignore[arg-type]

    async def close(self) -> None:
        bus, notifier = self.bus, self._notifier
        self.bus, self._notifier, self._reader = None, None, None
        if notifier is not None:
            # joining the notifier's thread blocks: not on the event loop
            await asyncio.shield(asyncio.to_thread(notifier.stop, 1.0))
        if bus is not None:
            with contextlib.suppress(Exception):
                bus.shutdown()


class BusSession(Device[can.Message]):
    """Keeps one bus open and feeds every received frame to ``on_frame(msg, rx_time)``; shared
    by the navigation link and the simulated VCU. ``rx_time`` is the host monotonic time at
    which python-can received the frame (its timestamp), not when the loop got to it.

    Counts (in ``health.counts``): ``rx_frames``, ``tx_frames``, ``tx_errors``,
    ``tx_bus_closed``, ``error_frames``, ``bus_off``, ``controller_restarts``, ``own_echoes``,
    ``reopens`` and the lifecycle's own. Start with :meth:`start`, stop with :meth:`stop`."""

    kind = "can"

    def __init__(
        self,
        cfg: CanConfig,
        on_frame: Callable[[can.Message, float], None],
        *,
        bus_factory: Callable[[CanConfig], can.BusABC] = open_bus,
        log_path: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        name: str = "can",
        receive_ids: tuple[int, ...] = (),
    ) -> None:
        port = CanBusPort(cfg, bus_factory=bus_factory, receive_ids=receive_ids, name=name)
        super().__init__(
            name,
            port,
            backoff=Backoff.from_config(cfg),
            clock=clock,
        )
        self.cfg = cfg
        self.port = port
        self._on_frame = on_frame
        self._logger: can.Listener | None = can.Logger(str(log_path)) if log_path else None
        self._task: asyncio.Task[None] | None = None
        self._tx_fail_run = 0
        # udp_multicast delivers this node's own frames back to it: they are recognised by
        # their bytes (protected frames differ frame to frame) and neither handled nor logged
        self._echo = cfg.interface == "udp_multicast"
        self._sent: dict[tuple[int, bytes], int] = {}
        self.opened = asyncio.Event()
        self.frame_tap: FrameTap | None = None  # a recorder, attached before start()
        self.last_tx_s: float | None = None  # when the last frame the bus took was sent

    @property
    def bus_open(self) -> bool:
        return self.port.is_open

    async def start(self) -> None:
        self._task = asyncio.create_task(self.run(), name=f"{self.name}-bus")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._logger is not None:
            self._logger.stop()
            self._logger = None

    def _opened(self) -> None:
        if self.health.connects > 1:
            self.counts["reopens"] += 1
        self._tx_fail_run = 0
        self._sent.clear()
        self.opened.set()

    def _closed(self) -> None:
        self.opened.clear()

    def send(self, msg: can.Message) -> bool:
        """Send one frame now; False (counted, logged, bus reopened after a run of refusals)
        if the bus refused it."""
        bus = self.port.bus
        if bus is None:
            if self.frame_tap is not None:
                now = whole_ns(self.clock())
                self.frame_tap.frame(now, msg, "tx_refused", now)
            self.counts["tx_bus_closed"] += 1
            return False
        try:
            bus.send(msg, timeout=0.0)
        except (can.CanError, OSError) as exc:
            if self.frame_tap is not None:
                now = whole_ns(self.clock())
                self.frame_tap.frame(now, msg, "tx_refused", now)
            self.counts["tx_errors"] += 1
            self._tx_fail_run += 1
            log.warning("can_send_failed", bus=self.name, error=str(exc), run=self._tx_fail_run)
            # One refused frame is a full queue; a run of them is a dead interface.
            if self._tx_fail_run >= TX_FAILURES_BEFORE_REOPEN:
                self.port.request_reopen()
            return False
        self._tx_fail_run = 0
        self.counts["tx_frames"] += 1
        self.last_tx_s = whole_ns(self.clock())
        if self.frame_tap is not None:
            self.frame_tap.frame(self.last_tx_s, msg, "tx", self.last_tx_s)
        if self._echo:
            key = (msg.arbitration_id, bytes(msg.data))
            self._sent[key] = self._sent.get(key, 0) + 1
            if len(self._sent) > 256:  # echoes that never came (a lost datagram)
                self._sent.pop(next(iter(self._sent)))
        if self._logger is not None:
            logged = msg.__copy__()
            logged.timestamp = time.time()
            logged.channel = self.cfg.channel
            logged.is_rx = False  # candump marks it T: this node sent it
            self._logger.on_message_received(logged)
        return True

    def _own_echo(self, msg: can.Message) -> bool:
        key = (msg.arbitration_id, bytes(msg.data))
        n = self._sent.get(key, 0)
        if n == 0:
            return False
        if n == 1:
            del self._sent[key]
        else:
            self._sent[key] = n - 1
        return True

    def _rx_time(self, msg: can.Message, now: float) -> float:
        """The monotonic time python-can received ``msg``: its (wall-clock) timestamp's age
        taken back from ``now``. A timestamp in the future or more than a second old (a clock
        step, a bus without timestamps) is not trusted: then ``now``."""
        stamp = msg.timestamp
        if not stamp:
            return now
        age = time.time() - stamp
        return now - age if 0.0 <= age <= 1.0 else now

    async def _session(self) -> None:
        self._set_state("open")
        while True:
            msg = await self.port.recv()
            if self._echo and not msg.is_error_frame and self._own_echo(msg):
                self.counts["own_echoes"] += 1
                continue
            if self._logger is not None:
                msg.channel = self.cfg.channel
                self._logger.on_message_received(msg)
            if msg.is_error_frame:
                if self.frame_tap is not None:
                    now_ns = whole_ns(self.clock())
                    self.frame_tap.frame(now_ns, msg, "rx", now_ns)
                self.counts["error_frames"] += 1
                if msg.arbitration_id & CAN_ERR_RESTARTED:
                    self.counts["controller_restarts"] += 1
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self.counts["bus_off"] += 1
                    raise DeviceGone(f"{self.name}: bus-off")
                continue
            self.counts["rx_frames"] += 1
            now = self.clock()
            rx_time = whole_ns(self._rx_time(msg, now))
            if self.frame_tap is not None:
                self.frame_tap.frame(rx_time, msg, "rx", whole_ns(now))
            self._publish(msg, rx_time)
            try:
                self._on_frame(msg, rx_time)
            except Exception:
                # A bug in frame handling must not end reception, nor close the bus: it is
                # logged with its traceback and counted, and the next frame is handled as usual.
                # A frame lost this way shows up as a stale VCU_State, which the frame loop
                # turns into a stop.
                self.counts["internal_errors"] += 1
                log.exception("can_frame_handler_failed", bus=self.name)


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
