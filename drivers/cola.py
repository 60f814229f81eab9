"""The CoLa A/B TCP session for SICK LMS1xx/5xx/TiM scanners.

Sequence, run again in full after every reconnect (a power-cycled or re-cabled device has
forgotten the session): connect, log in (``sMN SetAccessMode``), write the scan configuration
(``sWN LMDscandatacfg``), ``sMN LMCstartmeas``, ``sMN Run``, ``sEN LMDscandata 1``, then publish
every ``sSN LMDscandata``. An ``sFA`` answer is logged with its code and meaning and ends the
session. A dead socket or a stream silent for ``stream_timeout_s`` closes the connection and
reconnects after a capped exponential back-off, so a device that takes a minute to boot is
retried calmly rather than in a busy loop.

The u16 telegram counter and the u32 µs clock wrap; the driver unwraps both (in the scan's
``extra``) per connection: a reconnect may be to a device that rebooted, so the unwrapped values
start again from the raw ones. A telegram repeating the previous one's bytes is dropped.
"""

from __future__ import annotations

import asyncio
import dataclasses
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from augv.core.config import spec
from augv.core.errors import DeviceRefused, DeviceTimeout
from augv.core.log import get_logger
from augv.core.protocols import cola as C
from augv.core.protocols.scan import CounterUnwrapper, Scan
from drivers.lifecycle import Backoff, Device, check_backoff
from drivers.transport import TcpTransport, Transport

log = get_logger(__name__)


@dataclass(frozen=True)
class ColaConfig:
    """``[lasers.<name>]`` for a CoLa scanner (example in docs/sick.md)."""

    host: str = field(default="192.168.0.1", metadata=spec(doc="scanner address"))
    port: int = field(default=2112, metadata=spec(min=1, max=65535, doc="2111 A/B, 2112 B"))
    protocol: str = field(default="b", metadata=spec(choices=("a", "b")))
    name: str = field(default="cola", metadata=spec(doc="name in log events"))
    access_level: int = field(default=3, metadata=spec(min=1, max=255))
    password: int = field(
        default=C.PASSWORD_AUTHORIZED_CLIENT, metadata=spec(min=0, max=0xFFFFFFFF)
    )
    configure: bool = field(default=True, metadata=spec(doc="write LMDscandatacfg"))
    remission: bool = field(default=True, metadata=spec(doc="ask for the RSSI channel"))
    time_block: bool = field(default=True, metadata=spec(doc="ask for the device time"))
    connect_timeout_s: float = field(default=5.0, metadata=spec(min=0.01, max=120.0))
    reply_timeout_s: float = field(default=5.0, metadata=spec(min=0.01, max=120.0))
    stream_timeout_s: float = field(default=1.0, metadata=spec(min=0.01, max=60.0))
    backoff_initial_s: float = field(default=0.2, metadata=spec(min=0.001, max=10.0))
    backoff_cap_s: float = field(default=5.0, metadata=spec(min=0.001, max=120.0))

    def check(self, where: str) -> None:
        check_backoff(where, self.backoff_initial_s, self.backoff_cap_s)


