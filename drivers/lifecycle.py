"""The one device lifecycle: a device is a session over a transport.

Every driver (GPS, LMS2xx, CoLa, the CAN bus, the raw recorder) is a :class:`Device`. Its
:meth:`Device.run` is written once, here, the way python-can writes ``BusABC.recv`` once and each
interface overrides only ``_recv_internal``: a driver overrides only :meth:`Device._session`, the
protocol it speaks over an open transport, and optionally the :meth:`Device._opened` and
:meth:`Device._closed` hooks. ``run`` does the rest, identically for every device:

1. open the transport; a failure is counted (``open_failures``), logged, and retried after the
   next back-off delay;
2. run the session until it raises. A :class:`~augv.core.errors.DeviceError` is counted under its
   ``kind`` (``device_gone``, ``timeouts``, ``device_errors``) and logged; any other exception is a
   bug in the driver, logged with its traceback and counted as ``internal_errors`` — the device is
   reopened either way, never lost. A session that returns is treated as a lost device;
3. close the transport, honour a pending cancellation, wait the next delay, go to 1.

The back-off is one capped exponential sequence (:class:`Backoff`: ``backoff_initial_s`` doubling
up to ``backoff_cap_s``, the same two keys in every driver's section) that restarts from the
beginning when a session publishes its first message — not merely when the transport opens,
because a re-enumerating USB adapter or a booting scanner can accept a connection and then die.

Health is one record, :class:`Health`: the state of the session, connects, the host time of the
last message, and counters by reason. The supervisor reads it to tell OK from STALE or FAULT.
The transport is injected the same way everywhere: ``Driver(cfg, transport=...)``, built from the
driver's configuration when not given.

Receiving is written once too: a byte driver reads through :meth:`Device._receive`, which stamps
the chunk with the device clock in whole nanoseconds (``rx_s``, :mod:`augv.core.timestamps`) and
hands chunk and time to the device's :class:`Tap` when one is attached (a recorder). The tap also
hears the session: each open of the transport and each change of state (``closed``,
``streaming``, ...), each change of a serial line's speed, each partial telegram a driver gave
up on because the line went quiet, each change of dialect, and each failure, in the order they
happened. A driver's decoding is its family's pure stream decoder (``stream``,
:mod:`augv.core.streams`), and the lifecycle gives it exactly what the tap hears, in the same
calls (:meth:`Device._receive_events`, :meth:`Device._session_event`): what the driver publishes
is what that decoder gives, and a replay of the tap's recording through the same decoder gives
the same.

Cancellation ends ``run`` (the transport is closed in a ``finally``). Python 3.11's
``asyncio.wait_for`` can swallow a cancellation inside a transport; :func:`honour_cancellation`
re-raises it, so a driver whose loop catches device errors cannot reconnect for ever.
"""

from __future__ import annotations

import abc
import asyncio
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

from augv.core.errors import ConfigError, DeviceError, DeviceGone
from augv.core.log import get_logger
from augv.core.streams.base import Event, StreamDecoder
from augv.core.timestamps import whole_ns

log = get_logger(__name__)

M = TypeVar("M")


class Port(Protocol):
    """What the lifecycle needs of a transport: a name, open and close. Byte transports
    (:mod:`drivers.transport`) and the CAN bus (:mod:`drivers.can_bus`) are ports."""

    name: str

    async def open(self) -> None: ...

    async def close(self) -> None: ...

    @property
    def is_open(self) -> bool: ...


class Tap(Protocol):
    """Hears a device: every chunk it reads and every session event, in order, each with its
    host time. Called on the device's own task: it must be cheap and must not raise."""

    def chunk(self, t: float, data: bytes) -> None: ...

    def event(self, t: float, kind: str, value: str) -> None:
        """``kind`` is ``open`` (the transport opened; ``value`` the connect count), ``state``
        (``value`` the new state), ``baud`` (the line's new speed: a serial driver starts its
        framer afresh), ``expire`` (the driver gave up on a partial telegram: the line went
        quiet), ``dialect`` (a CoLa driver speaks ``value``, ``a`` or ``b``, from now on) or
        ``error`` (``value`` what failed: an open, a session)."""


