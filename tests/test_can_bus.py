"""What drivers/can_bus.py relies on in python-can, checked against the installed release.

The bus device routes receive errors of python-can's asyncio Notifier into its queue with two
subclasses (upstream hardbyte/python-can#1865). They use private parts of python-can 4.6; these
tests fail loudly when a new release moves those parts, or fixes the upstream issue so that the
workaround can go."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

import can
import pytest

from drivers.can_bus import _Notifier, _Reader


class _FdBus(can.BusABC):
    """A bus with a real file descriptor whose every read fails, as a socketcan bus does when
    its interface goes down."""

    def __init__(self) -> None:
        self._a, self._b = socket.socketpair()
        super().__init__(channel="fd-test")

    def fileno(self) -> int:
        return self._a.fileno()

    def make_readable(self) -> None:
        self._b.send(b"x")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        raise can.CanOperationError("interface went down")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("down")

    def shutdown(self) -> None:
        super().shutdown()
        self._a.close()
        self._b.close()


def test_python_can_is_the_tested_minor_release() -> None:
    major, minor = (int(p) for p in can.__version__.split(".")[:2])
    assert (major, minor) == (4, 6), (
        f"python-can {can.__version__}: the CAN workaround was written against 4.6; re-check "
        "drivers/can_bus.py against the new release and update the pin in pyproject.toml"
    )


def test_the_private_parts_the_workaround_uses_exist() -> None:
    for name in ("_rx_thread", "_on_message_available", "_on_error"):
        assert callable(getattr(can.Notifier, name, None)), f"can.Notifier.{name} is gone"

    async def main() -> None:
        reader = can.AsyncBufferedReader()
        assert isinstance(reader.buffer, asyncio.Queue), "AsyncBufferedReader.buffer changed"
        bus = can.Bus(interface="virtual", channel="parts-test")
        notifier = can.Notifier(bus, [reader], loop=asyncio.get_running_loop())
        try:
            assert notifier._loop is asyncio.get_running_loop(), "Notifier._loop changed"
        finally:
            notifier.stop()
            bus.shutdown()

    asyncio.run(main())


def _error_seen_by_listener(notifier_cls: type[can.Notifier], reader: Any) -> object:
    async def main() -> object:
        loop = asyncio.get_running_loop()
        loop.set_exception_handler(lambda _loop, _ctx: None)  # upstream's error lands there
        bus = _FdBus()
        notifier = notifier_cls(bus, [reader], loop=loop)
        try:
            bus.make_readable()
            try:
                async with asyncio.timeout(0.5):
                    return await reader.get_message()
            except TimeoutError:
                return None
        finally:
            notifier.stop()
            bus.shutdown()

    return asyncio.run(main())


def test_upstream_notifier_still_loses_fd_reader_errors() -> None:
    """python-can#1865: the error of a file-descriptor read never reaches the listener. If this
    fails, upstream fixed it: drop _Notifier and _Reader from drivers/can_bus.py."""

    class Recording(can.AsyncBufferedReader):
        def on_error(self, exc: Exception) -> None:
            self.buffer.put_nowait(exc)  # type: ignore[arg-type]

    seen = _error_seen_by_listener(can.Notifier, Recording())
    if seen is not None:
        pytest.fail(f"python-can now hands the read error to the listener ({seen!r}): "
                    "python-can#1865 is fixed, the workaround in drivers/can_bus.py can go")


def test_the_workaround_delivers_the_error_into_the_queue() -> None:
    seen = _error_seen_by_listener(_Notifier, _Reader())
    assert isinstance(seen, can.CanOperationError) and "went down" in str(seen)
