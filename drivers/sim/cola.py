"""A simulated SICK LMS1xx/5xx/TiM on 127.0.0.1, speaking CoLa A or CoLa B.

It answers log-in (``sMN SetAccessMode``), ``sRN DeviceIdent``, the scan configuration
(``sWN LMDscandatacfg``), ``LMCstartmeas``, ``LMCstopmeas``, ``Run``, the state variables
(``sRN SCdevicestate``, ``sRN STlms``), the dialect switch (``sWN EIHstCola``), polls (``sRN
LMDscandata``) and streams (``sEN LMDscandata 1``) with ``sFA`` error codes where a real device
gives them. Its telegram counter and µs clock start close to their wrap so that a short test
crosses both. :meth:`stop` is pulling the cable (server and every connection closed),
:meth:`start` again brings it back on the same port (powered up afresh).

What real units do and the driver has to live with, each off by default where it would slow
every test:

- ``warmup_s``: after power-on (:meth:`start`) the device reports SCdevicestate 0 (busy) and
  STlms 5 (in preparation), and streams nothing, until it is warm (then 1 and 7);
- ``device_status``: the two status bytes of every scan (second byte 0 ok, 1 error,
  2 pollution warning, 3 pollution error), settable while it streams;
- the device name and comment blocks of a CoLa B scan carry a u8 length, as the telegram
  listing gives them; the name is sent when the configuration asks for it (``name_output``
  until a ``LMDscandatacfg`` says otherwise);
- a device in the other dialect: a request framed in the other CoLa is not understood (no
  answer, or at most an ``sFA`` in the device's own dialect to what its framer makes of the
  bytes); ``sWN EIHstCola`` (after log-in) switches the device's dialect;
- ``method_answer="sMA"``: methods are acknowledged with ``sMA`` instead of answered ``sAN``;
- ``model``: a TiM240 refuses ``LMCstartmeas`` with ``sFA`` (code ``startmeas_refusal``, 2
  unless given: the sim's choice, the code a real unit sends is not documented at hand).

Ranges come from a pluggable ``ranges_fn(angles_rad) -> ranges_m``, or the streamed scans are
recorded ones (``telegrams``: LMDscandata telegrams, framed, as a real scanner sent them in the
sim's dialect, sent in turn, round and round), as gpsfake serves a recorded log.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import struct
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from augv.core.log import get_logger
from augv.core.protocols import cola as C
from augv.core.protocols.cola import ScanLayout, text, u8, u16

log = get_logger(__name__)

RangesFn = Callable[[np.ndarray], np.ndarray]

WARM_SC, BUSY_SC = 1, 0  # SCdevicestate
WARM_STLMS, BUSY_STLMS = 7, 5  # STlms: ready for measurement / in preparation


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
        device_name: str = "sim scanner",
        name_output: bool = False,
        boot_s: float = 0.0,
        warmup_s: float = 0.0,
        model: str = "LMS1xx",
        firmware: str = "V1.80",
        method_answer: str = "sAN",
        startmeas_refusal: int | None = None,
        knows_scdevicestate: bool = True,
        telegrams: Sequence[bytes] = (),
    ) -> None:
        self.dialect = C.dialect(protocol)  # ValueError for one there is not
        if method_answer not in ("sAN", "sMA"):
            raise ValueError(f"method_answer must be 'sAN' or 'sMA', not {method_answer!r}")
        self.ranges_fn = ranges_fn or (lambda a: np.full(a.shape, 5.0))
        self.layout = layout or ScanLayout()
        self.port = port
        self.password = password
        self.scan_hz = scan_hz
        self.device_name = device_name
        self.name_output = name_output  # the saved configuration's "send the name"
        self.boot_s = boot_s  # after start, connections are accepted but requests ignored
        self.warmup_s = warmup_s  # after start, busy: no measurement yet
        self.model = model
        self.firmware = firmware
        self.method_answer = method_answer
        self.knows_scdevicestate = knows_scdevicestate
        self._recorded = itertools.cycle(telegrams) if telegrams else None
        self.device_status: tuple[int, int] = (0, 0)
        self._started_at = 0.0
        self.telegram_counter = first_telegram_counter
        self.scan_counter = 0
        self.time_us = first_time_us
        self.errors: dict[str, int] = {}  # test hook: command name -> sFA code to answer
        if startmeas_refusal is not None or model.startswith("TiM240"):
            self.errors["LMCstartmeas"] = 2 if startmeas_refusal is None else startmeas_refusal
        self.stats: Counter[str] = Counter()
        self.dialect_log: list[tuple[str, str]] = []  # (dialect, "kind name") of each request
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

    @property
    def protocol(self) -> str:
        """The dialect it speaks now: ``a`` or ``b``."""
        return self.dialect.name

    @property
    def warm(self) -> bool:
        return asyncio.get_running_loop().time() - self._started_at >= self.warmup_s

    # --- one connection ----------------------------------------------------------------------

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._conns.add(task)
        self._writers.add(writer)
        self.stats["connections"] += 1
        session: dict = {"level": 0, "stream": None, "name": self.name_output}
        session["framer"] = self._framer()
        try:
            while True:
                data = await reader.read(4096)
                if not data:
                    break
                for payload in session["framer"].feed(data):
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

    def _framer(self) -> C.FramerA | C.FramerB:
        return self.dialect.framer()

    def _tel(self, kind: str, name: str, *args: C.Arg) -> bytes:
        return self.dialect.request(kind, name, *args)

    def _sfa(self, code: int) -> bytes:
        self.stats[f"sfa_{code}"] += 1
        return self.dialect.error(code)

    def _answer(self, name: str, *args: C.Arg) -> bytes:
        """A method's answer: ``sAN`` with its result, or only ``sMA`` (accepted)."""
        if self.method_answer == "sMA":
            return self._tel("sMA", name)
        return self._tel("sAN", name, *args)

    async def _request(self, payload: bytes, writer: asyncio.StreamWriter, session: dict) -> None:
        if asyncio.get_running_loop().time() - self._started_at < self.boot_s:
            self.stats["ignored_while_booting"] += 1
            return
        tg = self.dialect.parse(payload)
        if not isinstance(tg, C.Telegram):
            writer.write(self._sfa(12))  # unknown CoLa command
            return
        self.stats[f"{tg.kind} {tg.name}"] += 1
        self.dialect_log.append((self.protocol, f"{tg.kind} {tg.name}"))
        if tg.name in self.errors:
            writer.write(self._sfa(self.errors[tg.name]))
            return
        a = tg.args
        out: bytes
        key = (tg.kind, tg.name)
        if key == ("sMN", "SetAccessMode"):
            if isinstance(a, bytes):
                ok = len(a) == 5 and struct.unpack(">BI", a)[1] == self.password
                level = a[0] if ok else 0
            else:
                ok = len(a) == 2 and C.parse_number(a[1]) == self.password
                level = (C.parse_number(a[0]) or 0) if ok else 0
            session["level"] = level
            out = self._answer("SetAccessMode", u8(ok))
        elif key == ("sRN", "DeviceIdent"):
            out = self._tel("sRA", "DeviceIdent", text(self.model), text(self.firmware))
        elif key == ("sWN", "LMDscandatacfg"):
            if session["level"] < C.ACCESS_AUTHORIZED_CLIENT:
                out = self._sfa(10)  # variable write access denied
            else:
                cfg = _parse_scancfg(a)
                if cfg is None:
                    out = self._sfa(5)  # invalid data
                else:
                    session["remission"], session["name"], session["time"] = cfg
                    out = self._tel("sWA", "LMDscandatacfg")
        elif key == ("sWN", "EIHstCola"):
            value = (a[0] if a else None) if isinstance(a, bytes) else C.parse_number(a[0])
            chosen = None if value is None else C.by_eihstcola(value)
            if session["level"] < C.ACCESS_AUTHORIZED_CLIENT:
                out = self._sfa(10)
            elif chosen is None:
                out = self._sfa(5)
            else:
                writer.write(self._tel("sWA", "EIHstCola"))
                self.dialect = chosen
                session["framer"] = self._framer()
                self.stats["dialect_switches"] += 1
                return
        elif key == ("sMN", "LMCstartmeas"):
            if session["level"] < C.ACCESS_AUTHORIZED_CLIENT:
                out = self._sfa(1)
            else:
                out = self._answer("LMCstartmeas", u8(0))
        elif key == ("sMN", "LMCstopmeas"):
            if session["level"] < C.ACCESS_AUTHORIZED_CLIENT:
                out = self._sfa(1)
            else:
                out = self._answer("LMCstopmeas", u8(0))
        elif key == ("sMN", "Run"):
            session["level"] = 0  # Run ends the configuration session, as on the device
            out = self._answer("Run", u8(1))
        elif key == ("sRN", "SCdevicestate") and self.knows_scdevicestate:
            state = WARM_SC if self.warm else BUSY_SC
            out = self._tel("sRA", "SCdevicestate", u8(state))
        elif key == ("sRN", "STlms"):
            state = WARM_STLMS if self.warm else BUSY_STLMS
            # state, temperature in range, then the device's time and date (not modelled)
            out = self._tel("sRA", "STlms", u16(state), u8(0))
        elif key == ("sRN", "LMDscandata"):
            out = self._scan(session, kind="sRA")
        elif key == ("sEN", "LMDscandata"):
            on = (a == b"\x01") if isinstance(a, bytes) else (a == (b"1",))
            old = session["stream"]
            if isinstance(old, asyncio.Task):
                old.cancel()
                session["stream"] = None
            out = self._tel("sEA", "LMDscandata", u8(on))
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
        name = self.device_name if session.get("name") else None
        self.time_us += int(1e6 / self.scan_hz)
        tel = self.dialect.scandata(
            self.layout,
            ranges,
            self.telegram_counter,
            self.scan_counter,
            self.time_us,
            self.time_us + 1200,
            rssi,
            tb,
            name,
            kind=kind,
            status=self.device_status,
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
                if self.warm:
                    writer.write(self._scan(session) if self._recorded is None
                                 else next(self._recorded))
                    await writer.drain()
                else:
                    self.stats["scans_held_warming_up"] += 1
                nxt = max(nxt + 1.0 / self.scan_hz, loop.time() - 1.0)
                await asyncio.sleep(max(0.0, nxt - loop.time()))
        except (ConnectionError, OSError):
            pass


def _parse_scancfg(a: tuple[bytes, ...] | bytes) -> tuple[bool, bool, bool] | None:
    """LMDscandatacfg: channel (2 x u8), remission, resolution, unit, encoder (2 x u8),
    position, name, comment, time, output interval (u16) -> (remission, name, time) or None."""
    if isinstance(a, bytes):
        if len(a) != 13:
            return None
        return bool(a[2]), bool(a[8]), bool(a[10])
    if len(a) != 12:
        return None
    vals = [C.parse_number(t) for t in a]
    if any(v is None for v in vals):
        return None
    return bool(vals[2]), bool(vals[8]), bool(vals[10])
