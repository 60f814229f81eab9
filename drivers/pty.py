"""Pseudo-terminal pairs for simulated serial devices.

The simulated device holds the master end; the unmodified driver opens the slave path as if it
were ``/dev/ttyUSB0``. Closing the master is pulling the plug: the slave polls readable and its
reads return zero bytes (pyserial's ``timeout=0`` sets VMIN=0, so a hung-up slave reads empty
rather than failing), which the transport turns into ``DeviceGone`` after a few in a row. The
master, for its part, reads EIO while nobody holds the slave open. Plugging back in is a
new pair whose slave is reached through the same symbolic link (as gpsfake's ``--link`` does),
because the kernel hands out a new ``/dev/pts/N`` each time.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import secrets
import tty
from pathlib import Path


def open_pty_pair() -> tuple[int, str]:
    """A new pty: (master fd in raw, non-blocking mode, slave device path).

    The slave is set raw too (no echo, no CR/LF translation) and then closed here; bytes written
    to the master before the driver opens the slave wait in the kernel buffer."""
    master, slave = os.openpty()
    try:
        tty.setraw(master)
        tty.setraw(slave)
        path = os.ttyname(slave)
        os.set_blocking(master, False)
    except BaseException:
        os.close(master)
        raise
    finally:
        os.close(slave)
    return master, path


PTY_SLAVES = "/dev/pts/"  # where the kernel puts pseudo-terminal slaves (os.ttyname)


class LinkRefused(FileExistsError):
    """The link path holds something that is not a link to a pseudo-terminal: a user's file, a
    directory, a link elsewhere. It is left as it is."""


def is_pty_link(link: str | Path) -> bool:
    """True if ``link`` is a symbolic link to a pseudo-terminal slave, the only kind of entry
    :func:`link_slave` makes and therefore the only kind it may replace (a dangling one from an
    earlier run, gpsfake's, or a simulator's before it was plugged back in)."""
    try:
        return os.readlink(link).startswith(PTY_SLAVES)
    except OSError:  # absent, or not a symbolic link
        return False


def link_slave(path: str, link: str | Path) -> None:
    """Point the symbolic link ``link`` at the slave ``path``.

    A path that does not exist is created as the link in one step (``symlink`` never overwrites);
    an existing link to a pseudo-terminal is replaced atomically (a new link beside it, renamed
    over it), so a driver opening the path sees the old device or the new one, never none.
    Anything else at ``link`` raises :class:`LinkRefused` and is not touched; a missing folder
    or a denied write raises the ``OSError`` of ``symlink``. No temporary link outlives the call.
    """
    link = Path(link)
    try:
        os.symlink(path, link)
        return
    except FileExistsError:
        pass
    if not is_pty_link(link):
        what = "a directory" if link.is_dir() and not link.is_symlink() else "not a link to a pty"
        raise LinkRefused(errno.EEXIST, f"exists and is {what}: refusing to replace it", str(link))
    tmp = link.with_name(f".{link.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    os.symlink(path, tmp)
    try:
        os.replace(tmp, link)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


class PtyDevice:
    """The device end of a pty pair, for simulators: asyncio writes and reads on the master.

    Writing while nobody holds the slave open is what a serial line does with nobody listening:
    the kernel buffers up to its limit, after which :meth:`write` drops bytes (and counts them)
    rather than stall the simulated device."""

    def __init__(self, link: str | Path | None = None) -> None:
        self.master, self.slave_path = open_pty_pair()
        self.link = Path(link) if link is not None else None
        if self.link is not None:
            try:
                link_slave(self.slave_path, self.link)
            except BaseException:
                self.close()
                raise
        self.dropped_bytes = 0

    @property
    def path(self) -> str:
        """The path a driver should open: the link if there is one, else the slave itself."""
        return str(self.link) if self.link is not None else self.slave_path

    @property
    def closed(self) -> bool:
        return self.master < 0

    def write_nowait(self, data: bytes) -> int:
        """Write what the kernel accepts now; the rest is dropped and counted."""
        if self.master < 0:
            self.dropped_bytes += len(data)
            return 0
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, OSError):
            n = 0
        self.dropped_bytes += len(data) - n
        return n

    async def write(self, data: bytes, timeout_s: float = 0.5) -> int:
        """Write ``data``, waiting up to ``timeout_s`` for room; returns the bytes accepted."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        view = memoryview(data)
        sent = 0
        while view and self.master >= 0:
            try:
                n = os.write(self.master, view)
            except BlockingIOError:
                n = 0
            except OSError:
                break
            sent += n
            view = view[n:]
            if view:
                if loop.time() >= deadline:
                    break
                await asyncio.sleep(0.001)
        self.dropped_bytes += len(view)
        return sent

    async def read(self, max_bytes: int = 4096, timeout_s: float = 1.0) -> bytes:
        """Bytes the driver wrote, or b"" if none came within ``timeout_s`` (or nobody listens:
        a master whose slave is closed reads EIO, which is silence from the device's side)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while self.master >= 0:
            try:
                data = os.read(self.master, max_bytes)
                if data:
                    return data
            except BlockingIOError:
                pass
            except OSError:
                pass
            if loop.time() >= deadline:
                break
            await asyncio.sleep(0.002)
        return b""

    def close(self) -> None:
        """Pull the plug: the driver's end sees EOF. Idempotent. The link is left dangling,
        as ``/dev/ttyUSB0`` disappears when the adapter is unplugged."""
        fd, self.master = self.master, -1
        if fd >= 0:
            os.close(fd)

    def remove_link(self) -> bool:
        """Remove the link if it still points at this device's slave; whatever else has taken
        its place since (a newer device's link, a user's file) stays. True if removed."""
        if self.link is None:
            return False
        try:
            if os.readlink(self.link) != self.slave_path:
                return False
            self.link.unlink()
        except OSError:
            return False
        return True
