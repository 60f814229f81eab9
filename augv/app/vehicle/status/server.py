"""The live status socket's server: a read-only view of the running process, newline-delimited
JSON.

The process shows its state on a local Unix stream socket in the manner of gpsd's protocol
(``docs/status.md`` describes every request and object). The frame loop calls
:meth:`StatusServer.publish` with each frame's ``FRAME`` dict and :meth:`StatusServer.set_map`
with its ``MAP`` dict, synchronously: both encode the object once, store it, and at most put the
encoded line on each watching client's bounded queue. Nothing here ever waits for a client: a
client whose queue is full is too slow and is dropped, so a stuck viewer can neither stall the
vehicle nor grow its memory. One writer task per client does the socket writes.

Requests cannot change what the process does: the only state a client can set is its own
subscription. There is no request that moves the vehicle.

gpsd's clients (gpspipe, cgps, the Python ``gps`` module) work too (:mod:`.gpsd`): a ``WATCH``
naming gpsd's keys subscribes to ``TPV`` and ``SKY`` reports of the navigation estimate instead
of ``FRAME``; ``?DEVICES;`` lists the GPS receiver and the estimate.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import json
import os
import re
import socket
import stat
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from augv import __version__
from augv.app.config import StatusConfig
from augv.app.vehicle.status import gpsd
from augv.app.vehicle.status.codec import EOL, PROTO_MAJOR, PROTO_MINOR, encode, quote
from augv.app.vehicle.status.paths import default_socket_path
from augv.core.errors import AugvError
from augv.core.log import get_logger

log = get_logger(__name__)


SOCKET_MODE = 0o660


# Connections are refused before bind() runs (a socket only accepts once it listens), but the
# file bind() creates is owner-only from the start: no moment where it is group- or
# world-writable beyond what SOCKET_MODE then allows.
_BIND_UMASK = 0o177


# What one client may have in flight in the kernel and the transport on top of its queue: the
# queue, not these buffers, is what decides that a client is too slow.
_CLIENT_SNDBUF = 64 * 1024


_CLIENT_WRITE_HIGH = 64 * 1024


# How long an answer may wait for room in the queue of a client that does not read.
REPLY_WAIT_S = 5.0


REQUESTS = ("VERSION", "WATCH", "POLL", "MAP", "DEVICES")


_TERMINATOR = re.compile(rb"[;\n]")


def _error_line(message: str) -> bytes:
    return encode({"class": "ERROR", "message": message})



class _Dropped(Exception):
    """The client was dropped while its reader waited to answer it."""


class _Client:
    __slots__ = ("closed", "id", "peer", "policy", "queue", "reader", "tasks", "watching",
                 "writer")

    def __init__(
        self, cid: int, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, queue_lines: int
    ) -> None:
        self.id = cid
        self.reader = reader
        self.writer = writer
        self.queue: asyncio.Queue[bytes | None] = asyncio.Queue(maxsize=queue_lines)
        self.watching = False  # receiving reports: FRAMEs, or gpsd's (policy.gpsd)
        self.policy = gpsd.WatchPolicy()
        self.closed = False
        self.tasks: list[asyncio.Task[None]] = []
        self.peer = _peer_credentials(writer)


def _peer_credentials(writer: asyncio.StreamWriter) -> dict[str, int]:
    """pid, uid and gid of the connected process (Linux ``SO_PEERCRED``): a dropped client is
    named by the process it was."""
    sock = writer.get_extra_info("socket")
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except (AttributeError, OSError):
        return {}
    pid, uid, gid = struct.unpack("3i", raw)
    return {"pid": pid, "uid": uid, "gid": gid}


class StatusServer:
    """The status socket of the running process.

    ``await start()`` binds the socket (mode 0660; a stale socket is replaced, anything else at
    the path is refused), ``publish(frame)`` and ``set_map(map)`` are called by the frame loop
    and never wait, ``await close()`` closes every client and removes the socket file.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        max_clients: int = 16,
        queue_lines: int = 32,
        max_request_bytes: int = 4096,
        release: str = __version__,
        make_folder: bool = False,
    ) -> None:
        self.path = Path(path)
        # only the default place (default_socket_path) gets its folder made: a path someone
        # gave must be in a folder that exists (augv.app.files, check_socket_folder)
        self.make_folder = make_folder
        self.max_clients = max_clients
        self.queue_lines = queue_lines
        self.max_request_bytes = max_request_bytes
        self._version_line = encode(
            {"class": "VERSION", "release": release, "proto_major": PROTO_MAJOR,
             "proto_minor": PROTO_MINOR}
        )
        self._server: asyncio.base_events.Server | None = None
        self._inode: tuple[int, int] | None = None
        self._clients: dict[int, _Client] = {}
        self._next_id = 1
        self._frame: bytes | None = None  # the latest FRAME, encoded, without its line end
        self._devices: tuple[gpsd.Device, ...] = (gpsd.estimate_device(0.1),)
        self._receiver: str | None = None  # the GPS receiver's path (SKY's device)
        self._map: bytes | None = None
        self._counts = {
            "accepted": 0,
            "dropped_slow": 0,
            "refused_over_limit": 0,
            "errors_sent": 0,
            "frames_published": 0,
            "frames_unencodable": 0,
            "reports_unencodable": 0,
        }

    @classmethod
    def from_config(cls, cfg: StatusConfig, release: str = __version__) -> StatusServer:
        return cls(
            cfg.socket_path or default_socket_path(),
            max_clients=cfg.max_clients,
            queue_lines=cfg.queue_lines,
            max_request_bytes=cfg.max_request_bytes,
            release=release,
            make_folder=not cfg.socket_path,
        )

    # --- lifecycle --------------------------------------------------------------------------------

    async def start(self) -> None:
        """Bind and listen. :class:`AugvError` if the path holds something that is not a stale
        socket (a file, a directory, or a socket another process serves)."""
        path = self.path
        if self.make_folder:
            path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
        elif not path.parent.is_dir():
            raise AugvError(f"status socket {path}: the folder {path.parent} does not exist "
                            "(no folder is made for a socket path given: make it first)")
        _clear_stale(path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            old = os.umask(_BIND_UMASK)
            try:
                sock.bind(str(path))
            finally:
                os.umask(old)
            st = path.lstat()
            self._inode = (st.st_dev, st.st_ino)
            os.chmod(path, SOCKET_MODE)
            self._server = await asyncio.start_unix_server(self._accept, sock=sock)
        except OSError as exc:
            sock.close()
            self._unlink()
            raise AugvError(f"status socket {path}: cannot listen: {exc.strerror or exc}") from None
        log.info("status_listening", path=str(path), max_clients=self.max_clients)

    async def close(self) -> None:
        """Stop accepting, close every client, remove the socket file (if it is still ours)."""
        if self._server is not None:
            self._server.close()
        tasks = []
        for client in list(self._clients.values()):
            tasks.extend(client.tasks)
            self._close_client(client, abort=True)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None
        self._unlink()
        log.info("status_closed", path=str(self.path), **self.stats())

    async def __aenter__(self) -> StatusServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _unlink(self) -> None:
        try:
            st = self.path.lstat()
        except OSError:
            return
        if self._inode == (st.st_dev, st.st_ino):
            with contextlib.suppress(OSError):
                self.path.unlink()
        self._inode = None

    def set_devices(self, receiver: gpsd.Device | None, frame_period_s: float) -> None:
        """What ``DEVICES`` lists (the GPS receiver, the navigation estimate) and the device of
        the ``SKY`` reports: the process says so once, before its frames."""
        estimate = gpsd.estimate_device(frame_period_s)
        self._devices = (estimate,) if receiver is None else (receiver, estimate)
        self._receiver = None if receiver is None else receiver.path

    # --- what the frame loop calls ----------------------------------------------------------------

    def publish(self, frame: Mapping[str, Any]) -> None:
        """The frame loop's state after one frame: stored for ``?POLL`` and sent to every
        watching client. Encodes once; never waits; a watching client with a full queue is
        dropped."""
        doc = {"class": "FRAME", **frame}
        doc["class"] = "FRAME"
        try:
            line = encode(doc)
        except (TypeError, ValueError) as exc:
            # a bug in what the process hands over must not stop the vehicle: count, log, skip
            self._counts["frames_unencodable"] += 1
            log.error("status_frame_unencodable", error=str(exc))
            return
        self._counts["frames_published"] += 1
        self._frame = line[: -len(EOL)]
        reports: list[tuple[str, bytes]] | None = None  # gpsd's, built once if anyone watches
        slow = []
        for client in self._clients.values():
            if not client.watching:
                continue
            if not client.policy.gpsd:
                lines = [line]
            else:
                if reports is None:
                    reports = self._gpsd_reports(doc)
                lines = [b for device, b in reports if client.policy.wants(device)]
            try:
                for b in lines:
                    client.queue.put_nowait(b)
            except asyncio.QueueFull:
                slow.append(client)
        for client in slow:
            self._drop(client, "queue_full")

    def _gpsd_reports(self, frame: Mapping[str, Any]) -> list[tuple[str, bytes]]:
        """The TPV (and the SKY, where the receiver gave what it holds) of a frame, encoded,
        each with its device; none for a frame they cannot be made of (counted and logged,
        never raised into the frame loop, as for a FRAME)."""
        try:
            out = [(gpsd.ESTIMATE_PATH, encode(gpsd.tpv(frame)))]
            if self._receiver is not None:
                sky = gpsd.sky(frame, self._receiver)
                if sky is not None:
                    out.append((self._receiver, encode(sky)))
        except (TypeError, ValueError, AttributeError) as exc:
            self._counts["reports_unencodable"] += 1
            log.error("status_gpsd_report_unencodable", error=repr(exc))
            return []
        return out

    def set_map(self, map_obj: Mapping[str, Any]) -> None:
        """The latest ``MAP`` (see :func:`make_map`), encoded once, sent on ``?MAP``."""
        doc = {"class": "MAP", **map_obj}
        doc["class"] = "MAP"
        try:
            self._map = encode(doc)
        except (TypeError, ValueError) as exc:
            log.error("status_map_unencodable", error=str(exc))

    def stats(self) -> dict[str, int]:
        """Counters of the server's own health."""
        return {
            "clients": len(self._clients),
            "watching": sum(c.watching for c in self._clients.values()),
            **self._counts,
        }

    # --- clients ----------------------------------------------------------------------------------

    def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if len(self._clients) >= self.max_clients:
            self._counts["refused_over_limit"] += 1
            self._counts["errors_sent"] += 1
            log.warning("status_client_refused", reason="over_limit", limit=self.max_clients,
                        **_peer_credentials(writer))
            writer.write(_error_line(f"too many clients: the limit is {self.max_clients}"))
            writer.close()  # flushes the one line, then closes
            return
        sock = writer.get_extra_info("socket")
        with contextlib.suppress(OSError, AttributeError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _CLIENT_SNDBUF)
        writer.transport.set_write_buffer_limits(high=_CLIENT_WRITE_HIGH)
        client = _Client(self._next_id, reader, writer, self.queue_lines)
        self._next_id += 1
        self._clients[client.id] = client
        self._counts["accepted"] += 1
        client.queue.put_nowait(self._version_line)
        client.tasks = [
            asyncio.create_task(self._read_loop(client), name=f"status-read-{client.id}"),
            asyncio.create_task(self._write_loop(client), name=f"status-write-{client.id}"),
        ]
        log.info("status_client_connected", client=client.id, clients=len(self._clients),
                 **client.peer)

    def _close_client(self, client: _Client, *, abort: bool) -> None:
        if client.closed:
            return
        client.closed = True
        client.watching = False
        self._clients.pop(client.id, None)
        if abort:
            client.writer.transport.abort()
        else:
            client.writer.close()
        current = asyncio.current_task()
        for task in client.tasks:
            if task is not current:
                task.cancel()

    def _drop(self, client: _Client, reason: str) -> None:
        self._counts["dropped_slow"] += 1
        log.warning("status_client_dropped", client=client.id, reason=reason,
                    queue_lines=self.queue_lines, **client.peer)
        self._close_client(client, abort=True)

    async def _write_loop(self, client: _Client) -> None:
        writer = client.writer
        try:
            while True:
                line = await client.queue.get()
                # everything queued goes out in one write: fewer wake-ups per frame
                batch = [line]
                while line is not None and not client.queue.empty():
                    line = client.queue.get_nowait()
                    batch.append(line)
                writer.writelines(b for b in batch if b is not None)
                await writer.drain()
                if line is None:  # the client closed its side and has its answers
                    self._close_client(client, abort=False)
                    return
        except (ConnectionError, OSError) as exc:
            log.info("status_client_closed", client=client.id, reason="write_error",
                     error=str(exc))
            self._close_client(client, abort=True)

    async def _read_loop(self, client: _Client) -> None:
        limit = self.max_request_bytes
        buf = bytearray()
        skipping = False  # inside the tail of an over-long request
        try:
            while True:
                chunk = await client.reader.read(65536)
                if not chunk:
                    break
                buf += chunk
                while True:
                    m = _TERMINATOR.search(buf)
                    if m is None:
                        if len(buf) > limit:
                            if not skipping:
                                await self._reply_error(
                                    client, f"request longer than {limit} bytes: ignored"
                                )
                            skipping = True
                            buf.clear()
                        break
                    request = bytes(buf[: m.start()])
                    del buf[: m.end()]
                    if skipping:
                        skipping = False
                        continue
                    if len(request) > limit:
                        await self._reply_error(client, f"request longer than {limit} bytes: "
                                                        "ignored")
                        continue
                    await self._handle(client, request)
            # the client is done sending: stop its frames, let it have the answers it asked for
            client.watching = False
            if not client.closed:
                await self._reply(client, None)
        except (ConnectionError, OSError):
            self._close_client(client, abort=True)
        except _Dropped:
            pass

    async def _reply(self, client: _Client, line: bytes | None) -> None:
        # Answers wait for room (this client's reader stops reading it): a client pipelining
        # many requests slows itself, never the frame loop; one that stops reading its answers
        # altogether is dropped, or it would hold a place for ever.
        try:
            async with asyncio.timeout(REPLY_WAIT_S):
                await client.queue.put(line)
        except TimeoutError:
            self._drop(client, "not_reading")
            raise _Dropped from None

    async def _reply_error(self, client: _Client, message: str) -> None:
        self._counts["errors_sent"] += 1
        await self._reply(client, _error_line(message))

    async def _handle(self, client: _Client, raw: bytes) -> None:
        try:
            text = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            await self._reply_error(client, f"request is not UTF-8 text: {quote(raw)}")
            return
        if not text:
            return  # blank lines and ';;' are nothing, not errors
        if not text.startswith("?"):
            await self._reply_error(
                client, f"a request starts with '?', got {quote(text)}: known are "
                + ", ".join(f"?{r};" for r in REQUESTS)
            )
            return
        name, eq, arg = text[1:].partition("=")
        name = name.strip()
        if name not in REQUESTS:
            await self._reply_error(
                client, f"unknown request {quote(name)}: known are "
                + ", ".join(f"?{r};" for r in REQUESTS)
            )
            return
        if name != "WATCH" and eq:
            await self._reply_error(client, f"?{name} takes no argument, got {quote(arg)}")
            return
        if name == "VERSION":
            await self._reply(client, self._version_line)
        elif name == "POLL":
            frame = self._frame if self._frame is not None else b"null"
            await self._reply(client, b'{"class":"POLL","frame":' + frame + b"}" + EOL)
        elif name == "MAP":
            if self._map is None:
                await self._reply_error(client, "no map yet: the process has planned no frame")
            else:
                await self._reply(client, self._map)
        elif name == "DEVICES":
            await self._reply(client, encode(gpsd.devices_object(self._devices)))
        else:
            await self._watch(client, arg.strip() if eq else "")

    async def _watch(self, client: _Client, arg: str) -> None:
        if arg:
            try:
                settings = json.loads(arg)
            except ValueError as exc:
                await self._reply_error(client, f"?WATCH: argument is not JSON ({exc}): "
                                                f"{quote(arg)}")
                return
            if not isinstance(settings, dict):
                await self._reply_error(client, f"?WATCH: argument must be a JSON object, got "
                                                f"{quote(arg)}")
                return
            try:
                policy = gpsd.apply_watch(client.policy, settings,
                                          [d.path for d in self._devices])
            except gpsd.WatchError as exc:
                await self._reply_error(client, f"?WATCH: {exc}")
                return
        else:
            policy = client.policy
        client.policy = policy
        echo = encode(gpsd.watch_echo(policy))
        if policy.gpsd:  # gpsd answers a WATCH with its device list, then the policy
            echo = encode(gpsd.devices_object(self._devices)) + echo
        # No report follows the echo of a watch that ends, and the first report of one that
        # starts comes after its echo: the flag is cleared before it and set after it.
        if not policy.enable:
            client.watching = False
        await self._reply(client, echo)
        if not client.closed:
            client.watching = policy.enable


def _clear_stale(path: Path) -> None:
    """Remove a socket nobody serves; refuse anything else at ``path``."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "a file that is not a socket"
        raise AugvError(
            f"status socket {path}: the path holds {kind}; it is left alone: remove it or "
            "configure another [status] socket_path"
        )
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.setblocking(False)
    try:
        rc = probe.connect_ex(str(path))
    finally:
        probe.close()
    if rc == errno.ECONNREFUSED:
        log.info("status_stale_socket_replaced", path=str(path))
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        return
    if rc == errno.ENOENT:
        return
    if rc in (0, errno.EAGAIN, errno.EINPROGRESS):
        raise AugvError(f"status socket {path}: another process is serving it")
    raise AugvError(f"status socket {path}: cannot tell whether it is in use: {os.strerror(rc)}")
