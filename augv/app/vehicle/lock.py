"""One navigation process per bus: the instance lock ``augv run`` takes before anything else.

Two navigation processes on one bus both send ``NAV_Command``: the VCU sees two alive counters
interleaved, rejects most frames and follows whichever it accepts. So ``augv run`` takes an
exclusive ``flock`` on a lock file for its bus before it warms up, opens the bus or writes a
recording, and a second one on the same bus is refused at once, with the holder's PID, exit 1.
The lock is the kernel's: it goes with the process however that ends (even SIGKILL), so there is
never a stale lock to clear by hand; the file itself stays, holding the last holder's PID.

The bus is named by its interface, its channel and the network namespace the process runs in
(``can0`` is a different bus in another namespace); the file is in the runtime folder of the
status socket (:func:`augv.app.vehicle.status.paths.runtime_dir`), e.g.
``/run/augv/bus-socketcan-can0-net4026531840.lock``. A process started by hand has another
runtime folder than the service's, so it also looks at the service's lock in ``/run/augv``
(opened read-only: an operator in the service's group may), and is refused while the service
holds it. python-can's ``virtual`` bus lives inside one process, so two processes can never
share one: it takes no lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
from pathlib import Path

from augv.core.errors import AugvError
from augv.core.log import get_logger
from drivers.can_bus import CanConfig

log = get_logger(__name__)

SERVICE_DIR = Path("/run/augv")  # systemd/augv.service's RuntimeDirectory


class InstanceRefused(AugvError):
    """Another process holds the bus (exit status 1: the environment, not the input)."""


def _netns() -> str:
    """The network namespace of this process, as its inode number (``net4026531840``)."""
    try:
        return f"net{os.stat('/proc/self/ns/net').st_ino}"
    except OSError:
        return "net"


def lock_path(can: CanConfig, folder: Path) -> Path:
    """The lock file of the bus ``can`` names, in ``folder``."""
    channel = re.sub(r"[^A-Za-z0-9_.-]", "_", can.channel)
    port = f"-{can.port}" if can.interface == "udp_multicast" else ""
    return folder / f"bus-{can.interface}-{channel}{port}-{_netns()}.lock"


class InstanceLock:
    """``acquire()`` or :class:`InstanceRefused`; held until ``release()`` or the process ends."""

    def __init__(self, path: Path, others: tuple[Path, ...] = ()) -> None:
        self.path = path
        self.others = tuple(o for o in others if o != path)  # other processes' locks to respect
        self._fd: int | None = None

    @classmethod
    def for_bus(
        cls, can: CanConfig, folder: Path, service_dir: Path = SERVICE_DIR
    ) -> InstanceLock | None:
        """The lock of ``can``'s bus, or None for a bus no other process can share."""
        if can.interface == "virtual":
            return None
        return cls(lock_path(can, folder), (lock_path(can, service_dir),))

    def acquire(self) -> None:
        for other in self.others:
            _respect(other)
        path = self.path
        try:
            path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o640)
        except OSError as exc:
            raise InstanceRefused(
                f"instance lock {path}: cannot be opened: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _read_pid(fd)
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise InstanceRefused(
                    f"instance lock {path}: cannot be taken: {exc.strerror or exc}") from None
            raise _refused(path, holder) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        log.info("instance_lock_taken", path=str(path), pid=os.getpid())

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)  # the kernel drops the lock with the last descriptor
            self._fd = None

    def __enter__(self) -> InstanceLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _refused(path: Path, holder: int | None) -> InstanceRefused:
    who = f"PID {holder}" if holder else "another process"
    return InstanceRefused(
        f"another augv run ({who}) already drives this bus (lock {path}): two navigation "
        "processes on one bus would both send NAV_Command"
    )


def _respect(path: Path) -> None:
    """Refuse if another process holds the lock at ``path`` (read-only: it may be another
    user's); a lock nobody holds, or none there, is no obstacle."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise _refused(path, _read_pid(fd)) from None
    finally:
        os.close(fd)


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None
