"""The blocking client of the status socket that ``augv status`` and ``augv watch`` use.
"""

from __future__ import annotations

import json
import os
import socket
import stat
from pathlib import Path
from typing import Any

from augv.app.vehicle.status.codec import quote
from augv.core.errors import AugvError

# A client reads lines up to this long: a MAP of the largest grid the configuration allows
# (4096 x 4096 cells, base64) fits.
CLIENT_MAX_LINE = 32 * 1024 * 1024


class StatusUnavailable(AugvError):
    """No status server answers at the path, or the connection to it was lost."""


class StatusClient:
    """A blocking client of the status socket (the ``augv status`` and ``augv watch`` commands).

    ``connect()`` returns the server's VERSION; :class:`StatusUnavailable` says why there is
    none, naming the path. ``receive()`` raises ``TimeoutError`` when nothing arrives in time
    and :class:`StatusUnavailable` when the server goes away.
    """

    def __init__(self, path: str | os.PathLike[str], timeout_s: float = 2.0) -> None:
        self.path = Path(path)
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._buf = bytearray()

    def connect(self) -> dict[str, Any]:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(self.timeout_s)
        try:
            sock.connect(str(self.path))
        except OSError as exc:
            sock.close()
            raise StatusUnavailable(self._why(exc)) from None
        self._sock = sock
        try:
            first = self.receive()
        except TimeoutError:
            self.close()
            raise StatusUnavailable(
                f"{self.path}: no answer within {self.timeout_s:g} s"
            ) from None
        except StatusUnavailable:
            self.close()
            raise
        if first.get("class") == "ERROR":
            self.close()
            raise StatusUnavailable(f"{self.path}: refused: {first.get('message')}")
        if first.get("class") != "VERSION":
            self.close()
            raise StatusUnavailable(f"{self.path}: not an augv status socket (first object "
                                    f"{first.get('class')!r}, expected VERSION)")
        return first

    def _why(self, exc: OSError) -> str:
        p = self.path
        if isinstance(exc, FileNotFoundError):
            return (f"no status socket at {p}: augv is not running, or it serves another path "
                    "(give --socket PATH; augv sim's is its run directory's status.sock, found "
                    "without --socket from the directory it was started in)")
        if isinstance(exc, PermissionError):
            return f"permission denied connecting to {p}: the socket's group may connect"
        if isinstance(exc, ConnectionRefusedError):
            try:
                is_sock = stat.S_ISSOCK(p.lstat().st_mode)
            except OSError:
                is_sock = True
            if not is_sock:
                return f"{p} is not a socket"
            return f"nothing is listening at {p}: a stale socket, augv is not running"
        if isinstance(exc, TimeoutError):
            return f"no answer from {p} within {self.timeout_s:g} s"
        return f"cannot connect to {p}: {exc.strerror or exc}"

    def send(self, request: str) -> None:
        if self._sock is None:
            raise StatusUnavailable(f"{self.path}: not connected")
        try:
            self._sock.sendall(request.encode("utf-8") + b"\n")
        except OSError as exc:
            raise StatusUnavailable(f"{self.path}: connection lost: {exc.strerror or exc}") \
                from None

    def receive(self, timeout_s: float | None = None) -> dict[str, Any]:
        """The next object; waits up to ``timeout_s`` (default: the client's timeout)."""
        if self._sock is None:
            raise StatusUnavailable(f"{self.path}: not connected")
        self._sock.settimeout(self.timeout_s if timeout_s is None else timeout_s)
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = bytes(self._buf[:nl])
                del self._buf[: nl + 1]
                try:
                    obj = json.loads(line)
                except ValueError:
                    raise StatusUnavailable(
                        f"{self.path}: the server sent a line that is not JSON: {quote(line)}"
                    ) from None
                if not isinstance(obj, dict) or "class" not in obj:
                    raise StatusUnavailable(f"{self.path}: the server sent {quote(line)}, not "
                                            "an object with a class")
                return obj
            if len(self._buf) > CLIENT_MAX_LINE:
                raise StatusUnavailable(f"{self.path}: a line longer than {CLIENT_MAX_LINE} "
                                        "bytes")
            try:
                chunk = self._sock.recv(1 << 16)
            except TimeoutError:
                raise
            except OSError as exc:
                raise StatusUnavailable(f"{self.path}: connection lost: "
                                        f"{exc.strerror or exc}") from None
            if not chunk:
                raise StatusUnavailable(f"{self.path}: the server closed the connection")
            self._buf += chunk

    def request(self, request: str, expect: str) -> dict[str, Any]:
        """Send ``request`` and return the first ``expect`` object after it (a FRAME that was
        on its way is skipped); an ERROR becomes :class:`AugvError` with its message."""
        self.send(request)
        while True:
            obj = self.receive()
            if obj["class"] == expect:
                return obj
            if obj["class"] == "ERROR":
                raise AugvError(f"{self.path}: {request.rstrip(';')}: {obj.get('message')}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._buf.clear()

    def __enter__(self) -> StatusClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
