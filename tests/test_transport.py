"""Transports against real pseudo-terminals and real sockets on 127.0.0.1."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from collections.abc import AsyncIterator, Iterator

import pytest
import structlog

from augv.core.config import load_section
from augv.core.errors import ConfigError
from drivers.lifecycle import Backoff
from drivers.pty import PtyDevice, open_pty_pair
from drivers.transport import (
    UART_FIFO_BYTES,
    DeviceGone,
    SerialTransport,
    TcpTransport,
    TransportConfig,
    open_transport,
)

T = 5.0  # every await in these tests has a timeout




@pytest.fixture
def pty_device(tmp_path) -> Iterator[PtyDevice]:
    dev = PtyDevice(link=tmp_path / "ttyGPS")
    yield dev
    dev.close()


def test_open_pty_pair_is_raw_and_nonblocking() -> None:
    master, path = open_pty_pair()
    try:
        assert path.startswith("/dev/pts/")
        assert not os.get_blocking(master)
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(master, b"a\r\nb\x03\x00")
            # raw: no CR/LF translation, no ^C signal, NUL passes through
            assert os.read(fd, 100) == b"a\r\nb\x03\x00"
        finally:
            os.close(fd)
    finally:
        os.close(master)


def test_serial_reads_and_writes_through_pty(run, pty_device: PtyDevice) -> None:
    async def body() -> None:
        tr = SerialTransport(pty_device.path, 9600, name="gps")
        await tr.open()
        try:
            assert tr.is_open
            pty_device.write_nowait(b"$GPGGA,hello\r\n")
            got = b""
            while len(got) < 14:
                got += await asyncio.wait_for(tr.read(), T)
            assert got == b"$GPGGA,hello\r\n"
            await asyncio.wait_for(tr.write(b"\x02\x00\x02\x00\x30\x01"), T)
            assert await pty_device.read(timeout_s=T) == b"\x02\x00\x02\x00\x30\x01"
            await asyncio.wait_for(tr.set_baudrate(38400), T)
            assert tr.baudrate == 38400
        finally:
            await tr.close()
            await tr.close()  # idempotent
        assert not tr.is_open

    run(body())


def test_serial_pulled_plug_raises_device_gone_not_busy_loop(run, pty_device: PtyDevice) -> None:
    async def body() -> None:
        tr = SerialTransport(pty_device.path, 9600)
        await tr.open()
        try:
            pty_device.close()
            with pytest.raises(DeviceGone):
                await asyncio.wait_for(tr.read(), T)
        finally:
            await tr.close()

    run(body())


def test_serial_read_waits_without_spinning(run,
    pty_device: PtyDevice, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An idle but present device is not gone: read blocks until bytes arrive, and reads the
    descriptor about once while idle (a loop of sleep(0) and read would make thousands)."""
    calls = {"n": 0}
    real_read = os.read

    async def body() -> None:
        tr = SerialTransport(pty_device.path, 9600)
        await tr.open()
        fd = tr._fd

        def counting_read(f: int, n: int) -> bytes:
            if f == fd:
                calls["n"] += 1
            return real_read(f, n)

        monkeypatch.setattr(os, "read", counting_read)
        try:
            task = asyncio.ensure_future(tr.read())
            await asyncio.sleep(0.2)
            assert not task.done()
            idle_reads = calls["n"]
            pty_device.write_nowait(b"x")
            assert await asyncio.wait_for(task, T) == b"x"
        finally:
            await tr.close()
        assert 1 <= idle_reads <= 2, idle_reads

    run(body())


def test_close_wakes_a_pending_read_and_spares_a_newer_reader(run, pty_device: PtyDevice) -> None:
    """close() ends a read pending in another task with DeviceGone; that read's clean-up must
    not remove the reader a later read registered on the reopened port (same fd number)."""

    async def body() -> None:
        tr = SerialTransport(pty_device.path, 9600)
        await tr.open()
        try:
            old = asyncio.ensure_future(tr.read())
            await asyncio.sleep(0.05)
            await tr.close()
            await tr.open()
            new = asyncio.ensure_future(tr.read())
            await asyncio.sleep(0.05)
            old.cancel()  # whatever state it is in, its clean-up runs now
            with pytest.raises((DeviceGone, asyncio.CancelledError)):
                await asyncio.wait_for(old, T)
            await asyncio.sleep(0.2)  # pyserial flushed input at the open; write after it
            pty_device.write_nowait(b"fresh")
            assert await asyncio.wait_for(new, T) == b"fresh"
        finally:
            await tr.close()

    run(body())


def test_close_raises_device_gone_in_the_pending_reader(run, pty_device: PtyDevice) -> None:
    async def body() -> None:
        tr = SerialTransport(pty_device.path, 9600)
        await tr.open()
        pending = asyncio.ensure_future(tr.read())
        await asyncio.sleep(0.05)
        await tr.close()
        with pytest.raises(DeviceGone, match="closed"):
            await asyncio.wait_for(pending, T)

    run(body())


def test_drain_timeout_is_logged(run, pty_device: PtyDevice) -> None:
    class Stuck:  # a pty always reports an empty queue; a held-off UART does not
        out_waiting = 12

    async def body() -> list[dict[str, object]]:
        tr = SerialTransport(pty_device.path, 9600, name="laser")
        await tr.open()
        real = tr._serial
        try:
            tr._serial = Stuck()  # type: ignore[assignment]
            with structlog.testing.capture_logs() as events:
                assert await tr.drain(timeout_s=0.05) is False
        finally:
            tr._serial = real
            await tr.close()
        return events

    (event,) = [e for e in run(body()) if e["event"] == "serial_drain_timeout"]  # type: ignore
    assert event["device"] == "laser" and event["waiting"] == 12


