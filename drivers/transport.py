"""Byte transports for device drivers: serial ports and TCP sockets behind one asyncio interface.

A driver owns one :class:`Transport`, reads whatever bytes arrive and hands them to a pure
decoder. Every way a device can vanish (EOF, a readable port that yields no bytes, EIO on an
unplugged USB adapter or a closed pty, a reset socket) surfaces as :class:`DeviceGone`, so the
driver's lifecycle (:mod:`drivers.lifecycle`) has one thing to catch before it closes, backs
off and reopens.

The serial transport puts the port's file descriptor in non-blocking mode and waits on it with
``loop.add_reader``: no thread per port, and a dead port cannot become a busy loop because a
readable-but-empty descriptor is declared gone after a few consecutive empty reads.
"""

from __future__ import annotations

import abc
import asyncio
import collections
import contextlib
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from augv.core.config import spec
from augv.core.errors import DeviceGone
from augv.core.log import get_logger

log = get_logger(__name__)

# A readable descriptor that yields no bytes this many times in a row is at EOF: the pty's
# other end is closed or the USB adapter is unplugged. More than one tolerates a spurious wake-up.
EMPTY_READS_GONE = 3

UART_FIFO_BYTES = 64
"""Bytes a UART (or USB adapter) may still hold after the kernel's output queue is empty: the
16550's 16, an FTDI's 64 or more. Changing the speed before they are out garbles them."""


class Transport(abc.ABC):
    """One byte stream to one device. ``read`` returns at least one byte or raises."""

    name: str

    @abc.abstractmethod
    async def open(self) -> None:
        """Open the device; raises :class:`DeviceGone` when it cannot be opened."""

    @abc.abstractmethod
    async def read(self, max_bytes: int = 4096) -> bytes:
        """Wait for and return 1..max_bytes bytes; raises :class:`DeviceGone`."""

    @abc.abstractmethod
    async def write(self, data: bytes) -> None:
        """Write all of ``data``; raises :class:`DeviceGone`."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the device; safe to call more than once and on a transport never opened."""

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...


