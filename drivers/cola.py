"""The CoLa A/B TCP session for SICK LMS1xx/5xx/TiM scanners.

Sequence, run again in full after every reconnect (a power-cycled or re-cabled device has
forgotten the session):

1. connect, log in (``sMN SetAccessMode``). No answer: the same port is asked ``sRN
   DeviceIdent`` in the other dialect; an answer there means the device speaks the other CoLa
   on this port (a port set to CoLa A when B is configured, a unit left in the other mode):
   the session ends naming it (``cola_wrong_dialect``, ``health.detail["dialect"]``), or, with
   ``switch_dialect``, the device is switched to the configured one with ``sWN EIHstCola``
   in its own dialect, as sick_scan_xd does;
2. ``sRN DeviceIdent``: the model and firmware, in the health and the log;
3. optionally ``sWN LMDscandatacfg`` (RSSI channel, time block), ``sMN LMCstartmeas``;
4. poll the measuring state until the device is ready (``sRN SCdevicestate`` until 1, or
   ``sRN STlms`` until 7 where SCdevicestate is unknown), every ``ready_poll_s`` for up to
   ``ready_timeout_s`` (an LMS1xx takes tens of seconds from power-on): the state is in the
   health (``warming_up``, ``detail["device_state"]``), and the stream's liveness clock
   starts only once the device is measuring;
5. ``sMN Run``, ``sEN LMDscandata 1``, then every ``sSN LMDscandata``.

A method is answered ``sAN`` (done, with its result) or ``sMA`` (accepted); both are taken.
An ``sFA`` answer is logged with its code and meaning and ends the session; one to
``LMCstartmeas`` names the model and the configuration that avoids it (``start_measurement =
false``: the TiM240 measures without it). A dead socket or a stream silent for
``stream_timeout_s`` closes the connection and reconnects after a capped exponential
back-off. A clean stop (the task cancelled) sends ``sEN LMDscandata 0`` and ``sMN
LMCstopmeas`` as the reference drivers do, bounded by ``stop_timeout_s``.

Every scan's device status is read (:func:`augv.core.protocols.cola.status_meaning`): an
error is a fault in the health and its scans are not handed on while it holds; a pollution
warning is logged and shown (:mod:`drivers.laser_status`).

The u16 telegram counter and the u32 µs clock wrap; they are unwrapped (in the scan's
``extra``) per connection: a reconnect may be to a device that rebooted, so the unwrapped values
start again from the raw ones. A telegram repeating the previous one's bytes is dropped. A
scan's ``host_time`` is the clock read right after the read that completed its telegram.

What is published follows the family's stream decoder
(:class:`augv.core.streams.cola.ColaStream`), fed every chunk and session event the lifecycle
hears (a switch to the other dialect too: a ``dialect`` event); the driver keeps what needs a
clock or the socket (the requests and their answers, the timeouts, the clean stop). The dialect
is the configuration's ``protocol`` as one object (:func:`augv.core.protocols.cola.dialect`).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from augv.core.config import spec
from augv.core.errors import DeviceError, DeviceRefused, DeviceTimeout
from augv.core.log import get_logger
from augv.core.protocols import cola as C
from augv.core.protocols.cola import u8, u16, u32
from augv.core.protocols.scan import Scan
from augv.core.streams.base import DeviceStatus, Event, Withheld
from augv.core.streams.cola import ColaStream, Reply
from drivers.laser_status import StatusLatch
from drivers.lifecycle import Backoff, Device, check_backoff
from drivers.transport import TcpTransport, Transport

log = get_logger(__name__)


@dataclass(frozen=True)
class ColaConfig:
    """``[lasers.<name>]`` for a CoLa scanner (example in docs/sick.md)."""

    host: str = field(default="192.168.0.1", metadata=spec(doc="scanner address"))
    port: int = field(default=2112, metadata=spec(min=1, max=65535, doc="2111 A/B, 2112 B"))
    protocol: str = field(default="b", metadata=spec(choices=tuple(C.DIALECTS)))
    name: str = field(default="cola", metadata=spec(doc="name in log events"))
    access_level: int = field(default=3, metadata=spec(min=1, max=255))
    password: int = field(
        default=C.PASSWORD_AUTHORIZED_CLIENT, metadata=spec(min=0, max=0xFFFFFFFF)
    )
    configure: bool = field(default=True, metadata=spec(doc="write LMDscandatacfg"))
    start_measurement: bool = field(
        default=True,
        metadata=spec(doc="send LMCstartmeas; false for models that refuse it (TiM240)"),
    )
    switch_dialect: bool = field(
        default=False,
        metadata=spec(doc="switch a device speaking the other CoLa (sWN EIHstCola)"),
    )
    remission: bool = field(default=True, metadata=spec(doc="ask for the RSSI channel"))
    time_block: bool = field(default=True, metadata=spec(doc="ask for the device time"))
    connect_timeout_s: float = field(default=5.0, metadata=spec(min=0.01, max=120.0))
    reply_timeout_s: float = field(default=5.0, metadata=spec(min=0.01, max=120.0))
    ready_timeout_s: float = field(
        default=60.0,
        metadata=spec(min=0.0, max=600.0, doc="wait this long for the measuring state"),
    )
    ready_poll_s: float = field(default=0.5, metadata=spec(min=0.01, max=10.0))
    stream_timeout_s: float = field(default=1.0, metadata=spec(min=0.01, max=60.0))
    stop_timeout_s: float = field(
        default=1.0, metadata=spec(min=0.01, max=30.0, doc="a clean stop waits this long")
    )
    backoff_initial_s: float = field(default=0.2, metadata=spec(min=0.001, max=10.0))
    backoff_cap_s: float = field(default=5.0, metadata=spec(min=0.001, max=120.0))

    @property
    def dialect(self) -> C.Dialect:
        """The dialect ``protocol`` names."""
        return C.dialect(self.protocol)

    @property
    def family(self) -> str:
        """The protocol family of its bytes (augv.core.families): ``cola-a``/``cola-b``."""
        return self.dialect.family

    def check(self, where: str) -> None:
        check_backoff(where, self.backoff_initial_s, self.backoff_cap_s)


class ColaDriver(Device[Scan]):
    """One CoLa scanner on one TCP (or other byte) transport; :meth:`run` until cancelled.
    ``latest`` is the newest scan, ``on_message`` (if given) is called with each; ``health``
    says what happened (``detail``: ``model``, ``device_state``, ``device_status``, ``fault``,
    ``dialect``); ``last_refusal`` is the newest ``sFA`` (or refused log-in)."""

    kind = "cola"

    def __init__(
        self,
        cfg: ColaConfig,
        *,
        transport: Transport | None = None,
        on_message: Callable[[Scan], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(
            cfg.name,
            transport or TcpTransport(cfg.host, cfg.port, cfg.name, cfg.connect_timeout_s),
            backoff=Backoff.from_config(cfg),
            on_message=on_message,
            clock=clock,
        )
        self.cfg = cfg
        self.transport: Transport
        self.last_refusal: DeviceRefused | None = None
        self.configured = cfg.dialect
        self.dialect = self.configured  # the one spoken now (another one only while switching)
        self.model: str | None = None
        self.status = StatusLatch(self.health, self.kind)
        self.stream: ColaStream = ColaStream(self.configured)
        self._queue: list[Event] = []  # what the decoder gave, not yet taken

    def _opened(self) -> None:
        # the decoder started afresh at the open: its dialect, counters, duplicate check
        self.dialect = self.configured
        self._queue.clear()
        self.status.reset()
        log.info("cola_session", device=self.cfg.name, host=self.cfg.host, port=self.cfg.port)

    def _refused(self, step: str, code: int | None, meaning: str) -> DeviceRefused:
        exc = DeviceRefused(step, code, meaning)
        self.last_refusal = exc
        log.error(
            "cola_refused",
            device=self.cfg.name,
            step=step,
            code=code,
            meaning=meaning,
            model=self.model,
        )
        return exc

    # --- telegrams ---------------------------------------------------------------------------

    def _use(self, dialect: C.Dialect) -> None:
        """Speak ``dialect`` from now on (its decoder too: the ``dialect`` session event)."""
        self.dialect = dialect
        self._queue.clear()
        self._session_event("dialect", dialect.name)

    async def _next_event(self, timeout_s: float, step: str) -> Event:
        """The decoder's next event (a device status goes into the health at once)."""
        try:
            async with asyncio.timeout(timeout_s):
                while not self._queue:
                    for ev in await self._receive_events(65536):
                        if type(ev) is DeviceStatus:
                            self.status.update(ev.level, ev.meaning, ev.raw)
                        else:
                            self._queue.append(ev)
        except TimeoutError:
            raise DeviceTimeout(step) from None
        return self._queue.pop(0)

    async def _call(
        self,
        kind: str,
        name: str,
        args: tuple[C.Arg, ...],
        want: str,
        *,
        quiet: bool = False,
        hint: str = "",
    ) -> C.Telegram:
        """Send a request and wait for the answer ``want name`` (for a method also ``sMA``,
        its acknowledgement); sFA -> DeviceRefused (logged, unless ``quiet``; ``hint`` is
        added to its meaning)."""
        await self.transport.write(self.dialect.request(kind, name, *args))
        step = f"{kind} {name}"
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.cfg.reply_timeout_s
        while True:
            ev = await self._next_event(max(0.0, deadline - loop.time()), step)
            if type(ev) is not Reply:
                continue  # no scan is published before the session streams
            tg = ev.telegram
            if isinstance(tg, C.ColaError):
                meaning = tg.meaning + (f"; {hint}" if hint else "")
                if quiet:
                    raise DeviceRefused(step, tg.code, meaning)
                raise self._refused(step, tg.code, meaning)
            if tg.name == name and (tg.kind == want or (want == "sAN" and tg.kind == "sMA")):
                if tg.kind == "sMA":
                    self.counts["method_accepted"] += 1
                return tg
            self.counts["stray_telegrams"] += 1

    # --- the session -------------------------------------------------------------------------

    async def _session(self) -> None:
        cfg = self.cfg
        self._set_state("login")
        await self._login()
        await self._identify()
        if cfg.configure:
            self._set_state("configuring")
            rem, tim = int(cfg.remission), int(cfg.time_block)
            # output channel (2), remission, resolution, unit, encoder (2), position, name,
            # comment, time, output interval (every scan)
            args = (u8(1, "02X"), u8(0, "02X"), u8(rem), u8(0), u8(0), u8(0, "02X"),
                    u8(0, "02X"), u8(0), u8(0), u8(0), u8(tim), u16(1, "+d"))
            await self._call("sWN", "LMDscandatacfg", args, "sWA")
        measuring = streaming = False
        try:
            if cfg.start_measurement:
                self._set_state("starting_measurement")
                hint = (
                    f"the {self.model or 'device'} refuses LMCstartmeas: set "
                    "start_measurement = false (it measures without it)"
                )
                tg = await self._call("sMN", "LMCstartmeas", (), "sAN", hint=hint)
                if tg.kind == "sAN" and C.first_uint(tg) != 0:  # 0 = measurement started
                    raise self._refused("sMN LMCstartmeas", None, "start of measurement refused")
                measuring = True
            await self._wait_ready()
            if cfg.configure or cfg.start_measurement:
                tg = await self._call("sMN", "Run", (), "sAN")
                if tg.kind == "sAN" and C.first_uint(tg) != 1:  # 1 = parameters taken over
                    raise self._refused("sMN Run", None, "Run refused")
            self._set_state("starting")
            await self._call("sEN", "LMDscandata", (u8(1),), "sEA")
            streaming = True
            await self._stream()
        except asyncio.CancelledError:
            if measuring or streaming:
                await self._clean_stop(streaming)
            raise

    async def _login(self) -> None:
        cfg = self.cfg
        try:
            tg = await self._access()
        except DeviceTimeout:
            other = self.configured.other
            if not await self._speaks(other):
                raise
            self.health.detail["dialect"] = other.name
            said = (
                f"the device speaks {other.label} on this port, not the configured "
                f"{self.configured.label}"
            )
            if not cfg.switch_dialect:
                log.error(
                    "cola_wrong_dialect", device=cfg.name, speaks=other.name,
                    configured=cfg.protocol
                )
                raise self._refused(
                    "dialect",
                    None,
                    f'{said}: set protocol = "{other.name}", or switch_dialect = true to switch '
                    "the device (sWN EIHstCola)",
                ) from None
            await self._switch_dialect(other)
            tg = await self._access()
        if tg.kind == "sAN" and C.first_uint(tg) != 1:
            raise self._refused("sMN SetAccessMode", None, "log-in refused (wrong password?)")

    async def _access(self) -> C.Telegram:
        cfg = self.cfg
        return await self._call(
            "sMN",
            "SetAccessMode",
            (u8(cfg.access_level, "02X"), u32(cfg.password, "08X")),
            "sAN",
        )

    async def _speaks(self, dialect: C.Dialect) -> bool:
        """Whether the device answers a request in ``dialect``: ``sRN DeviceIdent`` written
        in it, any telegram (or sFA) framed and parsed in it within the reply timeout. The
        session speaks ``dialect`` from then on (it ends when it does not)."""
        self._use(dialect)
        await self.transport.write(dialect.request("sRN", "DeviceIdent"))
        try:
            async with asyncio.timeout(self.cfg.reply_timeout_s):
                while True:
                    if any(type(ev) is Reply for ev in await self._receive_events(65536)):
                        return True
        except TimeoutError:
            return False

    async def _switch_dialect(self, other: C.Dialect) -> None:
        """Log in in the device's dialect and have it switch to the configured one."""
        cfg = self.cfg
        log.warning("cola_switching_dialect", device=cfg.name, speaks=other.name,
                    to=cfg.protocol)
        self._use(other)
        try:
            await self._access()
            value = self.configured.eihstcola
            await self._call("sWN", "EIHstCola", (u8(value),), "sWA")
        finally:
            self._use(self.configured)
        self.health.detail["dialect"] = cfg.protocol
        self.health.detail["dialect_switched_from"] = other.name
        log.info("cola_dialect_switched", device=cfg.name, to=cfg.protocol)

    async def _identify(self) -> None:
        """``sRN DeviceIdent``: the model in the health and the log. A device that does not
        answer it is not refused for that: the model stays unknown."""
        try:
            tg = await self._call("sRN", "DeviceIdent", (), "sRA", quiet=True)
        except (DeviceRefused, DeviceTimeout) as exc:
            log.warning("cola_device_unidentified", device=self.cfg.name, error=str(exc))
            return
        ident = C.parse_device_ident(tg)
        if ident is None:
            log.warning("cola_device_unidentified", device=self.cfg.name, error="unreadable")
            return
        self.model, version = ident
        self.health.detail["model"] = self.model
        self.health.detail["firmware"] = version
        log.info("cola_device", device=self.cfg.name, model=self.model, firmware=version)

    async def _wait_ready(self) -> None:
        """Poll the measuring state until the device is ready, for up to ``ready_timeout_s``
        (SCdevicestate, or STlms where the device does not know SCdevicestate)."""
        cfg = self.cfg
        self._set_state("warming_up")
        loop = asyncio.get_running_loop()
        started = loop.time()
        var, ready_value, states = "SCdevicestate", 1, C.SC_DEVICE_STATES
        while True:
            try:
                tg = await self._call("sRN", var, (), "sRA", quiet=True)
            except DeviceRefused as exc:
                if var == "SCdevicestate":
                    var, ready_value, states = "STlms", 7, C.STLMS_STATES
                    continue
                log.warning("cola_state_unknown", device=cfg.name, error=str(exc))
                return  # the device knows neither: nothing to wait for
            value = C.first_uint(tg, 1 if var == "SCdevicestate" else 2)
            words = states.get(value, "unknown") if value is not None else "unreadable"
            self.health.detail["device_state"] = f"{var} {value} ({words})"
            waited = loop.time() - started
            if value == ready_value:
                log.info("cola_ready", device=cfg.name, state=var, waited_s=round(waited, 3))
                return
            if var == "SCdevicestate" and value == 2:
                raise self._refused(f"sRN {var}", None, "the device reports its error state")
            if waited >= cfg.ready_timeout_s:
                raise DeviceTimeout(f"{var} still {value} ({words}) after {cfg.ready_timeout_s} s")
            self.counts["state_polls"] += 1
            await asyncio.sleep(cfg.ready_poll_s)

    async def _stream(self) -> None:
        cfg = self.cfg
        self._set_state("streaming")
        log.info("cola_streaming", device=cfg.name, protocol=cfg.protocol)
        first = True
        loop = asyncio.get_running_loop()
        # liveness is per scan: other telegrams (or unusable scans) do not keep a stream alive
        deadline = loop.time() + cfg.stream_timeout_s
        while True:
            ev = await self._next_event(max(0.0, deadline - loop.time()), "stream silent")
            kind = type(ev)
            if kind is Reply:
                if isinstance(ev.telegram, C.ColaError):
                    raise self._refused("stream", ev.telegram.code, ev.telegram.meaning)
                self.counts["stray_telegrams"] += 1
                continue
            if kind is not Scan and kind is not Withheld:
                continue  # the telegram's fields (for augv decode's records)
            # a scan of a faulted device still proves the stream alive
            deadline = loop.time() + cfg.stream_timeout_s
            self.health.rejects = self.rejects
            if kind is Withheld:
                self.counts["scans_withheld"] += 1
                continue
            self.counts["scans"] += 1
            if first:
                first = False
                log.info("cola_first_scan", device=cfg.name, beams=ev.n_beams)
            self._publish(ev, ev.host_time)

    async def _clean_stop(self, streaming: bool) -> None:
        """Stop the stream and the measurement, as the reference drivers do on shutdown;
        bounded by ``stop_timeout_s``, and never in the way of the cancellation."""
        cfg = self.cfg
        self._set_state("stopping")
        try:
            async with asyncio.timeout(cfg.stop_timeout_s):
                if streaming:
                    await self._call("sEN", "LMDscandata", (u8(0),), "sEA", quiet=True)
                await self._access()
                await self._call("sMN", "LMCstopmeas", (), "sAN", quiet=True)
            log.info("cola_stopped", device=cfg.name)
        except (TimeoutError, DeviceError, OSError) as exc:
            log.warning("cola_stop_incomplete", device=cfg.name, error=str(exc) or repr(exc))

    @property
    def rejects(self) -> dict[str, int]:
        """The decoder's rejects by reason since the driver started (across reconnects)."""
        return self.stream.rejects
