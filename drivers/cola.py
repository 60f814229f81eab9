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
from augv.core.log import get_logger
from augv.core.protocols import cola as C
from augv.core.protocols.scan import CounterUnwrapper, Scan
from drivers.laser import deliver_scan, honour_cancellation
from drivers.transport import Backoff, DeviceGone, TcpTransport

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


class DeviceError(Exception):
    """The scanner answered ``sFA code`` (or refused the log-in)."""

    def __init__(self, step: str, code: int | None, meaning: str) -> None:
        super().__init__(f"{step}: {meaning}" + ("" if code is None else f" (sFA {code})"))
        self.step = step
        self.code = code
        self.meaning = meaning


class _Timeout(Exception):
    pass


class ColaDriver:
    """Owns one TCP transport; :meth:`run` until cancelled. ``latest`` is the newest scan,
    ``on_scan`` (if given) is called with each; ``stats`` counts what happened;
    ``last_error`` is the last :class:`DeviceError`."""

    def __init__(
        self,
        cfg: ColaConfig,
        on_scan: Callable[[Scan], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg = cfg
        self.on_scan = on_scan
        self.clock = clock
        self.transport = TcpTransport(cfg.host, cfg.port, cfg.name, cfg.connect_timeout_s)
        self.latest: Scan | None = None
        self.state = "closed"
        self.stats: Counter[str] = Counter()
        self.last_error: DeviceError | None = None
        self._framer: C.FramerA | C.FramerB = self._new_framer()
        self._queue: list[bytes] = []
        self._backoff = Backoff(
            cfg.backoff_initial_s, 2.0, max(cfg.backoff_cap_s, cfg.backoff_initial_s)
        )
        self._tcount = CounterUnwrapper(16)
        self._clock_us = CounterUnwrapper(32)
        self._last_payload: bytes | None = None
        self._old_rejects: Counter[str] = Counter()

    def _new_framer(self) -> C.FramerA | C.FramerB:
        return C.FramerA() if self.cfg.protocol == "a" else C.FramerB()

    # --- the outer loop ----------------------------------------------------------------------

    async def run(self) -> None:
        try:
            while True:
                try:
                    await self._connect()
                    await self._session()
                except DeviceGone as exc:
                    self.stats["device_gone"] += 1
                    log.warning("cola_device_gone", device=self.cfg.name, error=str(exc))
                except DeviceError as exc:
                    self.stats["device_errors"] += 1
                    self.last_error = exc
                    log.error(
                        "cola_device_error",
                        device=self.cfg.name,
                        step=exc.step,
                        code=exc.code,
                        meaning=exc.meaning,
                    )
                except _Timeout as exc:
                    self.stats["timeouts"] += 1
                    log.warning("cola_timeout", device=self.cfg.name, step=str(exc))
                await self.transport.close()
                honour_cancellation()
                self.state = "closed"
                await asyncio.sleep(self._backoff.next_delay())
        finally:
            await self.transport.close()
            self.state = "closed"

    async def _connect(self) -> None:
        self.state = "connecting"
        await self.transport.open()
        self._old_rejects.update(self._framer.rejects)
        self._framer = self._new_framer()
        self._queue.clear()
        # a reconnect may be to a rebooted device: a fresh counter is no wrap of the old one
        self._tcount = CounterUnwrapper(16)
        self._clock_us = CounterUnwrapper(32)
        self._last_payload = None
        self.stats["connects"] += 1
        log.info("cola_connected", device=self.cfg.name, host=self.cfg.host, port=self.cfg.port)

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
                    self._queue.extend(self._framer.feed(await self.transport.read(65536)))
        except TimeoutError:
            raise _Timeout(step) from None
        return self._queue.pop(0)

    async def _call(
        self, kind: str, name: str, a_args: list[str], b_args: bytes, want: str
    ) -> C.Telegram:
        """Send a request and wait for the answer ``want name``; sFA -> DeviceError."""
        await self.transport.write(self._encode(kind, name, a_args, b_args))
        step = f"{kind} {name}"
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.cfg.reply_timeout_s
        while True:
            payload = await self._next_payload(max(0.0, deadline - loop.time()), step)
            tg = self._parse(payload)
            if isinstance(tg, C.ColaError):
                raise DeviceError(step, tg.code, tg.meaning)
            if tg is None:
                self.stats["unparsable"] += 1
                continue
            if tg.kind == want and tg.name == name:
                return tg
            self.stats["stray_telegrams"] += 1

    @staticmethod
    def _first_int(tg: C.Telegram) -> int | None:
        if isinstance(tg.args, bytes):
            return tg.args[0] if tg.args else None
        return C.parse_number(tg.args[0]) if tg.args else None

    async def _session(self) -> None:
        cfg = self.cfg
        self.state = "login"
        tg = await self._call(
            "sMN",
            "SetAccessMode",
            [f"{cfg.access_level:02X}", f"{cfg.password:08X}"],
            struct.pack(">BI", cfg.access_level, cfg.password),
            "sAN",
        )
        if self._first_int(tg) != 1:
            raise DeviceError("sMN SetAccessMode", None, "log-in refused (wrong password?)")
        if cfg.configure:
            self.state = "configuring"
            rem, tim = int(cfg.remission), int(cfg.time_block)
            a_args = ["01", "00", str(rem), "0", "0", "00", "00", "0", "0", "0", str(tim), "+1"]
            b_args = struct.pack(">BBBBBBBBBBBH", 1, 0, rem, 0, 0, 0, 0, 0, 0, 0, tim, 1)
            await self._call("sWN", "LMDscandatacfg", a_args, b_args, "sWA")
            tg = await self._call("sMN", "LMCstartmeas", [], b"", "sAN")
            if self._first_int(tg) != 0:  # 0 = measurement started
                raise DeviceError("sMN LMCstartmeas", None, "start of measurement refused")
            tg = await self._call("sMN", "Run", [], b"", "sAN")
            if self._first_int(tg) != 1:  # 1 = parameters taken over
                raise DeviceError("sMN Run", None, "Run refused")
        self.state = "starting"
        await self._call("sEN", "LMDscandata", ["1"], b"\x01", "sEA")
        self.state = "streaming"
        log.info("cola_streaming", device=cfg.name, protocol=cfg.protocol)
        first = True
        loop = asyncio.get_running_loop()
        # liveness is per scan: other telegrams (or unusable scans) do not keep a stream alive
        deadline = loop.time() + cfg.stream_timeout_s
        while True:
            payload = await self._next_payload(max(0.0, deadline - loop.time()), "stream silent")
            tg = self._parse(payload)
            if isinstance(tg, C.ColaError):
                raise DeviceError("stream", tg.code, tg.meaning)
            if tg is None or not C.is_scandata(tg):
                self.stats["stray_telegrams"] += 1
                continue
            if payload == self._last_payload:
                self.stats["duplicates"] += 1
                continue
            self._last_payload = payload
            scan = self._decode(tg)
            if scan is None:
                continue
            deadline = loop.time() + cfg.stream_timeout_s
            self.stats["scans"] += 1
            if first:
                first = False
                self._backoff.reset()
                log.info("cola_first_scan", device=cfg.name, beams=scan.n_beams)
            self.latest = scan
            deliver_scan(self.on_scan, scan, self.stats, "cola_on_scan_error", cfg.name)

    def _decode(self, tg: C.Telegram) -> Scan | None:
        """One LMDscandata -> Scan with the unwrapped counters, or None (counted, logged):
        whatever goes wrong costs this telegram only, never the session."""
        try:
            sd = C.decode_telegram(tg)
            scan = sd.to_scan(self.clock())
        except C.BadScan as exc:
            self.stats[f"bad_scan_{exc.args[0]}"] += 1
            return None
        except Exception as exc:
            self.stats["decode_errors"] += 1
            log.exception("cola_decode_error", device=self.cfg.name, error=repr(exc))
            return None
        if scan is None:
            self.stats["no_distance_channel"] += 1
            return None
        extra = dict(scan.extra)
        extra["telegram_counter_unwrapped"] = self._tcount.update(sd.telegram_counter)
        extra["device_time_us_unwrapped"] = self._clock_us.update(sd.time_since_startup_us)
        return dataclasses.replace(scan, extra=extra)

    @property
    def rejects(self) -> dict[str, int]:
        """Framer rejects by reason since the driver started (across reconnects)."""
        return dict(self._old_rejects + self._framer.rejects)
