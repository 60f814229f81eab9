"""The GPS driver task: a transport in, the newest fix (with its host receive time) out.

A :class:`~drivers.lifecycle.Device`: its session feeds every byte to the pure stream decoder of
its family (:class:`augv.core.streams.nmea.NmeaStream`) with the host's monotonic time of
arrival and publishes each fix it gives; the lifecycle closes, backs off and reopens when the
device goes away (EOF, EIO, reset; see :mod:`drivers.transport`), and at the session's end the
decoder gives the cycle still open and discards its partial line. A
device that stays open but sends nothing for ``reopen_after_silent_s`` is treated as gone too (a
TCP converter whose far side died without a FIN, a wedged USB adapter); TCP keepalive catches a
dead peer on its own as well.

Baud hunting, as gpsd does (its serial.c ``gpsd_next_hunt_setting``): on a serial port, when no
checksum-valid sentence arrives within ``hunt_after_s`` (gpsd: 3 s) at the current rate, the
next rate is tried: the configured one first, then 4800 (NMEA's standard rate), 9600, 19200,
38400, 57600, 115200, round and round; the rate found is logged (``gps_baud_found``) and tried
first after a reconnect. ``baud_hunt = false`` forces the configured rate. The sentence bound
is gpsd's ``NMEA_MAX`` (:data:`~augv.core.protocols.nmea.MAX_SENTENCE`).

The published stream: every fix the decoder gives, in order. A fix with ``revision > 0``
refines one already published (same UTC ``time_us``; a sentence of that cycle came late) and
keeps the ``host_time`` of the first publication, since its data is no fresher: consumers key
fixes by ``(time_us, revision)`` and let the higher revision replace the lower. The driver does
not judge staleness: the supervisor compares ``latest.host_time`` with its own clock and stops
the vehicle on a stale input.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

from augv.core.config import spec
from augv.core.errors import ConfigError, DeviceGone
from augv.core.log import get_logger
from augv.core.protocols.nmea import MAX_SENTENCE, GpsFix
from augv.core.streams.base import Event
from augv.core.streams.nmea import NmeaStream
from drivers.lifecycle import Backoff, Device, check_backoff
from drivers.transport import SerialTransport, Transport, TransportConfig, open_transport

log = get_logger(__name__)

RECENT_FIXES = 64
"""Fixes kept for :meth:`GpsDriver.wait_fix` (6 s at 10 Hz)."""
HUNT_RATES = (4800, 9600, 19200, 38400, 57600, 115200)
"""The rates tried after the configured one: NMEA's 4800 first, then those receivers use."""


@dataclass(frozen=True)
class GpsConfig:
    """``[gps]`` of the main configuration; see docs/gps.md for an example."""

    transport: TransportConfig = field(
        default_factory=lambda: TransportConfig(kind="serial", port="/dev/ttyUSB0", baudrate=9600)
    )
    backoff_initial_s: float = field(default=0.1, metadata=spec(min=0.001, max=60.0))
    backoff_cap_s: float = field(default=5.0, metadata=spec(min=0.001, max=600.0))
    silence_s: float = field(
        default=2.0, metadata=spec(min=0.1, max=600.0, doc="log gps_silent after this long")
    )
    reopen_after_silent_s: float = field(
        default=10.0,
        metadata=spec(min=0.0, max=3600.0, doc="close and reopen after this much silence; 0 never"),
    )
    max_sentence: int = field(default=MAX_SENTENCE, metadata=spec(min=82, max=4096))
    baud_hunt: bool = field(
        default=True, metadata=spec(doc="try other rates when none is right; false: fixed rate")
    )
    hunt_after_s: float = field(
        default=3.0,
        metadata=spec(min=0.1, max=600.0, doc="no valid sentence this long: the next rate"),
    )
    reject_log_s: float = field(
        default=10.0, metadata=spec(min=0.1, max=3600.0, doc="log new rejects at most this often")
    )

    family: ClassVar[str] = "nmea"  # the protocol family of its bytes (augv.core.families)

    def check(self, where: str) -> None:
        check_backoff(where, self.backoff_initial_s, self.backoff_cap_s)
        if 0 < self.reopen_after_silent_s < self.silence_s:
            raise ConfigError(
                f"{where}: key 'reopen_after_silent_s' = {self.reopen_after_silent_s!r} is "
                f"invalid: allowed is 0 (never) or a number >= silence_s ({self.silence_s})"
            )


