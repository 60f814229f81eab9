"""A simulated SICK LMS1xx/5xx/TiM on 127.0.0.1, speaking CoLa A or CoLa B.

It answers log-in (``sMN SetAccessMode``), the scan configuration (``sWN LMDscandatacfg``),
``LMCstartmeas``, ``Run``, polls (``sRN LMDscandata``) and streams (``sEN LMDscandata 1``)
with ``sFA`` error codes where a real device gives them. Its telegram counter and µs clock
start close to their wrap so that a short test crosses both. :meth:`stop` is pulling the cable
(server and every connection closed), :meth:`start` again brings it back on the same port.

Ranges come from a pluggable ``ranges_fn(angles_rad) -> ranges_m``.
"""

from __future__ import annotations

import asyncio
import contextlib
import struct
from collections import Counter
from collections.abc import Callable

import numpy as np

from augv.core.log import get_logger
from augv.core.protocols import cola as C
from augv.core.protocols.cola import ScanLayout, encode_scandata

log = get_logger(__name__)

RangesFn = Callable[[np.ndarray], np.ndarray]


class ColaSim:
    """The simulated scanner. ``await start()`` listens (``port`` 0 picks a free one, kept
    across restarts); ``await stop()`` closes everything."""

    def __init__(
        self,
        protocol: str = "b",
        ranges_fn: RangesFn | None = None,
        layout: ScanLayout | None = None,
        port: int = 0,
        password: int = C.PASSWORD_AUTHORIZED_CLIENT,
        scan_hz: float = 50.0,
        first_telegram_counter: int = 0xFFF0,
        first_time_us: int = 0xFFFFFFFF - 200_000,
        device_name: str | None = "sim scanner",
        boot_s: float = 0.0,
    ) -> None:
        if protocol not in ("a", "b"):
            raise ValueError(f"protocol must be 'a' or 'b', not {protocol!r}")
        self.protocol = protocol
        self.ranges_fn = ranges_fn or (lambda a: np.full(a.shape, 5.0))
        self.layout = layout or ScanLayout()
        self.port = port
        self.password = password
        self.scan_hz = scan_hz
        self.device_name = device_name
        self.boot_s = boot_s  # after start, connections are accepted but requests ignored
        self._started_at = 0.0
        self.telegram_counter = first_telegram_counter
        self.scan_counter = 0
        self.time_us = first_time_us
        self.errors: dict[str, int] = {}  # test hook: command name -> sFA code to answer
        self.stats: Counter[str] = Counter()
        self._server: asyncio.Server | None = None
        self._conns: set[asyncio.Task[None]] = set()
        self._writers: set[asyncio.StreamWriter] = set()

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._serve, "127.0.0.1", self.port)
        self.port = self._server.sockets[0].getsockname()[1]
        self._started_at = asyncio.get_running_loop().time()
        log.info("cola_sim_listening", port=self.port, protocol=self.protocol)

    async def stop(self) -> None:
        if self._server is not None:
            self._server.close()
        for w in list(self._writers):
            w.close()
        for t in list(self._conns):
            t.cancel()
        for t in list(self._conns):
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if self._server is not None:
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(1.0):
                    await self._server.wait_closed()
            self._server = None
        log.info("cola_sim_stopped", port=self.port)

    # --- one connection ----------------------------------------------------------------------

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._conns.add(task)
        self._writers.add(writer)
        self.stats["connections"] += 1
        session = {"level": 0, "stream": None}
        framer: C.FramerA | C.FramerB = C.FramerA() if self.protocol == "a" else C.FramerB()
        try:
            while True:
                data = await reader.read(4096)
                if not data:
                    break
                for payload in framer.feed(data):
                    await self._request(payload, writer, session)
        except (ConnectionError, OSError):
            pass
        finally:
            stream = session["stream"]
            if isinstance(stream, asyncio.Task):
                stream.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await stream
            self._writers.discard(writer)
            writer.close()
            self._conns.discard(task)

    def _tel(self, kind: str, name: str, a_args: list[str], b_args: bytes) -> bytes:
        if self.protocol == "a":
            return C.encode_a(kind, name, *a_args)
        return C.encode_b(kind, name, b_args)

    def _sfa(self, code: int) -> bytes:
        self.stats[f"sfa_{code}"] += 1
        if self.protocol == "a":
            return b"\x02" + f"sFA {code:X}".encode() + b"\x03"
        payload = b"sFA " + struct.pack(">H", code)
        return C.B_MAGIC + struct.pack(">I", len(payload)) + payload + bytes([C.xor(payload)])

    async def _request(self, payload: bytes, writer: asyncio.StreamWriter, session: dict) -> None:
        if asyncio.get_running_loop().time() - self._started_at < self.boot_s:
            self.stats["ignored_while_booting"] += 1
            return
        tg = C.parse_a(payload) if self.protocol == "a" else C.parse_b(payload)
        if not isinstance(tg, C.Telegram):
            writer.write(self._sfa(12))  # unknown CoLa command
            return
        self.stats[f"{tg.kind} {tg.name}"] += 1
        if tg.name in self.errors:
            writer.write(self._sfa(self.errors[tg.name]))
            return
        a = tg.args
        out: bytes
        if (tg.kind, tg.name) == ("sMN", "SetAccessMode"):
            if isinstance(a, bytes):
                ok = len(a) == 5 and struct.unpack(">BI", a)[1] == self.password
                level = a[0] if ok else 0
            else:
                ok = len(a) == 2 and C.parse_number(a[1]) == self.password
                level = (C.parse_number(a[0]) or 0) if ok else 0
            session["level"] = level
            out = self._tel("sAN", "SetAccessMode", ["1" if ok else "0"], bytes([ok]))
        elif (tg.kind, tg.name) == ("sWN", "LMDscandatacfg"):
            if session["level"] < C.ACCESS_AUTHORIZED_CLIENT:
                out = self._sfa(10)  # variable write access denied
            else:
                cfg = _parse_scancfg(a)
                if cfg is None:
                    out = self._sfa(5)  # invalid data
                else:
                    session["remission"], session["time"] = cfg
                    out = self._tel("sWA", "LMDscandatacfg", [], b"")
        elif (tg.kind, tg.name) == ("sMN", "LMCstartmeas"):
            if session["level"] < C.ACCESS_AUTHORIZED_CLIENT:
                out = self._sfa(1)
            else:
                out = self._tel("sAN", "LMCstartmeas", ["0"], b"\x00")
        elif (tg.kind, tg.name) == ("sMN", "Run"):
            session["level"] = 0  # Run ends the configuration session, as on the device
            out = self._tel("sAN", "Run", ["1"], b"\x01")
        elif (tg.kind, tg.name) == ("sRN", "LMDscandata"):
            out = self._scan(session, kind="sRA")
        elif (tg.kind, tg.name) == ("sEN", "LMDscandata"):
            on = (a == b"\x01") if isinstance(a, bytes) else (a == (b"1",))
            old = session["stream"]
            if isinstance(old, asyncio.Task):
                old.cancel()
                session["stream"] = None
            out = self._tel("sEA", "LMDscandata", ["1" if on else "0"], bytes([on]))
            writer.write(out)
            if on:
                session["stream"] = asyncio.create_task(self._stream(writer, session))
            return
        else:
            out = self._sfa(2 if tg.kind == "sMN" else 3)
        writer.write(out)

    def _scan(self, session: dict, kind: str = "sSN") -> bytes:
        angles = self.layout.angles_rad()
        ranges = np.asarray(self.ranges_fn(angles), np.float64)
        rssi = None
        if session.get("remission", True):
            rssi = np.where(np.isfinite(ranges), 200 - np.clip(np.nan_to_num(ranges), 0, 100), 0)
        tb = (1970, 1, 1, 0, 0, 0, 0) if session.get("time", True) else None
        self.time_us += int(1e6 / self.scan_hz)
        tel = encode_scandata(
            self.protocol,
            self.layout,
            ranges,
            self.telegram_counter,
            self.scan_counter,
            self.time_us,
            self.time_us + 1200,
            rssi,
            tb,
            self.device_name,
            kind=kind,
        )
        self.telegram_counter = (self.telegram_counter + 1) & 0xFFFF
        self.scan_counter = (self.scan_counter + 1) & 0xFFFF
        self.stats["scans"] += 1
        return tel

    async def _stream(self, writer: asyncio.StreamWriter, session: dict) -> None:
        loop = asyncio.get_running_loop()
        nxt = loop.time()
        try:
            while not writer.is_closing():
                writer.write(self._scan(session))
                await writer.drain()
                nxt = max(nxt + 1.0 / self.scan_hz, loop.time() - 1.0)
                await asyncio.sleep(max(0.0, nxt - loop.time()))
        except (ConnectionError, OSError):
            pass


def _parse_scancfg(a: tuple[bytes, ...] | bytes) -> tuple[bool, bool] | None:
    """LMDscandatacfg: channel (2 x u8), remission, resolution, unit, encoder (2 x u8),
    position, name, comment, time, output interval (u16) -> (remission, time) or None."""
    if isinstance(a, bytes):
        if len(a) != 13:
            return None
        return bool(a[2]), bool(a[10])
    if len(a) != 12:
        return None
    vals = [C.parse_number(t) for t in a]
    if any(v is None for v in vals):
        return None
    return bool(vals[2]), bool(vals[10])