class Backoff:
    """Capped exponential delays: initial, initial*factor, ... up to cap. Deterministic (no
    jitter): one vehicle has one of each device, so there is no herd to spread out, and tests
    can assert the sequence."""

    def __init__(self, initial_s: float = 0.1, factor: float = 2.0, cap_s: float = 5.0) -> None:
        if initial_s <= 0 or factor < 1 or cap_s < initial_s:
            raise ValueError(f"bad backoff initial={initial_s} factor={factor} cap={cap_s}")
        self.initial_s = initial_s
        self.factor = factor
        self.cap_s = cap_s
        self._next = initial_s

    @classmethod
    def from_config(cls, cfg: object) -> Backoff:
        """From a driver section's ``backoff_initial_s`` and ``backoff_cap_s``."""
        return cls(cfg.backoff_initial_s, 2.0, cfg.backoff_cap_s)  # type: ignore[attr-defined]

    def next_delay(self) -> float:
        delay = self._next
        self._next = min(self._next * self.factor, self.cap_s)
        return delay

    def reset(self) -> None:
        self._next = self.initial_s


def check_backoff(where: str, initial_s: float, cap_s: float) -> None:
    """The check every driver section makes of its two back-off keys."""
    if cap_s < initial_s:
        raise ConfigError(
            f"{where}: key 'backoff_cap_s' = {cap_s!r} is invalid: allowed is a number >= "
            f"backoff_initial_s ({initial_s})"
        )


@dataclass
class Health:
    """A device's health: one record, the same for every device.

    ``state`` is ``closed``, ``opening`` or a state the session names (``baud_search``,
    ``login``, ``streaming``, …). ``last_message_time`` is the host monotonic time of the newest
    message the device published; ``counts`` counts events by reason (``open_failures``,
    ``device_gone``, ``timeouts``, ``device_errors``, ``internal_errors``, ``on_message_errors``
    and the driver's own, such as ``scans`` or ``stream_stalls``); ``rejects`` are the decoder's
    rejected inputs by reason; ``last_error`` is the text of the newest failure; ``detail`` holds
    facts a driver learnt about its device (measuring mode, model)."""

    name: str
    state: str = "closed"
    connects: int = 0
    messages: int = 0
    last_message_time: float | None = None
    last_error: str | None = None
    counts: Counter[str] = field(default_factory=Counter)
    rejects: dict[str, int] = field(default_factory=dict)
    detail: dict[str, object] = field(default_factory=dict)

    def snapshot(self) -> dict[str, object]:
        """A JSON-ready copy, for the status socket and the logs."""
        return {
            "name": self.name,
            "state": self.state,
            "connects": self.connects,
            "messages": self.messages,
            "last_message_time": self.last_message_time,
            "last_error": self.last_error,
            "counts": dict(self.counts),
            "rejects": dict(self.rejects),
            "detail": dict(self.detail),
        }


def honour_cancellation() -> None:
    """Raise CancelledError if this task was asked to stop and an await inside the transport
    lost the request (3.11's ``asyncio.wait_for`` can swallow one)."""
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError


