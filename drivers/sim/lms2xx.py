"""A simulated SICK LMS2xx on a pseudo-terminal, obeying the serial protocol.

It powers up at 9600 baud in polling mode; ACKs every valid request (NAK on a bad CRC, silence
for another address), changes baud rate, variant and unit, answers single-scan requests and
streams. The line speed is protocol state: the emulator reads the speed the driver set on its
end of the pty (Linux reports the slave's termios through the master) and, where it differs
from its own, drops what it receives and sends noise instead of telegrams, as a real UART at a
mismatched rate does. Output is paced at 10 bits per byte at the emulator's baud, written in
small chunks, so a request arriving while it streams cuts the current scan short.

What real units do and the driver has to live with, each off by default where it would slow
every test:

- ``status``: the status byte of every reply and scan (0x10 as the real LMS200 sends it;
  low 3 bits 3 or 4 an error, bit 7 pollution), settable while it streams;
- ``config_write_s``: a configuration write (0x77) is ACKed at once and answered when the
  flash is written; requests arriving meanwhile are not heard;
- ``availability``: the configuration's availability flags; with 0x02 every scan carries a
  real-time index byte after its values;
- ``model``: the type string (0x3A); a 211/221/291-S14 answers the variant command 0x3B with
  0x92 (incorrect command), as any command in ``incorrect_commands``;
- ``line="rs232"``: the scanner acknowledges a switch to 500 kBd and its line is dead from then
  on, until it is power-cycled (:meth:`plug`).

Ranges come from a pluggable ``ranges_fn(angles_rad) -> ranges_m``, or the streamed scans are
recorded ones (``telegrams``: 0xB0 telegrams as a real scanner sent them, sent in turn, round
and round), as gpsfake serves a recorded log.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import random
import struct
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from augv.core.log import get_logger
from augv.core.protocols import lms2xx as L
from drivers.pty import PtyDevice
from drivers.sim.line import garble, line_baud

log = get_logger(__name__)

RangesFn = Callable[[np.ndarray], np.ndarray]

POWER_ON_BAUD = 9600
SCAN_RATE_HZ = 75.0
CHUNK_S = 0.005  # output is written in slices of this much line time

# the real LMS200's configuration block (0xF4 reply data), with its unit byte as configured
_REAL_CONFIG = bytes.fromhex(
    "000070000004010000020200000000000000000000000000000000000000000000000200"
)[: L.CONFIG_BLOCK_LEN]


# The device's own facts, written here rather than taken from the driver's protocol module, so
# that the simulator does not share a belief with the code it tests.
AVAILABILITY_INDEX = 4  # the availability flags in the configuration block
REALTIME_INDICES = 0x02  # availability flag: a real-time index byte after every scan's values
LMS_FAST = ("LMS211;S14", "LMS221;S14", "LMS291;S14")  # they refuse the variant command 0x3B


def constant_ranges(r_m: float = 5.0) -> RangesFn:
    return lambda angles: np.full(angles.shape, r_m)


class Lms2xxSim:
    """The emulator. ``await start()`` runs it as asyncio tasks; ``await stop()`` ends them.
    :meth:`unplug` closes the pty (the driver sees the device vanish), :meth:`plug` brings it
    back on a new pty behind the same link, powered up afresh (9600 baud, polling)."""

    def __init__(
        self,
        link: str | Path | None = None,
        ranges_fn: RangesFn | None = None,
        baud: int = POWER_ON_BAUD,
        streaming: bool = False,
        variant: tuple[int, int] = (180, 100),
        unit: L.Unit = L.Unit.CM,
        measuring_mode: int = L.MODE_16M_FA_FB,
        mode_change_s: float = 0.01,
        ack_delay_s: float = 0.002,
        seed: int = 1,
        status: int = 0x10,
        config_write_s: float = 0.0,
        availability: int = 0,
        model: str = "LMS200;SIM;V02.19",
        incorrect_commands: set[int] | None = None,
        line: str = "rs422",
        telegrams: Sequence[bytes] = (),
    ) -> None:
        if line not in ("rs232", "rs422"):
            raise ValueError(f"line must be 'rs232' or 'rs422', not {line!r}")
        self.link = link
        self.ranges_fn = ranges_fn or constant_ranges()
        self.baud = baud
        self.streaming = streaming
        self.variant = variant
        self.config = bytearray(_REAL_CONFIG)
        self.config[L.CONFIG_UNIT_INDEX] = int(unit)
        if L.range_bits(measuring_mode) is None:
            raise ValueError(f"the simulator models measuring modes 0-6, not {measuring_mode}")
        self.config[L.CONFIG_MODE_INDEX] = measuring_mode
        self.config[AVAILABILITY_INDEX] = availability
        self.status = status
        self.config_write_s = config_write_s
        self.model = model
        self.incorrect_commands = set(incorrect_commands or ())
        if any(m in model for m in LMS_FAST):
            self.incorrect_commands.add(L.CMD_VARIANT)
        self.line = line
        self._dead = False  # an RS-232 line after the switch to 500 kBd
        self._writing_until = -1.0  # loop time the flash write ends
        self._realtime_index = 0
        self.installation = False
        self.mode_change_s = mode_change_s
        self.ack_delay_s = ack_delay_s
        self.stats: Counter[str] = Counter()
        self._rng = random.Random(seed)
        self._pty: PtyDevice | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._replies: asyncio.Queue[bytes] = asyncio.Queue()
        self._cut_next = False
        self._pending_baud = baud
        self._corrupt_next = False
        self._stalled = False
        self._recorded = itertools.cycle(telegrams) if telegrams else None
        # every beam of every scan this raw value while set: a covered window (0), a saturated
        # receiver (the largest range value), a dazzled one (the dazzle code)
        self.raw_value: int | None = None

    # --- life cycle --------------------------------------------------------------------------

    @property
    def path(self) -> str:
        if self._pty is None:
            raise RuntimeError("simulator not started")
        return self._pty.path

    async def start(self) -> None:
        self._pty = PtyDevice(self.link)
        self._replies = asyncio.Queue()
        self._tasks = [
            asyncio.create_task(self._rx_loop(), name="lms2xx-sim-rx"),
            asyncio.create_task(self._tx_loop(), name="lms2xx-sim-tx"),
        ]

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        self._tasks = []
        if self._pty is not None:
            self._pty.close()

    async def unplug(self) -> None:
        await self.stop()
        log.info("lms2xx_sim_unplugged")

    async def plug(self) -> None:
        """Power up again: 9600 baud, polling, configuration kept (it is in EEPROM)."""
        self.baud = POWER_ON_BAUD
        self.streaming = False
        self.installation = False
        self._dead = False
        await self.start()
        log.info("lms2xx_sim_plugged", path=self.path)

    def corrupt_next_request(self) -> None:
        """Test hook: flip a bit in the next bytes received, as line noise would (-> NAK)."""
        self._corrupt_next = True

    def stall(self, stalled: bool = True) -> None:
        """Test hook: the scanner stops answering and streaming but keeps its state."""
        self._stalled = stalled

    def cut_next_frame(self) -> None:
        """Test hook: the next streamed scan stops halfway (as if a glitch ate the rest)."""
        self._cut_next = True

    # --- the line ----------------------------------------------------------------------------

    def line_baud(self) -> int | None:
        """The speed the driver set on its end, or None when it cannot be read."""
        if self._pty is None or self._pty.closed:
            return None
        return line_baud(self._pty.master)

    def _matched(self) -> bool:
        line = self.line_baud()
        return line is None or line == self.baud

    def _garble(self, data: bytes) -> bytes:
        """What the driver's UART makes of bytes sent at another rate: noise of about the
        right length."""
        return garble(data, self.line_baud() or self.baud, self.baud, self._rng)

    async def _send(self, data: bytes, interruptible: bool = False) -> bool:
        """Write ``data`` at the emulator's baud; returns False if a reply cut it short."""
        assert self._pty is not None
        per_chunk = max(1, int(self.baud / 10 * CHUNK_S))
        for i in range(0, len(data), per_chunk):
            if interruptible and not self._replies.empty():
                self.stats["frames_cut"] += 1
                return False
            chunk = data[i : i + per_chunk]
            if not self._matched():
                chunk = self._garble(chunk)
                self.stats["bytes_garbled_tx"] += len(chunk)
            self._pty.write_nowait(chunk)
            await asyncio.sleep(len(chunk) * 10 / self.baud)
        return True

    # --- receive and answer ------------------------------------------------------------------

    async def _rx_loop(self) -> None:
        assert self._pty is not None
        framer = L.Framer(addr=L.HOST_ADDR)
        while True:
            data = await self._pty.read(4096, timeout_s=0.05)
            if not data:
                framer.expire()
                continue
            if not self._matched():
                self.stats["bytes_garbled_rx"] += len(data)
                continue
            if self._stalled or self._dead:
                continue
            if self._corrupt_next:
                self._corrupt_next = False
                # the last byte of a request is its CRC's high byte: the frame fails its CRC
                data = data[:-1] + bytes([data[-1] ^ 0x40])
            crc_before = framer.rejects["crc"]
            events = framer.feed(data)
            if framer.rejects["crc"] > crc_before:
                self.stats["naks"] += 1
                await self._replies.put(bytes([L.NAK]))
            for ev in events:
                if isinstance(ev, L.Telegram):
                    if asyncio.get_running_loop().time() < self._writing_until:
                        self.stats["ignored_while_writing"] += 1  # busy with its flash
                        continue
                    await self._handle(ev)

    def _reply(self, cmd: int, data: bytes) -> bytes:
        return L.encode(cmd + 0x80, data, addr=L.REPLY_ADDR, status=self.status)

    async def _handle(self, tg: L.Telegram) -> None:
        self.stats["requests"] += 1
        await asyncio.sleep(self.ack_delay_s)
        await self._replies.put(bytes([L.ACK]))
        cmd, d = tg.cmd, tg.data
        if cmd in self.incorrect_commands:
            self.stats[f"incorrect_0x{cmd:02X}"] += 1
            await self._replies.put(self._reply(0x12, bytes([cmd])))  # 0x92: incorrect command
        elif cmd == L.CMD_MODE and d:
            await self._mode(d[0], d[1:])
        elif cmd == L.CMD_GET_SCAN:
            await self._replies.put(self.scan_telegram())
        elif cmd == L.CMD_STATUS:
            await self._replies.put(self._reply(cmd, b"V02.19 " + bytes(145)))
        elif cmd == L.CMD_TYPE:
            await self._replies.put(self._reply(cmd, self.model.encode("ascii") + b" "))
        elif cmd == L.CMD_VARIANT and len(d) == 4:
            angle, res = struct.unpack("<HH", d)
            ok = (angle, res) in L.VARIANTS
            if ok:
                self.variant = (angle, res)
            await self._replies.put(
                self._reply(cmd, bytes([ok]) + struct.pack("<HH", *self.variant))
            )
        elif cmd == L.CMD_CONFIG_READ:
            await self._replies.put(self._reply(cmd, bytes(self.config)))
        elif cmd == L.CMD_CONFIG_WRITE and len(d) == L.CONFIG_BLOCK_LEN:
            ok = self.installation
            if ok and self.config_write_s > 0:
                loop = asyncio.get_running_loop()
                self._writing_until = loop.time() + self.config_write_s
                self._tasks.append(asyncio.create_task(self._write_flash(bytes(d))))
                return
            if ok:
                self.config[:] = d
                self.stats["config_writes"] += 1
            await self._replies.put(self._reply(cmd, bytes([ok]) + bytes(self.config)))
        else:
            self.stats["unknown_requests"] += 1
            await self._replies.put(self._reply(0x12, bytes([cmd])))  # 0x92: not acknowledged

    async def _write_flash(self, block: bytes) -> None:
        """The configuration written to flash: the reply once it is done."""
        await asyncio.sleep(self.config_write_s)
        self.config[:] = block
        self.stats["config_writes"] += 1
        await self._replies.put(self._reply(L.CMD_CONFIG_WRITE, b"\x01" + bytes(self.config)))

    async def _mode(self, mode: int, password: bytes) -> None:
        # the real scanner stops streaming as soon as a mode change arrives (the scan in
        # progress is cut short by the ACK) and is silent until the change is done
        if self.streaming:
            self.stats["stream_stopped_by_mode_change"] += 1
        self.streaming = False
        await asyncio.sleep(self.mode_change_s)
        if mode == L.MODE_INSTALLATION:
            ok = password == L.INSTALLATION_PASSWORD
            self.installation = ok
            await self._replies.put(self._reply(L.CMD_MODE, bytes([0 if ok else 1])))
        elif mode == L.MODE_STREAM_ALL:
            self.installation = False
            await self._replies.put(self._reply(L.CMD_MODE, b"\x00"))
            self.streaming = True
        elif mode == L.MODE_POLLING:
            self.installation = False
            self.streaming = False
            await self._replies.put(self._reply(L.CMD_MODE, b"\x00"))
        elif mode in L.BAUD_OF_MODE:
            await self._replies.put(self._reply(L.CMD_MODE, b"\x00"))
            self._pending_baud = L.BAUD_OF_MODE[mode]
            await self._replies.put(b"")  # marker: switch after the reply has gone out
        else:
            await self._replies.put(self._reply(L.CMD_MODE, b"\x02"))

    # --- scans -------------------------------------------------------------------------------

    def scan_telegram(self) -> bytes:
        angle, res = self.variant
        n = angle * 100 // res + 1
        angles = L.beam_angles(n)
        assert angles is not None
        ranges = np.asarray(self.ranges_fn(angles), np.float64)
        unit = L.Unit(self.config[L.CONFIG_UNIT_INDEX])
        scale = {L.Unit.CM: 100.0, L.Unit.MM: 1000.0, L.Unit.DM: 10.0}[unit]
        # the measuring mode sets the range width and so where the error codes start
        bits = L.range_bits(self.config[L.CONFIG_MODE_INDEX]) or 13
        no_return = (1 << bits) - 1
        first_error = L.first_error_code(bits)
        finite = np.isfinite(ranges) & (ranges > 0)
        code = np.round(np.where(finite, ranges, 0.0) * scale)
        # beyond the range: the "above the maximum" code, never a distance
        code = np.where(code >= first_error, first_error, code)
        raw = np.where(finite, code, no_return).astype("<u2")
        if self.raw_value is not None:
            raw = np.full(n, self.raw_value, "<u2")
        word = n | (int(unit) << 14)
        data = struct.pack("<H", word) + raw.tobytes()
        if self.config[AVAILABILITY_INDEX] & REALTIME_INDICES:
            data += bytes([self._realtime_index])
            self._realtime_index = (self._realtime_index + 1) & 0xFF
        self.stats["scans"] += 1
        return self._reply(L.CMD_GET_SCAN, data)

    async def _tx_loop(self) -> None:
        loop = asyncio.get_running_loop()
        next_scan = loop.time()
        while True:
            if not self._replies.empty():
                item = self._replies.get_nowait()
                if item == b"":
                    self.baud = self._pending_baud
                    log.info("lms2xx_sim_baud", baud=self.baud)
                    if self.baud == 500000 and self.line == "rs232":
                        # acknowledged, and the RS-232 driver cannot carry it: dead until
                        # the scanner is power-cycled
                        self._dead = True
                        self.stats["line_dead"] += 1
                        log.info("lms2xx_sim_line_dead", line=self.line)
                elif self._dead:
                    continue
                else:
                    await self._send(item)
                continue
            if self.streaming and not self._stalled and not self._dead:
                now = loop.time()
                if now < next_scan:
                    await self._wait_reply(next_scan - now)
                    continue
                next_scan = max(next_scan + 1.0 / SCAN_RATE_HZ, now)
                if self._recorded is None:
                    frame = self.scan_telegram()
                else:
                    frame = next(self._recorded)
                    self.stats["scans"] += 1
                if self._cut_next:
                    self._cut_next = False
                    frame = frame[: len(frame) // 2]
                    self.stats["frames_cut"] += 1
                await self._send(frame, interruptible=True)
                self.stats["scans_sent"] += 1
            else:
                await self._wait_reply(0.05)

    async def _wait_reply(self, timeout: float) -> None:
        # poll the reply queue without consuming it
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while self._replies.empty() and loop.time() < end:
            await asyncio.sleep(min(0.002, max(0.0, end - loop.time())))
