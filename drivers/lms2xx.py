"""The LMS2xx serial driver: an asyncio state machine over a :class:`SerialTransport`.

Sequence, run again from the top after any timeout and after the device vanishes:

1. find the scanner's baud rate: at each candidate rate (the last good one first, then 9600,
   19200, 38400, 500 k) send "stop streaming" (a command sent while it streams cuts the current
   scan short, so stopping comes before anything else) and accept the rate on an ACK or a
   CRC-valid telegram;
2. read the type (0x3A): the model is in the health and the log, and what the model does not
   support is not asked (the 211/221/291-S14 units refuse the variant command); set the variant
   (field and resolution); read the configuration (0x74): its measuring mode says how many bits
   of each value are range, its availability flags whether every scan carries a real-time
   index byte, and every scan is decoded with both; set the millimetre unit in installation
   mode if needed (a configuration write, 0x77, takes up to ``config_timeout_s`` = 15 s, as
   sicktoolbox's CONFIG_MESSAGE_TIMEOUT and gearbox allow, and is not sent again while the
   scanner writes its flash);
3. switch both ends to the line's baud rate (38400 on RS-232, 500 k on RS-422: see
   :class:`Lms2xxConfig`) and check the scanner answers there;
4. start streaming and publish every scan; no complete scan for the stream timeout (at least
   ``stream_timeout_s``, and at least two scan telegrams' time at the line's baud rate)
   restarts the sequence.

A NAK (bad CRC at the scanner) is answered by waiting >= 30 ms and sending again; a 0x92
(incorrect command) ends the session at once with an error naming the command. The status
byte of every reply and scan is read (:func:`augv.core.protocols.lms2xx.status_meaning`): an
error is a fault in the health and no scan is handed on while it holds; pollution is logged
and shown (:mod:`drivers.laser_status`). A scan's ``host_time`` is the clock read right after
the read that completed its telegram.

What is published follows the family's stream decoder
(:class:`augv.core.streams.lms2xx.Lms2xxStream`), fed every chunk and session event the
lifecycle hears: the driver keeps what needs a clock or the line (the requests and their
answers, the timeouts, the quiet line, the baud search) and publishes the scans it gives.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

from augv.core.config import spec
from augv.core.errors import ConfigError, DeviceRefused, DeviceTimeout
from augv.core.log import get_logger
from augv.core.protocols import lms2xx as L
from augv.core.protocols.scan import Scan
from augv.core.streams.base import DeviceStatus, Event, Withheld
from augv.core.streams.lms2xx import Lms2xxStream, Reply
from drivers.laser_status import StatusLatch
from drivers.lifecycle import Backoff, Device, check_backoff
from drivers.transport import SerialTransport

log = get_logger(__name__)

BAUD_SEARCH = (9600, 19200, 38400, 500000)
LINE_BAUD = {"unknown": 38400, "rs232": 38400, "rs422": 500000}
"""The line speed by the line: 500 kBd works only over RS-422 with a suitable adapter; over
RS-232 the scanner acknowledges the switch and the line is dead until it is power-cycled. A
line the configuration does not name is taken for RS-232."""
# a read timeout firing this much after it was due means the loop was held up, not that the
# line was watched and found quiet
LATE_WAKEUP_S = 0.005


@dataclass(frozen=True)
class Lms2xxConfig:
    """``[lasers.<name>]`` for an LMS2xx (example in docs/sick.md)."""

    port: str = field(default="/dev/ttyUSB0", metadata=spec(doc="serial device path"))
    name: str = field(default="lms2xx", metadata=spec(doc="name in log events"))
    line: str = field(
        default="unknown",
        metadata=spec(
            choices=("unknown", "rs232", "rs422"),
            doc="500 kBd needs RS-422; unknown: 38400 unless baudrate says otherwise",
        ),
    )
    baudrate: int | None = field(
        default=None,
        metadata=spec(
            choices=(9600, 19200, 38400, 500000),
            doc="default: 500000 on RS-422, else 38400; 500000 names an RS-422 line",
        ),
    )
    angle_deg: int = field(default=180, metadata=spec(choices=(100, 180)))
    resolution_cdeg: int = field(default=50, metadata=spec(choices=(25, 50, 100)))
    unit: str = field(default="mm", metadata=spec(choices=("mm", "cm")))
    ack_timeout_s: float = field(
        default=0.2, metadata=spec(min=0.06, max=5.0, doc="ACK due within 60 ms; margin")
    )
    reply_timeout_s: float = field(
        default=3.5, metadata=spec(min=0.1, max=30.0, doc="a mode change can take 3 s")
    )
    config_timeout_s: float = field(
        default=15.0,
        metadata=spec(min=0.1, max=120.0, doc="a configuration write (0x77) can take 15 s"),
    )
    retries: int = field(default=3, metadata=spec(min=1, max=20))
    nak_wait_s: float = field(default=0.03, metadata=spec(min=0.03, max=1.0))
    quiet_gap_s: float = field(
        default=0.03, metadata=spec(min=0.001, max=1.0, doc="silence that ends a cut telegram")
    )
    baud_settle_s: float = field(default=0.02, metadata=spec(min=0.0, max=1.0))
    stream_timeout_s: float = field(default=0.5, metadata=spec(min=0.05, max=30.0))
    backoff_initial_s: float = field(default=0.1, metadata=spec(min=0.001, max=10.0))
    backoff_cap_s: float = field(default=5.0, metadata=spec(min=0.001, max=60.0))

    family: ClassVar[str] = "lms2xx"  # the protocol family of its bytes (augv.core.families)

    @property
    def line_baudrate(self) -> int:
        """The speed the session runs at: ``baudrate``, or the line's default (an unknown
        line is taken for RS-232: 38400)."""
        return LINE_BAUD[self.line] if self.baudrate is None else self.baudrate

    def check(self, where: str) -> None:
        check_backoff(where, self.backoff_initial_s, self.backoff_cap_s)
        if self.line_baudrate == 500000 and self.line == "rs232":
            raise ConfigError(
                f"{where}: key 'baudrate' = 500000 is invalid on line = {self.line!r}: 500 kBd "
                "works only over RS-422 (over RS-232 the scanner's line goes dead until it is "
                'power-cycled): set line = "rs422" for an RS-422 adapter, or a baudrate of '
                "9600, 19200 or 38400"
            )
        if (self.angle_deg, self.resolution_cdeg) not in L.VARIANTS:
            raise ConfigError(
                f"{where}: angle_deg = {self.angle_deg} with resolution_cdeg = "
                f"{self.resolution_cdeg} is invalid: allowed are "
                + ", ".join(f"{a}/{r}" for a, r in sorted(L.VARIANTS))
            )


class Lms2xxDriver(Device[Scan]):
    """One LMS2xx on one serial transport; :meth:`run` until cancelled. ``latest`` is the newest
    scan, ``on_message`` (if given) is called with each; ``health`` says what happened."""

    kind = "lms2xx"

    def __init__(
        self,
        cfg: Lms2xxConfig,
        *,
        transport: SerialTransport | None = None,
        on_message: Callable[[Scan], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(
            cfg.name,
            transport or SerialTransport(cfg.port, BAUD_SEARCH[0], name=cfg.name),
            backoff=Backoff.from_config(cfg),
            on_message=on_message,
            clock=clock,
        )
        self.cfg = cfg
        self.transport: SerialTransport
        self.stream: Lms2xxStream = Lms2xxStream()
        self._events: list[Event] = []  # what the decoder gave, not yet taken
        self._last_good_baud: int | None = None
        self.measuring_mode: int | None = None  # from the scanner's 0xF4 reply
        self.realtime_indices: bool | None = None  # from the 0xF4 reply's availability
        self.model: str | None = None  # from the 0xBA reply
        self.status = StatusLatch(self.health, self.kind)

    def _opened(self) -> None:
        self._flush_input()
        self.status.reset()
        log.info("lms2xx_opened", device=self.cfg.name, port=self.cfg.port)

    async def _session(self) -> None:
        await self._find_baud()
        await self._configure()
        await self._switch_baud()
        await self._stream()

    # --- reading -----------------------------------------------------------------------------

    async def _next_event(self, deadline: float) -> Event | None:
        """The decoder's next event before ``deadline`` (loop time), or None at the
        deadline."""
        loop = asyncio.get_running_loop()
        while not self._events:
            left = deadline - loop.time()
            if left <= 0:
                return None
            wait = min(left, self.cfg.quiet_gap_s)
            started = loop.time()
            try:
                # asyncio.timeout, not wait_for: on 3.11 wait_for can swallow a cancellation
                # that arrives as the read completes, and the driver would never stop
                async with asyncio.timeout(wait):
                    events = await self._receive_events(4096)
            except TimeoutError:
                if self.stream.pending and wait >= self.cfg.quiet_gap_s:
                    await self._quiet_line(loop.time() - started - wait)
                continue
            self._take(events)
        return self._events.pop(0)

    def _take(self, events: list[Event]) -> None:
        """The decoder's events: each device status into the health at once, the rest queued
        for the session."""
        for ev in events:
            if type(ev) is DeviceStatus:
                self.status.update(ev.level, ev.meaning, ev.raw)
            else:
                self._events.append(ev)

    def _heard(self, events: list[Event]) -> None:
        self._take(events)  # what an expired telegram's bytes still held

    async def _quiet_line(self, late_s: float) -> None:
        """The read timed out with a partial telegram pending. The line only counts as quiet
        (the telegram cut short: :meth:`L.Framer.expire`) if nothing is waiting to be read and
        the loop woke on time: a loop blocked past the timeout has not watched the line."""
        # let whatever woke with us run first (a stalled loop wakes many at once)
        await asyncio.sleep(0)
        events = await self._read_ready()
        if events is not None:
            self.counts["late_reads"] += 1
            self._take(events)
            return
        if late_s > min(self.cfg.quiet_gap_s / 2, LATE_WAKEUP_S):
            self.counts["late_wakeups"] += 1
            return  # watch the line for another quiet gap before giving up on the telegram
        # the decoder gives up on the telegram (its events: :meth:`_heard`)
        self._input_expired()

    async def _read_ready(self) -> list[Event] | None:
        """What is already waiting on the port, through the decoder, without waiting for more
        (None: nothing waits). The transport's read tries the descriptor before it waits, so
        a zero timeout returns waiting bytes and times out otherwise."""
        try:
            async with asyncio.timeout(0):
                return await self._receive_events(4096)
        except TimeoutError:
            return None

    def _flush_input(self) -> None:
        """What was read before now is no answer to what comes (the decoder starts afresh at
        the session's ``open`` and at every ``baud`` event)."""
        self._events.clear()

    # --- commands ----------------------------------------------------------------------------

    async def _command(
        self,
        request: bytes,
        step: str,
        probe: bool = False,
        reply_timeout_s: float | None = None,
        resend_after_ack: bool = True,
    ) -> L.Reply | None:
        """Send ``request`` until its reply (cmd + 0x80) arrives; the reply, decoded. NAK ->
        wait, resend; no ACK in time -> resend; ``retries`` exhausted ->
        DeviceTimeout; 0x92 -> DeviceRefused naming the command. After the ACK the reply is
        waited for ``reply_timeout_s`` (default the section's), and, without
        ``resend_after_ack``, not asked for again (a flash write is not restarted). With
        ``probe`` (baud search) one attempt, unless a NAK or a streamed telegram proves the
        rate right: then ``retries``."""
        loop = asyncio.get_running_loop()
        cmd = request[4]
        want = cmd + 0x80
        attempts = 1 if probe else self.cfg.retries
        attempt = 0
        while attempt < attempts:
            attempt += 1
            await self.transport.write(request)
            self.counts["requests"] += 1
            # what came before the request is not its answer, and the next 06/15 is
            if self._events:
                self.counts["stale_events"] += len(self._events)
                self._events.clear()
            self.stream.expect_answer()
            acked = False
            deadline = loop.time() + self.cfg.ack_timeout_s
            while True:
                ev = await self._next_event(deadline)
                if ev is None:
                    break
                if isinstance(ev, L.Nak):
                    # the scanner heard us at this rate but our CRC was bad: send it again
                    self.counts["naks"] += 1
                    log.info("lms2xx_nak", device=self.cfg.name, step=step, attempt=attempt)
                    attempts = max(attempts, self.cfg.retries)
                    await asyncio.sleep(self.cfg.nak_wait_s)
                    break
                if isinstance(ev, L.Ack):
                    if not acked:
                        acked = True
                        wait = (
                            self.cfg.reply_timeout_s
                            if reply_timeout_s is None
                            else (reply_timeout_s)
                        )
                        deadline = loop.time() + wait
                    continue
                if not isinstance(ev, Reply):
                    continue  # no scan is published before the session streams
                if ev.telegram.cmd == want:
                    return ev.reply
                if ev.telegram.cmd == L.CMD_INCORRECT:
                    self.counts["incorrect_command"] += 1
                    log.error(
                        "lms2xx_incorrect_command",
                        device=self.cfg.name,
                        step=step,
                        command=f"0x{cmd:02X}",
                        model=self.model,
                    )
                    raise DeviceRefused(
                        step,
                        cmd,
                        f"the scanner answers 0x92: command 0x{cmd:02X} is incorrect "
                        "for it (not supported by this model or in this mode)",
                    )
                if probe:
                    # a scan streamed at this rate proves the rate: worth sending again
                    attempts = max(attempts, self.cfg.retries)
                self.counts["stray_telegrams"] += 1
            if acked and not resend_after_ack:
                break
        raise DeviceTimeout(step)

    async def _mode(self, request: bytes, step: str, probe: bool = False) -> None:
        reply = await self._command(request, step, probe)
        if not isinstance(reply, L.ModeReply) or not reply.ok:
            log.warning("lms2xx_mode_refused", device=self.cfg.name, step=step, reply=repr(reply))
            raise DeviceTimeout(f"{step} refused")

    async def _find_baud(self) -> None:
        self._set_state("baud_search")
        order: list[int] = []
        for b in (self._last_good_baud, self.cfg.line_baudrate, *BAUD_SEARCH):
            if b is not None and b not in order:
                order.append(b)
        for baud in order:
            await self.transport.set_baudrate(baud)
            self._flush_input()
            try:
                await self._mode(L.request_stop_stream(), f"probe {baud}", probe=True)
            except DeviceTimeout:
                continue
            self._last_good_baud = baud
            log.info("lms2xx_baud_found", device=self.cfg.name, baudrate=baud)
            return
        raise DeviceTimeout("baud search")

    async def _configure(self) -> None:
        self._set_state("configuring")
        cfg = self.cfg
        await self._identify()
        if self.model is not None and not L.supports_variant(self.model):
            log.warning(
                "lms2xx_variant_skipped",
                device=cfg.name,
                model=self.model,
                reason="the model refuses the variant command 0x3B; its own field is used",
                angle_deg=cfg.angle_deg,
                resolution_cdeg=cfg.resolution_cdeg,
            )
        else:
            reply = await self._command(
                L.request_variant(cfg.angle_deg, cfg.resolution_cdeg), "variant"
            )
            if not isinstance(reply, L.VariantReply) or not reply.ok:
                raise DeviceTimeout("variant refused")
        conf = await self._command(L.encode(L.CMD_CONFIG_READ), "config read")
        if not isinstance(conf, L.ConfigReply):
            raise DeviceTimeout("config read unreadable")
        self._take_config(conf)
        unit = int(L.Unit.MM if cfg.unit == "mm" else L.Unit.CM)
        if conf.unit != unit:
            await self._mode(L.request_installation_mode(), "installation mode")
            block = bytearray(conf.block)
            block[L.CONFIG_UNIT_INDEX] = unit
            # the scanner writes its flash: up to 15 s, and a second request would not help
            written = await self._command(
                L.encode(L.CMD_CONFIG_WRITE, bytes(block)),
                "config write",
                reply_timeout_s=cfg.config_timeout_s,
                resend_after_ack=False,
            )
            if not isinstance(written, L.ConfigReply) or not written.ok:
                raise DeviceTimeout("config write refused")
            self._take_config(written)
            await self._mode(L.request_stop_stream(), "back to polling")
        log.info(
            "lms2xx_configured",
            device=cfg.name,
            model=self.model,
            angle_deg=cfg.angle_deg,
            resolution_cdeg=cfg.resolution_cdeg,
            unit=cfg.unit,
            measuring_mode=self.measuring_mode,
            realtime_indices=self.realtime_indices,
        )

    async def _identify(self) -> None:
        """The type (0x3A) -> ``model`` (health and log). A scanner that refuses it (0x92)
        stays of unknown model, and every command is tried."""
        try:
            reply = await self._command(L.request_type(), "type")
        except DeviceRefused:
            log.warning("lms2xx_model_unknown", device=self.cfg.name)
            return
        if isinstance(reply, L.TypeReply):
            self.model = reply.text
            self.health.detail["model"] = reply.text
            log.info("lms2xx_model", device=self.cfg.name, model=reply.text)

    def _take_config(self, conf: L.ConfigReply) -> None:
        self._take_measuring_mode(conf)
        self.realtime_indices = conf.realtime_indices
        self.health.detail["realtime_indices"] = conf.realtime_indices

    def _take_measuring_mode(self, conf: L.ConfigReply) -> None:
        """Scans are decoded in the scanner's own measuring mode (13, 14 or 15 range bits: the
        decoder took it from the reply); a mode the decoder does not know is refused, not
        guessed at."""
        if L.range_bits(conf.measuring_mode) is None:
            log.error(
                "lms2xx_measuring_mode_unsupported",
                device=self.cfg.name,
                measuring_mode=conf.measuring_mode,
            )
            raise DeviceTimeout(f"measuring mode {conf.measuring_mode:#x} not decoded")
        self.measuring_mode = conf.measuring_mode
        self.health.detail["measuring_mode"] = conf.measuring_mode

    async def _switch_baud(self) -> None:
        target = self.cfg.line_baudrate
        if self.transport.baudrate == target:
            return
        self._set_state("baud_switch")
        await self._mode(L.request_baud(target), f"baud {target}")
        await self.transport.set_baudrate(target)
        # the scanner switches once its reply has left: give it that moment
        await asyncio.sleep(self.cfg.baud_settle_s)
        self._flush_input()
        self._last_good_baud = target
        await self._mode(L.request_stop_stream(), f"check {target}")
        log.info("lms2xx_baud_switched", device=self.cfg.name, baudrate=target)

    def stream_timeout_s(self) -> float:
        """No complete scan for this long ends the stream: at least ``stream_timeout_s``, and
        at least two scan telegrams' line time (a 361-value scan takes 0.76 s at 9600 baud)."""
        n = self.cfg.angle_deg * 100 // self.cfg.resolution_cdeg + 1
        frame_s = (2 * n + 10) * 10 / self.transport.baudrate
        return max(self.cfg.stream_timeout_s, 2.0 * frame_s)

    async def _stream(self) -> None:
        self._set_state("starting")
        await self._mode(L.request_stream(), "start stream")
        self._set_state("streaming")
        log.info("lms2xx_streaming", device=self.cfg.name, baudrate=self.transport.baudrate)
        loop = asyncio.get_running_loop()
        timeout_s = self.stream_timeout_s()
        first = True
        # liveness is per scan: ACKs, stray telegrams or noise do not keep a stream alive
        deadline = loop.time() + timeout_s
        while True:
            ev = await self._next_event(deadline)
            if ev is None:
                self.counts["stream_stalls"] += 1
                raise DeviceTimeout("stream silent")
            kind = type(ev)
            if kind is Reply:
                self.counts["stray_telegrams"] += 1
            if kind is not Scan and kind is not Withheld:
                continue
            # a scan of a faulted scanner still proves the stream alive
            deadline = loop.time() + timeout_s
            self.health.rejects = self.rejects
            if kind is Withheld:
                self.counts["scans_withheld"] += 1
                continue
            self.counts["scans"] += 1
            if first:
                first = False
                log.info("lms2xx_first_scan", device=self.cfg.name, beams=ev.n_beams)
            self._publish(ev, ev.host_time)

    @property
    def rejects(self) -> dict[str, int]:
        """The decoder's rejects by reason since the driver started."""
        return self.stream.rejects
