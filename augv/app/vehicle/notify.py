"""sd_notify: tell systemd how the service is doing, over its ``NOTIFY_SOCKET``.

A few lines over a Unix datagram socket (a path, or an abstract name written ``@name``), as the
protocol is documented in sd_notify(3): ``READY=1`` once the process can do its job,
``WATCHDOG=1`` from the frame loop, ``STATUS=...`` a one-line summary, ``STOPPING=1`` on shutdown.
Sends are non-blocking: a blocking send hangs once the socket's queue fills (a stuck or slow
manager must never stall the frame loop); a message that cannot be sent at once is dropped and
counted. Without ``NOTIFY_SOCKET`` (not started by systemd) every call does nothing.
"""

from __future__ import annotations

import os
import socket
from collections import Counter


class Notifier:
    """One datagram socket to systemd's notify socket, or nothing when there is none."""

    def __init__(self, address: str | None = None) -> None:
        address = os.environ.get("NOTIFY_SOCKET") if address is None else address
        self.counts: Counter[str] = Counter()
        self._address: str | None = None
        self._sock: socket.socket | None = None
        if not address:
            return
        if address.startswith("@"):
            address = "\0" + address[1:]  # an abstract socket name
        elif not address.startswith("/"):
            self.counts["bad_address"] += 1
            return
        self._address = address
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, *fields: str) -> bool:
        """Send ``KEY=value`` fields as one datagram; False if not sent (counted)."""
        if self._sock is None or self._address is None:
            return False
        data = "\n".join(fields).encode("utf-8", "replace")
        try:
            self._sock.sendto(data, self._address)
        except BlockingIOError:
            self.counts["dropped_full"] += 1
            return False
        except OSError:
            self.counts["send_errors"] += 1
            return False
        self.counts["sent"] += 1
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *((f"STATUS={status}",) if status else ()))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text.splitlines()[0] if text else ''}")

    def stopping(self, status: str = "") -> bool:
        return self.notify("STOPPING=1", *((f"STATUS={status}",) if status else ()))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_period_s() -> float | None:
    """Half of ``WATCHDOG_USEC`` if the watchdog is armed for this process, else None (the
    interval systemd recommends feeding at)."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid != str(os.getpid())):
        return None
    try:
        return int(usec) / 2e6
    except ValueError:
        return None