class SerialTransport(Transport):
    """A serial port (or pty slave) through pyserial for its settings, read on the event loop."""

    def __init__(self, port: str, baudrate: int = 9600, name: str = "") -> None:
        self.port = port
        self.baudrate = baudrate
        self.name = name or port
        self._serial: serial.Serial | None = None
        self._fd: int = -1
        # Bumped by every open and close: a wait registered on an older descriptor must not
        # remove the reader of a newer one that happens to reuse its number.
        self._generation = 0
        self._waiters: set[asyncio.Future[None]] = set()
        self._last_write_t = -1e9
        # told of every change of speed (a recorder: a driver starts its framer afresh then)
        self.on_baudrate: Callable[[int], None] | None = None

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    async def open(self) -> None:
        if self._serial is not None:
            return
        try:
            # timeout=0: pyserial leaves the descriptor non-blocking; exclusive keeps a second
            # process (a stray gpsd) from interleaving reads with ours.
            ser = serial.Serial(
                port=self.port, baudrate=self.baudrate, timeout=0, write_timeout=0, exclusive=True
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceGone(f"{self.name}: cannot open {self.port}: {exc}") from exc
        self._serial = ser
        self._fd = ser.fileno()
        self._generation += 1
        os.set_blocking(self._fd, False)

    async def read(self, max_bytes: int = 4096) -> bytes:
        if self._serial is None:
            raise DeviceGone(f"{self.name}: not open")
        fd = self._fd
        empty = 0
        while True:
            try:
                data = os.read(fd, max_bytes)
            except BlockingIOError:
                data = None
            except OSError as exc:
                raise DeviceGone(f"{self.name}: read failed: {exc}") from exc
            if data:
                return data
            if data == b"":
                empty += 1
                if empty >= EMPTY_READS_GONE:
                    raise DeviceGone(f"{self.name}: {empty} zero-byte reads (device unplugged?)")
            await self._wait(fd, readable=True)

    async def _wait(self, fd: int, *, readable: bool) -> None:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        generation = self._generation

        def ready() -> None:
            if not fut.done():
                fut.set_result(None)

        try:
            if readable:
                loop.add_reader(fd, ready)
            else:
                loop.add_writer(fd, ready)
        except (OSError, ValueError) as exc:
            raise DeviceGone(f"{self.name}: cannot wait on descriptor: {exc}") from exc
        self._waiters.add(fut)
        try:
            await fut  # close() ends it with DeviceGone
        finally:
            self._waiters.discard(fut)
            if generation == self._generation:  # else close() removed it, and fd may be reused
                if readable:
                    loop.remove_reader(fd)
                else:
                    loop.remove_writer(fd)

    async def write(self, data: bytes) -> None:
        if self._serial is None:
            raise DeviceGone(f"{self.name}: not open")
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                raise DeviceGone(f"{self.name}: write failed: {exc}") from exc
            view = view[n:]
            if view:
                await self._wait(self._fd, readable=False)
            if self._serial is None:
                raise DeviceGone(f"{self.name}: closed while writing")
        self._last_write_t = asyncio.get_running_loop().time()

    async def drain(self, timeout_s: float | None = None) -> bool:
        """Wait until the kernel's output queue is empty; False (and logged) if it is not
        within ``timeout_s`` (a flow-controlled line held off, or a wedged adapter)."""
        if self._serial is None:
            raise DeviceGone(f"{self.name}: not open")
        if timeout_s is None:
            # Time to send a full 4 KiB kernel buffer at 10 bits a byte, plus slack.
            timeout_s = 1.0 + 4096 * 10 / max(self.baudrate, 1)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            ser = self._serial
            if ser is None:
                raise DeviceGone(f"{self.name}: closed while draining")
            try:
                waiting = ser.out_waiting
            except (serial.SerialException, OSError) as exc:
                raise DeviceGone(f"{self.name}: cannot query output queue: {exc}") from exc
            if waiting == 0:
                return True
            self._last_write_t = loop.time()  # bytes still leaving: the FIFO is being filled
            if loop.time() >= deadline:
                log.warning(
                    "serial_drain_timeout", device=self.name, waiting=waiting, after_s=timeout_s
                )
                return False
            await asyncio.sleep(0.002)

    async def set_baudrate(self, baudrate: int) -> None:
        """Change the line speed once everything already written has left the port: the
        kernel's queue, then the UART's FIFO (:data:`UART_FIFO_BYTES` at the old speed)."""
        if self._serial is None:
            self.baudrate = baudrate
            if self.on_baudrate is not None:
                self.on_baudrate(baudrate)
            return
        await self.drain()
        loop = asyncio.get_running_loop()
        fifo_s = UART_FIFO_BYTES * 10 / max(self.baudrate, 1)
        left = self._last_write_t + fifo_s - loop.time()
        if left > 0:
            await asyncio.sleep(left)
        if self._serial is None:
            raise DeviceGone(f"{self.name}: closed while changing speed")
        try:
            self._serial.baudrate = baudrate
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceGone(f"{self.name}: cannot set {baudrate} baud: {exc}") from exc
        self.baudrate = baudrate
        log.info("serial_baudrate_set", device=self.name, baudrate=baudrate)
        if self.on_baudrate is not None:
            self.on_baudrate(baudrate)

    async def close(self) -> None:
        ser, fd, self._serial, self._fd = self._serial, self._fd, None, -1
        self._generation += 1
        if fd >= 0:
            loop = asyncio.get_running_loop()
            loop.remove_reader(fd)
            loop.remove_writer(fd)
        for fut in list(self._waiters):  # a read or write pending in another task
            if not fut.done():
                fut.set_exception(DeviceGone(f"{self.name}: closed"))
        if ser is not None:
            # Closing a port whose device vanished may fail; it is closed either way.
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()


class TcpTransport(Transport):
    """A TCP client connection through asyncio streams.

    TCP keepalive is on with short timers: a peer that vanishes without closing (power cut,
    cable pulled between switch and converter) makes a pending read fail with ETIMEDOUT after
    about ``keepalive_idle_s + keepalive_count * keepalive_interval_s`` instead of never.
    ``keepalive_idle_s = 0`` leaves it off."""

    def __init__(
        self,
        host: str,
        port: int,
        name: str = "",
        connect_timeout_s: float = 5.0,
        keepalive_idle_s: float = 2.0,
        keepalive_interval_s: float = 1.0,
        keepalive_count: int = 3,
    ) -> None:
        self.host = host
        self.port = port
        self.name = name or f"{host}:{port}"
        self.connect_timeout_s = connect_timeout_s
        self.keepalive_idle_s = keepalive_idle_s
        self.keepalive_interval_s = keepalive_interval_s
        self.keepalive_count = keepalive_count
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    async def open(self) -> None:
        if self._writer is not None:
            return
        try:
            # asyncio.timeout, not wait_for: on 3.11 wait_for can swallow a cancellation that
            # arrives as the connection completes, leaving a driver that will not stop.
            async with asyncio.timeout(self.connect_timeout_s):
                reader, writer = await asyncio.open_connection(self.host, self.port)
        except (TimeoutError, OSError) as exc:
            raise DeviceGone(
                f"{self.name}: cannot connect to {self.host}:{self.port}: {exc!r}"
            ) from exc
        sock = writer.get_extra_info("socket")
        if sock is not None and self.keepalive_idle_s > 0:
            _set_keepalive(
                sock, self.keepalive_idle_s, self.keepalive_interval_s, self.keepalive_count
            )
        self._reader, self._writer = reader, writer

    async def read(self, max_bytes: int = 4096) -> bytes:
        if self._reader is None:
            raise DeviceGone(f"{self.name}: not open")
        try:
            data = await self._reader.read(max_bytes)
        except OSError as exc:
            raise DeviceGone(f"{self.name}: read failed: {exc!r}") from exc
        if not data:
            raise DeviceGone(f"{self.name}: connection closed by peer")
        return data

    async def write(self, data: bytes) -> None:
        if self._writer is None:
            raise DeviceGone(f"{self.name}: not open")
        try:
            self._writer.write(data)
            await self._writer.drain()
        except OSError as exc:
            raise DeviceGone(f"{self.name}: write failed: {exc!r}") from exc

    async def close(self) -> None:
        writer, self._writer, self._reader = self._writer, None, None
        if writer is not None:
            writer.close()
            # The peer may be gone; the socket is closed on our side regardless.
            # asyncio.timeout, not wait_for: a cancellation must never be swallowed here
            with contextlib.suppress(TimeoutError, OSError):
                async with asyncio.timeout(1.0):
                    await writer.wait_closed()


class UdpTransport(Transport):
    """Datagrams received on a bound UDP port (a sender on the vehicle's network, such as the
    road-detection module). :meth:`read` gives one datagram, as sent (an empty one too),
    whatever ``max_bytes``; what arrives while nobody reads waits, up to ``backlog``
    datagrams (older ones dropped, counted in ``dropped``). ``port`` 0 binds a free port,
    ``port`` says which once open. Nothing is written: a receiver only."""

    def __init__(self, host: str, port: int, name: str = "", backlog: int = 64) -> None:
        self.host = host
        self.port = port
        self.name = name or f"udp {host}:{port}"
        self.backlog = backlog
        self.dropped = 0
        self._transport: asyncio.DatagramTransport | None = None
        self._queue: collections.deque[bytes] = collections.deque()
        self._waiter: asyncio.Future[None] | None = None

    @property
    def is_open(self) -> bool:
        return self._transport is not None

    async def open(self) -> None:
        if self._transport is not None:
            return
        loop = asyncio.get_running_loop()
        udp = self

        class Protocol(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: object) -> None:
                udp._arrived(data)

        try:
            transport, _ = await loop.create_datagram_endpoint(
                Protocol, local_addr=(self.host, self.port)
            )
        except OSError as exc:
            raise DeviceGone(f"{self.name}: cannot bind {self.host}:{self.port}: {exc!r}") from exc
        self._transport = transport
        self.port = transport.get_extra_info("sockname")[1]
        self._queue.clear()

    def _arrived(self, data: bytes) -> None:
        if len(self._queue) >= self.backlog:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append(data)
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    async def read(self, max_bytes: int = 65536) -> bytes:
        while not self._queue:
            if self._transport is None:
                raise DeviceGone(f"{self.name}: not open")
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter  # close() ends it with DeviceGone
            finally:
                self._waiter = None
        return self._queue.popleft()

    async def write(self, data: bytes) -> None:
        raise DeviceGone(f"{self.name}: a receiver, it sends nothing")

    async def close(self) -> None:
        transport, self._transport = self._transport, None
        if transport is not None:
            transport.close()
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_exception(DeviceGone(f"{self.name}: closed"))


def _set_keepalive(sock: socket.socket, idle_s: float, interval_s: float, count: int) -> None:
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    # Linux names; elsewhere the system's (two-hour) defaults apply
    for opt, value in (
        ("TCP_KEEPIDLE", idle_s),
        ("TCP_KEEPINTVL", interval_s),
        ("TCP_KEEPCNT", count),
    ):
        if hasattr(socket, opt):
            sock.setsockopt(socket.IPPROTO_TCP, getattr(socket, opt), max(1, round(value)))
    if hasattr(socket, "TCP_USER_TIMEOUT"):
        # unacknowledged sent data: give up after the same time keepalive would
        timeout_ms = round((idle_s + interval_s * count) * 1000)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_USER_TIMEOUT, timeout_ms)