class GpsDriver(Device[GpsFix]):
    """Run with ``await driver.run()`` (cancel to stop); read ``latest`` / ``latest_valid``."""

    kind = "gps"

    def __init__(
        self,
        cfg: GpsConfig | None = None,
        *,
        transport: Transport | None = None,
        on_message: Callable[[GpsFix], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        cfg = cfg or GpsConfig()
        transport = transport or open_transport(cfg.transport)
        super().__init__(
            transport.name,
            transport,
            backoff=Backoff.from_config(cfg),
            on_message=on_message,
            clock=clock,
        )
        self.cfg = cfg
        self.transport: Transport = transport
        self.stream: NmeaStream = NmeaStream(cfg.max_sentence)
        self.latest_valid: GpsFix | None = None
        self._recent: deque[GpsFix] = deque(maxlen=RECENT_FIXES)
        self._handed_out = 0  # fixes returned by wait_fix so far
        self._updated = asyncio.Event()
        self._rejects_logged: dict[str, int] = {}
        self._rejects_logged_at: float | None = None
        self._good_baud: int | None = None  # the rate the last hunt found

    async def wait_fix(self, timeout_s: float) -> GpsFix:
        """The fix published after the one this method returned last (the first fix on the
        first call): every fix in order, none skipped when one read completes two, waiting up
        to ``timeout_s`` for it (raises TimeoutError). A caller more than
        :data:`RECENT_FIXES` behind continues with the oldest still held."""
        async with asyncio.timeout(timeout_s):
            while self._handed_out >= self.health.messages:
                self._updated.clear()
                await self._updated.wait()
        behind = self.health.messages - self._handed_out
        if behind > len(self._recent):
            log.warning("gps_wait_fix_behind", skipped=behind - len(self._recent))
            behind = len(self._recent)
            self._handed_out = self.health.messages - behind
        self._handed_out += 1
        return self._recent[-behind]

    def _fix(self, fix: GpsFix) -> None:
        if fix.valid:
            self.latest_valid = fix
        self._recent.append(fix)
        self._publish(fix, fix.host_time)
        self._updated.set()

    def _heard(self, events: list[Event]) -> None:
        for fix in events:  # the cycle still open when the session closed
            self._fix(fix)

    def _closed(self) -> None:
        self._log_rejects(self.clock(), force=True)

    def _hunt_rates(self) -> list[int]:
        """The rates to try, in order (the one found last first); empty: no hunting (a fixed
        rate, or a transport without a line speed)."""
        if not self.cfg.baud_hunt or not isinstance(self.transport, SerialTransport):
            return []
        order: list[int] = []
        for b in (self._good_baud, self.cfg.transport.baudrate, *HUNT_RATES):
            if b is not None and b not in order:
                order.append(b)
        return order

    async def _session(self) -> None:
        name = self.name
        loop = asyncio.get_running_loop()
        rates = self._hunt_rates()
        hunt_i = 0
        hunting = bool(rates)
        hunt_deadline = 0.0
        if hunting:
            self._set_state("baud_search")
            await self.transport.set_baudrate(rates[0])  # type: ignore[attr-defined]
            hunt_deadline = loop.time() + self.cfg.hunt_after_s
        else:
            self._set_state("streaming")
        sentences = self.stream.sentences
        silent = False
        last_data = loop.time()
        reopen_s = self.cfg.reopen_after_silent_s
        while True:
            wait = self.cfg.silence_s
            if hunting:
                wait = max(0.0, min(wait, hunt_deadline - loop.time()))
            try:
                # asyncio.timeout, not wait_for: on 3.11 wait_for can swallow a cancellation
                async with asyncio.timeout(wait):
                    fixes = await self._receive_events()
            except TimeoutError:
                if hunting and loop.time() >= hunt_deadline:
                    hunt_i = (hunt_i + 1) % len(rates)
                    hunt_deadline = await self._next_rate(rates[hunt_i])
                    continue
                quiet = loop.time() - last_data
                if reopen_s > 0 and quiet >= reopen_s:
                    # Open but mute this long: a dead TCP peer keepalive has not caught yet, a
                    # wedged adapter. Reopening costs nothing if the receiver is merely off.
                    raise DeviceGone(f"{name}: silent for {quiet:.1f} s") from None
                if not silent and quiet >= self.cfg.silence_s:
                    # Present but mute: a receiver powered down behind its USB adapter. The
                    # supervisor sees the fix age grow and acts on it.
                    log.warning("gps_silent", device=name, for_s=self.cfg.silence_s)
                    self._set_state("silent")
                    silent = True
                continue
            last_data = loop.time()
            now = self.rx_s
            if silent:
                log.info("gps_talking_again", device=name)
                self._set_state("baud_search" if hunting else "streaming")
                silent = False
            for fix in fixes:
                self._fix(fix)
            self.health.rejects = self.stream.rejects
            self._log_rejects(now)
            if hunting and self.stream.sentences > sentences:
                hunting = False  # a checksum-valid sentence: this is the rate
                self._good_baud = rates[hunt_i]
                self.health.detail["baudrate"] = rates[hunt_i]
                log.info("gps_baud_found", device=name, baudrate=rates[hunt_i])
                self._set_state("streaming")
            elif hunting and loop.time() >= hunt_deadline:
                hunt_i = (hunt_i + 1) % len(rates)
                hunt_deadline = await self._next_rate(rates[hunt_i])

    async def _next_rate(self, baud: int) -> float:
        """Switch the port to ``baud``; the loop time by which it must have proven itself.
        A partial line at the old rate is noise: the decoder drops it at the change of speed
        (the lifecycle's ``baud`` event)."""
        self.counts["baud_changes"] += 1
        log.info("gps_baud_trying", device=self.name, baudrate=baud)
        await self.transport.set_baudrate(baud)  # type: ignore[attr-defined]
        return asyncio.get_running_loop().time() + self.cfg.hunt_after_s

    def _log_rejects(self, now: float, force: bool = False) -> None:
        """Rejected input as one event with the new counts by reason, rate-limited: a noisy line
        must not flood the journal, nor go unnoticed."""
        last = self._rejects_logged_at
        if not force and last is not None and now - last < self.cfg.reject_log_s:
            return
        counts = self.stream.rejects
        new = {k: v - self._rejects_logged.get(k, 0) for k, v in counts.items()}
        new = {k: v for k, v in new.items() if v}
        if new:
            log.warning("gps_rejects", device=self.name, new=new, total=dict(counts))
            self._rejects_logged = dict(counts)
            self._rejects_logged_at = now