def test_set_baudrate_waits_for_the_uart_fifo(run, pty_device: PtyDevice) -> None:
    """The last bytes may still sit in the UART after the kernel queue is empty: the speed
    changes only once the FIFO had time to send them at the old speed. The moment of the change
    is recorded on the port itself and compared with the moment of the last write."""
    changes: list[tuple[int, float]] = []

    class Spy:  # the pyserial port, with its speed changes timed
        def __init__(self, real: object) -> None:
            object.__setattr__(self, "_real", real)

        def __getattr__(self, name: str) -> object:
            return getattr(self._real, name)

        def __setattr__(self, name: str, value: object) -> None:
            if name == "baudrate":
                changes.append((value, asyncio.get_running_loop().time()))  # type: ignore[arg-type]
            setattr(self._real, name, value)

    async def body() -> float:
        tr = SerialTransport(pty_device.path, 9600)
        await tr.open()
        tr._serial = Spy(tr._serial)  # type: ignore[assignment]
        try:
            await tr.set_baudrate(19200)  # nothing written since the open
            assert [b for b, _ in changes] == [19200]
            await tr.write(b"\x02\x00\x02\x00\x20\x42")
            written = tr._last_write_t
            await tr.set_baudrate(38400)
            return written
        finally:
            await tr.close()

    written = run(body())
    (baud, at) = changes[1]
    assert baud == 38400
    assert at >= written + UART_FIFO_BYTES * 10 / 19200  # the FIFO's time at the old speed


def test_serial_open_missing_device_raises_device_gone(run, tmp_path) -> None:
    async def body() -> None:
        tr = SerialTransport(str(tmp_path / "nothing"), 9600)
        with pytest.raises(DeviceGone, match="cannot open"):
            await tr.open()
        assert not tr.is_open
        with pytest.raises(DeviceGone):
            await tr.read()
        await tr.close()

    run(body())


@contextlib.asynccontextmanager
async def echo_server() -> AsyncIterator[tuple[int, list[asyncio.StreamWriter]]]:
    clients: list[asyncio.StreamWriter] = []

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        clients.append(writer)
        try:
            while data := await reader.read(100):
                writer.write(data.upper())
                await writer.drain()
        except ConnectionError:
            pass
        finally:
            writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    yield port, clients
    for w in clients:
        w.close()
    server.close()
    await asyncio.wait_for(server.wait_closed(), T)


def test_tcp_round_trip_and_peer_close(run) -> None:
    async def body() -> None:
        async with echo_server() as (port, clients):
            tr = TcpTransport("127.0.0.1", port, name="laser")
            await tr.open()
            try:
                await tr.write(b"snm")
                assert await asyncio.wait_for(tr.read(), T) == b"SNM"
                clients[0].close()
                with pytest.raises(DeviceGone):
                    await asyncio.wait_for(tr.read(), T)
            finally:
                await tr.close()
                await tr.close()

    run(body())


def test_tcp_keepalive_is_on_with_short_timers(run) -> None:
    """A peer that vanishes without a FIN (power cut behind a switch) is found by keepalive."""

    async def body() -> None:
        async with echo_server() as (port, _clients):
            tr = open_transport(
                load_section(
                    TransportConfig,
                    {"kind": "tcp", "tcp_port": port, "keepalive_idle_s": 3.0},
                    "t",
                )
            )
            await tr.open()
            try:
                sock = tr._writer.get_extra_info("socket")  # type: ignore[attr-defined]
                assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE) == 1
                assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_KEEPIDLE) == 3
                assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_KEEPINTVL) == 1
                assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_KEEPCNT) == 3
                assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_USER_TIMEOUT) == 6000
            finally:
                await tr.close()
            off = TcpTransport("127.0.0.1", port, keepalive_idle_s=0.0)
            await off.open()
            try:
                sock = off._writer.get_extra_info("socket")  # type: ignore[union-attr]
                assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE) == 0
            finally:
                await off.close()

    run(body())


def test_tcp_connection_refused_is_device_gone(run) -> None:
    async def body() -> None:
        server = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        server.close()
        await server.wait_closed()
        tr = TcpTransport("127.0.0.1", port, connect_timeout_s=1.0)
        with pytest.raises(DeviceGone, match="cannot connect"):
            await tr.open()
        await tr.close()

    run(body())


def test_backoff_doubles_to_cap_and_resets() -> None:
    b = Backoff(initial_s=0.1, factor=2.0, cap_s=0.5)
    assert [round(b.next_delay(), 6) for _ in range(5)] == [0.1, 0.2, 0.4, 0.5, 0.5]
    b.reset()
    assert b.next_delay() == 0.1
    with pytest.raises(ValueError):
        Backoff(initial_s=0)


def test_open_transport_by_configuration() -> None:
    s = open_transport(
        load_section(TransportConfig, {"port": "/dev/ttyS3", "baudrate": 38400}, "t")
    )
    assert isinstance(s, SerialTransport) and (s.port, s.baudrate) == ("/dev/ttyS3", 38400)
    t = open_transport(
        load_section(TransportConfig, {"kind": "tcp", "host": "10.0.0.2", "tcp_port": 2112}, "t")
    )
    assert isinstance(t, TcpTransport) and (t.host, t.port) == ("10.0.0.2", 2112)
    with pytest.raises(ConfigError, match="kind"):
        load_section(TransportConfig, {"kind": "usb"}, "t")