class Device(abc.ABC, Generic[M]):
    """A session over a transport, supervised by :meth:`run` (see the module docstring).

    ``kind`` prefixes the device's log events (``gps_connected``, ``lms2xx_device_gone``);
    ``latest`` is the newest message; ``on_message`` (if given) is called with each one after
    ``latest`` and the health are updated."""

    kind = "device"

    def __init__(
        self,
        name: str,
        transport: Port,
        *,
        backoff: Backoff,
        on_message: Callable[[M], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.name = name
        self.transport = transport
        self.backoff = backoff
        self.on_message = on_message
        self.clock = clock
        self.health = Health(name)
        self.latest: M | None = None
        self._flowing = False  # a message was published in this session
        self.tap: Tap | None = None  # a recorder, attached before run()
        self.stream: StreamDecoder | None = None  # a byte driver's decoder (set by the driver)
        self.rx_s: float = math.nan  # receive time of the newest chunk (:meth:`_receive`)

    @property
    def counts(self) -> Counter[str]:
        """The health record's counters (a shorthand for ``health.counts``)."""
        return self.health.counts

    # --- what a driver overrides -------------------------------------------------------------

    @abc.abstractmethod
    async def _session(self) -> None:
        """Speak the device's protocol over the open transport until it fails: raise a
        :class:`~augv.core.errors.DeviceError` (or let one from the transport through)."""

    def _opened(self) -> None:
        """Called once the transport is open, before the session (reset per-connection state)."""

    def _closed(self) -> None:
        """Called after the transport was closed (note the loss)."""

    def _heard(self, events: list[Event]) -> None:
        """What the stream decoder gave at a session event (an expired telegram's bytes, the
        GPS cycle open when the session closed); a driver with such events takes them here."""

    # --- for the session ---------------------------------------------------------------------

    def _set_state(self, state: str) -> None:
        if state != self.health.state:
            self.health.state = state
            self._session_event("state", state)

    async def _receive(self, max_bytes: int = 4096) -> bytes:
        """One chunk from the byte transport; its receive time is ``rx_s`` from now on (the
        device clock in whole nanoseconds), and the tap, if any, records both."""
        data: bytes = await self.transport.read(max_bytes)  # type: ignore[attr-defined]
        now = self.rx_s = whole_ns(self.clock())
        self.health.counts["bytes_in"] += len(data)
        if self.tap is not None:
            self.tap.chunk(now, data)
        return data

    async def _receive_events(self, max_bytes: int = 4096) -> list[Event]:
        """One chunk, as :meth:`_receive`, through the stream decoder: what it gives, each
        message stamped with the chunk's ``rx_s``."""
        data = await self._receive(max_bytes)
        assert self.stream is not None, "a driver that decodes sets its stream"
        return self.stream.feed(data, self.rx_s)

    def _publish(self, msg: M, now: float) -> None:
        """Hand out one message: ``latest``, health, back-off reset on the session's first one,
        then the consumer (whose bug is logged and counted, and never stops the device)."""
        self.latest = msg
        self.health.messages += 1
        self.health.last_message_time = now
        if not self._flowing:
            self._flowing = True
            self.backoff.reset()
        if self.on_message is None:
            return
        try:
            self.on_message(msg)
        except Exception as exc:
            self.health.counts["on_message_errors"] += 1
            log.exception(f"{self.kind}_on_message_failed", device=self.name, error=repr(exc))

    def _session_event(self, kind: str, value: str) -> None:
        """A session event (:meth:`Tap.event`): for the tap, if any, at the device clock, and
        for the stream decoder, whose events go to :meth:`_heard`."""
        if self.tap is not None:
            self.tap.event(whole_ns(self.clock()), kind, value)
        if self.stream is not None:
            got = self.stream.session(kind, value)
            if got:
                self._heard(got)

    def _baud_changed(self, baudrate: int) -> None:
        self._session_event("baud", str(baudrate))

    def _input_expired(self) -> None:
        """The driver gave up on the partial telegram its framer held (the line went quiet, a
        judgement on the driver's own clock): the tap hears it, so a replay gives up on it at
        the same point of the stream."""
        self._session_event("expire", "quiet line")

    def _failed(self, exc: BaseException, counter: str) -> None:
        self.health.counts[counter] += 1
        self.health.last_error = str(exc) or type(exc).__name__
        self._session_event("error", f"{counter}: {self.health.last_error}")

    # --- the lifecycle, written once ---------------------------------------------------------

    async def run(self) -> None:
        """Open, run the session, recover; until cancelled."""
        kind, name = self.kind, self.name
        if hasattr(self.transport, "on_baudrate"):
            self.transport.on_baudrate = self._baud_changed
        try:
            while True:
                self._set_state("opening")
                try:
                    await self.transport.open()
                except DeviceError as exc:
                    self._failed(exc, "open_failures")
                    self._set_state("closed")
                    delay = self.backoff.next_delay()
                    log.warning(f"{kind}_open_failed", device=name, error=str(exc), retry_s=delay)
                    await asyncio.sleep(delay)
                    continue
                self.health.connects += 1
                self._flowing = False
                self._session_event("open", str(self.health.connects))
                log.info(f"{kind}_connected", device=name, connects=self.health.connects)
                try:
                    self._opened()
                    await self._session()
                    raise DeviceGone(f"{name}: session ended")
                except DeviceError as exc:
                    self._failed(exc, exc.kind)
                    log.warning(
                        f"{kind}_{exc.event}",  # gps_device_gone, cola_timeout, ...
                        device=name,
                        error=str(exc),
                        state=self.health.state,
                    )
                except Exception as exc:  # a driver bug: logged, counted, the device reopened
                    self._failed(exc, "internal_errors")
                    log.exception(f"{kind}_internal_error", device=name, error=repr(exc))
                await self.transport.close()
                self._set_state("closed")
                self._closed()
                honour_cancellation()
                delay = self.backoff.next_delay()
                log.info(f"{kind}_reconnecting", device=name, after_s=delay)
                await asyncio.sleep(delay)
        finally:
            await self.transport.close()
            self._set_state("closed")