class ColaDriver(Device[Scan]):
    """One CoLa scanner on one TCP (or other byte) transport; :meth:`run` until cancelled.
    ``latest`` is the newest scan, ``on_message`` (if given) is called with each; ``health``
    says what happened; ``last_refusal`` is the newest ``sFA`` (or refused log-in)."""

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
        self._framer: C.FramerA | C.FramerB = self._new_framer()
        self._queue: list[bytes] = []
        self._tcount = CounterUnwrapper(16)
        self._clock_us = CounterUnwrapper(32)
        self._last_payload: bytes | None = None
        self._old_rejects: Counter[str] = Counter()

    def _new_framer(self) -> C.FramerA | C.FramerB:
        return C.FramerA() if self.cfg.protocol == "a" else C.FramerB()

    def _opened(self) -> None:
        self._old_rejects.update(self._framer.rejects)
        self._framer = self._new_framer()
        self._queue.clear()
        # a reconnect may be to a rebooted device: a fresh counter is no wrap of the old one
        self._tcount = CounterUnwrapper(16)
        self._clock_us = CounterUnwrapper(32)
        self._last_payload = None
        log.info("cola_session", device=self.cfg.name, host=self.cfg.host, port=self.cfg.port)

    def _refused(self, step: str, code: int | None, meaning: str) -> DeviceRefused:
        exc = DeviceRefused(step, code, meaning)
        self.last_refusal = exc
        log.error("cola_refused", device=self.cfg.name, step=step, code=code, meaning=meaning)
        return exc

    # --- telegrams ---------------------------------------------------------------------------

    def _encode(self, kind: str, name: str, a_args: list[str], b_args: bytes) -> bytes:
        if self.cfg.protocol == "a":
            return C.encode_a(kind, name, *a_args)
        return C.encode_b(kind, name, b_args)

    def _parse(self, payload: bytes) -> C.Telegram | C.ColaError | None:
        return C.parse_a(payload) if self.cfg.protocol == "a" else C.parse_b(payload)

    async def _next_payload(self, timeout_s: float, step: str) -> bytes:
        try:
            async with asyncio.timeout(timeout_s):
                while not self._queue:
                    self._queue.extend(self._framer.feed(await self._receive(65536)))
        except TimeoutError:
            raise DeviceTimeout(step) from None
        return self._queue.pop(0)

    async def _call(
        self, kind: str, name: str, a_args: list[str], b_args: bytes, want: str
    ) -> C.Telegram:
        """Send a request and wait for the answer ``want name``; sFA -> DeviceRefused."""
        await self.transport.write(self._encode(kind, name, a_args, b_args))
        step = f"{kind} {name}"
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.cfg.reply_timeout_s
        while True:
            payload = await self._next_payload(max(0.0, deadline - loop.time()), step)
            tg = self._parse(payload)
            if isinstance(tg, C.ColaError):
                raise self._refused(step, tg.code, tg.meaning)
            if tg is None:
                self.counts["unparsable"] += 1
                continue
            if tg.kind == want and tg.name == name:
                return tg
            self.counts["stray_telegrams"] += 1

    @staticmethod
    def _first_int(tg: C.Telegram) -> int | None:
        if isinstance(tg.args, bytes):
            return tg.args[0] if tg.args else None
        return C.parse_number(tg.args[0]) if tg.args else None

    async def _session(self) -> None:
        cfg = self.cfg
        self._set_state("login")
        tg = await self._call(
            "sMN",
            "SetAccessMode",
            [f"{cfg.access_level:02X}", f"{cfg.password:08X}"],
            struct.pack(">BI", cfg.access_level, cfg.password),
            "sAN",
        )
        if self._first_int(tg) != 1:
            raise self._refused("sMN SetAccessMode", None, "log-in refused (wrong password?)")
        if cfg.configure:
            self._set_state("configuring")
            rem, tim = int(cfg.remission), int(cfg.time_block)
            a_args = ["01", "00", str(rem), "0", "0", "00", "00", "0", "0", "0", str(tim), "+1"]
            b_args = struct.pack(">BBBBBBBBBBBH", 1, 0, rem, 0, 0, 0, 0, 0, 0, 0, tim, 1)
            await self._call("sWN", "LMDscandatacfg", a_args, b_args, "sWA")
            tg = await self._call("sMN", "LMCstartmeas", [], b"", "sAN")
            if self._first_int(tg) != 0:  # 0 = measurement started
                raise self._refused("sMN LMCstartmeas", None, "start of measurement refused")
            tg = await self._call("sMN", "Run", [], b"", "sAN")
            if self._first_int(tg) != 1:  # 1 = parameters taken over
                raise self._refused("sMN Run", None, "Run refused")
        self._set_state("starting")
        await self._call("sEN", "LMDscandata", ["1"], b"\x01", "sEA")
        self._set_state("streaming")
        log.info("cola_streaming", device=cfg.name, protocol=cfg.protocol)
        first = True
        loop = asyncio.get_running_loop()
        # liveness is per scan: other telegrams (or unusable scans) do not keep a stream alive
        deadline = loop.time() + cfg.stream_timeout_s
        while True:
            payload = await self._next_payload(max(0.0, deadline - loop.time()), "stream silent")
            tg = self._parse(payload)
            if isinstance(tg, C.ColaError):
                raise self._refused("stream", tg.code, tg.meaning)
            if tg is None or not C.is_scandata(tg):
                self.counts["stray_telegrams"] += 1
                continue
            if payload == self._last_payload:
                self.counts["duplicates"] += 1
                continue
            self._last_payload = payload
            scan = self._decode(tg)
            if scan is None:
                continue
            deadline = loop.time() + cfg.stream_timeout_s
            self.counts["scans"] += 1
            if first:
                first = False
                log.info("cola_first_scan", device=cfg.name, beams=scan.n_beams)
            self.health.rejects = self.rejects
            self._publish(scan, scan.host_time)

    def _decode(self, tg: C.Telegram) -> Scan | None:
        """One LMDscandata -> Scan with the unwrapped counters, or None (counted, logged):
        whatever goes wrong costs this telegram only, never the session."""
        try:
            sd = C.decode_telegram(tg)
            scan = sd.to_scan(self.rx_s)
        except C.BadScan as exc:
            self.counts[f"bad_scan_{exc.args[0]}"] += 1
            return None
        except Exception as exc:
            self.counts["decode_errors"] += 1
            log.exception("cola_decode_error", device=self.cfg.name, error=repr(exc))
            return None
        if scan is None:
            self.counts["no_distance_channel"] += 1
            return None
        extra = dict(scan.extra)
        extra["telegram_counter_unwrapped"] = self._tcount.update(sd.telegram_counter)
        extra["device_time_us_unwrapped"] = self._clock_us.update(sd.time_since_startup_us)
        return dataclasses.replace(scan, extra=extra)

    @property
    def rejects(self) -> dict[str, int]:
        """Framer rejects by reason since the driver started (across reconnects)."""
        return dict(self._old_rejects + self._framer.rejects)