@dataclass(frozen=True)
class TransportConfig:
    """Which byte stream a device is on. A TOML table such as
    ``{kind = "serial", port = "/dev/ttyUSB0", baudrate = 9600}`` or
    ``{kind = "tcp", host = "192.168.0.1", tcp_port = 2111}``."""

    kind: str = field(default="serial", metadata=spec(choices=("serial", "tcp")))
    port: str = field(default="/dev/ttyUSB0", metadata=spec(doc="serial device path"))
    baudrate: int = field(default=9600, metadata=spec(min=50, max=4_000_000))
    host: str = field(default="127.0.0.1", metadata=spec(doc="TCP host"))
    tcp_port: int = field(default=2111, metadata=spec(min=1, max=65535))
    name: str = field(default="", metadata=spec(doc="name in log events; default from the port"))
    connect_timeout_s: float = field(default=5.0, metadata=spec(min=0.01, max=600.0))
    keepalive_idle_s: float = field(
        default=2.0, metadata=spec(min=0.0, max=7200.0, doc="TCP keepalive; 0: off")
    )
    keepalive_interval_s: float = field(default=1.0, metadata=spec(min=1.0, max=600.0))
    keepalive_count: int = field(default=3, metadata=spec(min=1, max=100))


def open_transport(cfg: TransportConfig) -> Transport:
    """The transport ``cfg`` describes, not yet opened (the driver opens and reopens it)."""
    if cfg.kind == "serial":
        return SerialTransport(cfg.port, cfg.baudrate, name=cfg.name)
    if cfg.kind == "tcp":
        return TcpTransport(
            cfg.host,
            cfg.tcp_port,
            name=cfg.name,
            connect_timeout_s=cfg.connect_timeout_s,
            keepalive_idle_s=cfg.keepalive_idle_s,
            keepalive_interval_s=cfg.keepalive_interval_s,
            keepalive_count=cfg.keepalive_count,
        )
    raise ValueError(f"unknown transport kind {cfg.kind!r}")
