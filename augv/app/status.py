"""The live status socket: a read-only view of the running process, newline-delimited JSON.

The process shows its state on a local Unix stream socket in the manner of gpsd's protocol
(``docs/status.md`` describes every request and object). The frame loop calls
:meth:`StatusServer.publish` with each frame's ``FRAME`` dict and :meth:`StatusServer.set_map`
with its ``MAP`` dict, synchronously: both encode the object once, store it, and at most put the
encoded line on each watching client's bounded queue. Nothing here ever waits for a client: a
client whose queue is full is too slow and is dropped, so a stuck viewer can neither stall the
vehicle nor grow its memory. One writer task per client does the socket writes.

The module also holds the protocol's pure helpers (:func:`make_map`, :func:`decode_map`,
:func:`classes_from_costmap`) and the blocking client the ``augv status`` and ``augv watch``
commands use (:class:`StatusClient`).

Requests cannot change what the process does: the only state a client can set is its own
subscription. There is no request that moves the vehicle.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import contextlib
import datetime as _dt
import errno
import json
import math
import os
import re
import socket
import stat
import struct
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any

import numpy as np

from augv import __version__
from augv.core.config import spec
from augv.core.costmap import CostMap
from augv.core.errors import AugvError, InputError
from augv.core.frame import Command, FrameRecord
from augv.core.grid import Grid
from augv.core.log import get_logger
from augv.core.protocols.nmea import GpsFix

log = get_logger(__name__)

PROTO_MAJOR = 1
PROTO_MINOR = 0
SOCKET_NAME = "status.sock"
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
REQUESTS = ("VERSION", "WATCH", "POLL", "MAP")
WATCH_KEYS = ("enable",)
# A client reads lines up to this long: a MAP of the largest grid the configuration allows
# (4096 x 4096 cells, base64) fits.
CLIENT_MAX_LINE = 32 * 1024 * 1024
_TERMINATOR = re.compile(rb"[;\n]")


class MapClass(IntEnum):
    """Cell classes of a ``MAP`` object (``legend``)."""

    CROSS_COUNTRY = 0
    ROAD = 1
    TRENCH = 2
    OBSTACLE = 3
    CSPACE = 4
    UNKNOWN = 5


MAP_LEGEND: dict[int, str] = {
    MapClass.CROSS_COUNTRY: "cross-country",
    MapClass.ROAD: "road",
    MapClass.TRENCH: "trench",
    MapClass.OBSTACLE: "obstacle",
    MapClass.CSPACE: "c-space",
    MapClass.UNKNOWN: "unknown",
}


@dataclass(frozen=True)
class StatusConfig:
    """``[status]``: the status socket of the running process."""

    socket_path: str = field(
        default="",
        metadata=spec(doc="the socket's path; empty: default_socket_path() (see docs/status.md)"),
    )
    max_clients: int = field(
        default=16, metadata=spec(min=1, max=1024, doc="clients at once; more are refused")
    )
    queue_lines: int = field(
        default=32,
        metadata=spec(min=2, max=4096, doc="lines waiting for one client before it is dropped"),
    )
    max_request_bytes: int = field(
        default=4096, metadata=spec(min=64, max=65536, doc="longest request a client may send")
    )


class StatusUnavailable(AugvError):
    """No status server answers at the path, or the connection to it was lost."""


# --- paths ----------------------------------------------------------------------------------------


def default_socket_path(
    environ: Mapping[str, str] | None = None, uid: int | None = None
) -> Path:
    """Where the process serves its status when the configuration names no path.

    In order: ``$RUNTIME_DIRECTORY/status.sock`` (systemd's ``RuntimeDirectory=``; the first
    directory if it lists several), ``$XDG_RUNTIME_DIR/augv/status.sock``,
    ``/run/user/<uid>/augv/status.sock`` if that directory exists, else
    ``<temp dir>/augv-<uid>/status.sock``.
    """
    env = os.environ if environ is None else environ
    uid = os.getuid() if uid is None else uid
    runtime = env.get("RUNTIME_DIRECTORY", "").split(":")[0]
    if runtime:
        return Path(runtime) / SOCKET_NAME
    xdg = env.get("XDG_RUNTIME_DIR", "")
    if xdg:
        return Path(xdg) / "augv" / SOCKET_NAME
    run_user = Path(f"/run/user/{uid}")
    if run_user.is_dir():
        return run_user / "augv" / SOCKET_NAME
    return Path(tempfile.gettempdir()) / f"augv-{uid}" / SOCKET_NAME


def socket_candidates(
    environ: Mapping[str, str] | None = None, uid: int | None = None
) -> list[Path]:
    """The paths a client looks at, in order: the default of a process started by this user in
    this environment, then the system service's ``/run/augv/status.sock`` (an operator's shell
    has no ``$RUNTIME_DIRECTORY``), then the temp-dir fallback."""
    uid = os.getuid() if uid is None else uid
    out = [default_socket_path(environ, uid), Path("/run/augv") / SOCKET_NAME]
    out.append(Path(tempfile.gettempdir()) / f"augv-{uid}" / SOCKET_NAME)
    return list(dict.fromkeys(out))


def find_socket_path(
    environ: Mapping[str, str] | None = None, uid: int | None = None
) -> Path:
    """The first candidate (:func:`socket_candidates`) that is a socket, else the first one."""
    candidates = socket_candidates(environ, uid)
    for path in candidates:
        with contextlib.suppress(OSError):
            if stat.S_ISSOCK(path.lstat().st_mode):
                return path
    return candidates[0]


# --- encoding -------------------------------------------------------------------------------------


def _jsonable(obj: Any) -> Any:
    # numpy scalars and arrays: the frame code may hand them over as they come out of the core
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _finite(obj: Any) -> Any:
    """``obj`` with every NaN or infinity replaced by None ("unknown"), numpy values as lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _finite(obj.tolist())
    return obj


def encode(obj: Mapping[str, Any]) -> bytes:
    """One protocol line: compact JSON, ASCII, newline-terminated. A NaN or infinity is not
    JSON: it is sent as null, as every unknown value is."""
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_jsonable)
    except ValueError:
        text = json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False)
    return text.encode("ascii") + b"\n"


def _error_line(message: str) -> bytes:
    return encode({"class": "ERROR", "message": message})


def _quote(data: bytes | str, limit: int = 60) -> str:
    text = data if isinstance(data, str) else data.decode("utf-8", "replace")
    return repr(text if len(text) <= limit else text[:limit] + "...")


# --- MAP helpers (pure) ---------------------------------------------------------------------------


def _cell(value: object, grid_shape: tuple[int, int], what: str) -> list[int]:
    try:
        r, c = (int(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise InputError(f"MAP: {what} {value!r} is not a (row, col) cell") from None
    if not (0 <= r < grid_shape[0] and 0 <= c < grid_shape[1]):
        raise InputError(f"MAP: {what} ({r}, {c}) is off the {grid_shape[0]}x{grid_shape[1]} grid")
    return [r, c]


def make_map(
    seq: int,
    classes: np.ndarray,
    grid: Grid,
    path: Iterable[Sequence[int]] | np.ndarray = (),
    goal: Sequence[int] | None = None,
    lookahead: Sequence[int] | None = None,
) -> dict[str, Any]:
    """The ``MAP`` object of one frame: ``classes`` (rows x cols, values of :class:`MapClass`,
    row 0 nearest the vehicle, column 0 leftmost), the path cells from start to goal, the goal
    and the look-ahead cell (``None`` when there is none)."""
    arr = np.asarray(classes)
    if arr.shape != grid.shape:
        raise InputError(f"MAP: classes have shape {arr.shape}, the grid is {grid.shape}")
    if arr.dtype.kind not in "iub":
        raise InputError(f"MAP: classes must be integers, got {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() > max(MapClass)):
        raise InputError(
            f"MAP: class values must be 0..{max(MapClass)} (the legend), "
            f"got {int(arr.min())}..{int(arr.max())}"
        )
    data = np.ascontiguousarray(arr, dtype=np.uint8).tobytes()
    pts = np.asarray(path if isinstance(path, np.ndarray) else list(path))
    if pts.size and (pts.ndim != 2 or pts.shape[1] != 2):
        raise InputError(f"MAP: path must be (row, col) cells, got an array of shape {pts.shape}")
    return {
        "class": "MAP",
        "seq": int(seq),
        "rows": grid.rows,
        "cols": grid.cols,
        "resolution_m": grid.resolution_m,
        "x_min_m": grid.x_min_m,
        "y_max_m": grid.y_max_m,
        "legend": {str(k): v for k, v in MAP_LEGEND.items()},
        "classes": base64.b64encode(data).decode("ascii"),
        "path": [_cell(p, grid.shape, "path cell") for p in pts] if pts.size else [],
        "goal": None if goal is None else _cell(goal, grid.shape, "goal"),
        "lookahead": None if lookahead is None else _cell(lookahead, grid.shape, "lookahead"),
    }


@dataclass(frozen=True)
class MapView:
    """A decoded ``MAP``: what the clients draw."""

    seq: int | None
    grid: Grid
    classes: np.ndarray  # (rows, cols) uint8, values of MapClass
    path: np.ndarray  # (N, 2) int: (row, col) from start to goal
    goal: tuple[int, int] | None
    lookahead: tuple[int, int] | None
    legend: dict[int, str]


def decode_map(obj: Mapping[str, Any]) -> MapView:
    """Check and unpack a ``MAP`` object; :class:`InputError` names what is wrong."""
    try:
        rows, cols = int(obj["rows"]), int(obj["cols"])
        grid = Grid(rows, cols, float(obj["resolution_m"]), float(obj["x_min_m"]),
                    float(obj["y_max_m"]))
        data = base64.b64decode(obj["classes"], validate=True)
        legend = {int(k): str(v) for k, v in obj.get("legend", MAP_LEGEND).items()}
        path_raw = obj.get("path") or []
        goal_raw, look_raw = obj.get("goal"), obj.get("lookahead")
        seq = obj.get("seq")
    except KeyError as exc:
        raise InputError(f"MAP: missing key {exc}") from None
    except (TypeError, ValueError, AttributeError, binascii.Error) as exc:
        raise InputError(f"MAP: malformed: {exc}") from None
    if rows < 1 or cols < 1:
        raise InputError(f"MAP: rows and cols must be >= 1, got {rows}x{cols}")
    if len(data) != rows * cols:
        raise InputError(f"MAP: classes hold {len(data)} bytes, rows * cols is {rows * cols}")
    classes = np.frombuffer(data, dtype=np.uint8).reshape(rows, cols)
    path = np.array([_cell(p, grid.shape, "path cell") for p in path_raw], dtype=np.int64)
    goal = None if goal_raw is None else tuple(_cell(goal_raw, grid.shape, "goal"))
    look = None if look_raw is None else tuple(_cell(look_raw, grid.shape, "lookahead"))
    return MapView(
        seq=None if seq is None else int(seq),
        grid=grid,
        classes=classes,
        path=path.reshape(-1, 2),
        goal=goal,  # type: ignore[arg-type]
        lookahead=look,  # type: ignore[arg-type]
        legend=legend,
    )


def classes_from_costmap(cm: CostMap, unknown: np.ndarray | None = None) -> np.ndarray:
    """:class:`MapClass` per cell of a cost map. What matters most to a driver wins: obstacle,
    then c-space, trench, road; ``unknown`` (cells no laser saw) shows where nothing else is
    known but stays under every obstacle class."""
    out = np.full(cm.cost.shape, MapClass.CROSS_COUNTRY, dtype=np.uint8)
    out[cm.road] = MapClass.ROAD
    if unknown is not None:
        out[np.asarray(unknown, dtype=bool)] = MapClass.UNKNOWN
    out[cm.trench] = MapClass.TRENCH
    out[cm.cspace] = MapClass.CSPACE
    out[cm.obstacle] = MapClass.OBSTACLE
    return out


# --- the server -----------------------------------------------------------------------------------


class _Dropped(Exception):
    """The client was dropped while its reader waited to answer it."""


class _Client:
    __slots__ = ("closed", "id", "peer", "queue", "reader", "tasks", "watching", "writer")

    def __init__(
        self, cid: int, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, queue_lines: int
    ) -> None:
        self.id = cid
        self.reader = reader
        self.writer = writer
        self.queue: asyncio.Queue[bytes | None] = asyncio.Queue(maxsize=queue_lines)
        self.watching = False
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
    ) -> None:
        self.path = Path(path)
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
        self._frame: bytes | None = None  # the latest FRAME, encoded, without its newline
        self._map: bytes | None = None
        self._counts = {
            "accepted": 0,
            "dropped_slow": 0,
            "refused_over_limit": 0,
            "errors_sent": 0,
            "frames_published": 0,
            "frames_unencodable": 0,
        }

    @classmethod
    def from_config(cls, cfg: StatusConfig, release: str = __version__) -> StatusServer:
        return cls(
            cfg.socket_path or default_socket_path(),
            max_clients=cfg.max_clients,
            queue_lines=cfg.queue_lines,
            max_request_bytes=cfg.max_request_bytes,
            release=release,
        )

    # --- lifecycle --------------------------------------------------------------------------------

    async def start(self) -> None:
        """Bind and listen. :class:`AugvError` if the path holds something that is not a stale
        socket (a file, a directory, or a socket another process serves)."""
        path = self.path
        path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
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
        self._frame = line[:-1]
        slow = []
        for client in self._clients.values():
            if client.watching:
                try:
                    client.queue.put_nowait(line)
                except asyncio.QueueFull:
                    slow.append(client)
        for client in slow:
            self._drop(client, "queue_full")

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
            await self._reply_error(client, f"request is not UTF-8 text: {_quote(raw)}")
            return
        if not text:
            return  # blank lines and ';;' are nothing, not errors
        if not text.startswith("?"):
            await self._reply_error(
                client, f"a request starts with '?', got {_quote(text)}: known are "
                + ", ".join(f"?{r};" for r in REQUESTS)
            )
            return
        name, eq, arg = text[1:].partition("=")
        name = name.strip()
        if name not in REQUESTS:
            await self._reply_error(
                client, f"unknown request {_quote(name)}: known are "
                + ", ".join(f"?{r};" for r in REQUESTS)
            )
            return
        if name != "WATCH" and eq:
            await self._reply_error(client, f"?{name} takes no argument, got {_quote(arg)}")
            return
        if name == "VERSION":
            await self._reply(client, self._version_line)
        elif name == "POLL":
            frame = self._frame if self._frame is not None else b"null"
            await self._reply(client, b'{"class":"POLL","frame":' + frame + b"}\n")
        elif name == "MAP":
            if self._map is None:
                await self._reply_error(client, "no map yet: the process has planned no frame")
            else:
                await self._reply(client, self._map)
        else:
            await self._watch(client, arg.strip() if eq else "")

    async def _watch(self, client: _Client, arg: str) -> None:
        if arg:
            try:
                settings = json.loads(arg)
            except ValueError as exc:
                await self._reply_error(client, f"?WATCH: argument is not JSON ({exc}): "
                                                f"{_quote(arg)}")
                return
            if not isinstance(settings, dict):
                await self._reply_error(client, f"?WATCH: argument must be a JSON object, got "
                                                f"{_quote(arg)}")
                return
            unknown = sorted(set(settings) - set(WATCH_KEYS))
            if unknown:
                await self._reply_error(
                    client, f"?WATCH: unknown key {unknown[0]!r}: allowed keys are "
                    + ", ".join(WATCH_KEYS)
                )
                return
            enable = settings.get("enable", client.watching)
            if not isinstance(enable, bool):
                await self._reply_error(client, f"?WATCH: 'enable' must be true or false, got "
                                                f"{json.dumps(enable)}")
                return
        else:
            enable = client.watching
        # the echo goes on the queue before the first FRAME can: the flag is set after it
        await self._reply(client, encode({"class": "WATCH", "enable": enable}))
        if not client.closed:
            client.watching = enable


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


# --- the client -----------------------------------------------------------------------------------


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
                    "(give --socket PATH)")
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
                        f"{self.path}: the server sent a line that is not JSON: {_quote(line)}"
                    ) from None
                if not isinstance(obj, dict) or "class" not in obj:
                    raise StatusUnavailable(f"{self.path}: the server sent {_quote(line)}, not "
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


# --- the FRAME object of a frame record ----------------------------------------------------------


def _r(v: float | None, nd: int = 3) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, nd)


def frame_message(
    record: FrameRecord | None,
    command: Command,
    *,
    seq: int,
    time_s: float,
    fix: GpsFix | None,
    timings: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``FRAME`` object (docs/status.md) of one frame: its command, pose, fix, waypoint and
    inputs from its record (None: a frame that produced no record, such as one that failed)."""
    out: dict[str, Any] = {
        "class": "FRAME",
        "seq": seq,
        "time": _r(time_s, 4),
        "utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace(
            "+00:00", "Z"),
        "mode": command.mode,
        "stop_reason": command.stop_reason,
        "command": {
            "heading_deg": _r(command.heading_deg, 2), "speed_mps": _r(command.speed_mps, 2),
            "mode": command.mode, "stop_reason": command.stop_reason,
        },
        "pose": None, "fix": None, "waypoint": None, "inputs": {},
        "timings": dict(timings) if timings is not None else None,
    }
    if fix is not None:
        out["fix"] = {
            "valid": fix.valid, "lat": fix.lat, "lon": fix.lon, "hdop": fix.hdop,
            "age_s": _r(time_s - fix.host_time),
        }
    if record is None:
        return out
    p = record.pose
    if p is not None and p.initialised:
        out["pose"] = {
            "east_m": _r(p.east_m, 2), "north_m": _r(p.north_m, 2),
            "heading_deg": _r(math.degrees(p.heading_rad), 1) if p.heading_known else None,
            "speed_mps": _r(p.speed_mps, 2), "std_m": _r(p.position_sigma_m, 2),
        }
    w = record.waypoint
    if w is not None:
        out["waypoint"] = {"index": w.index, "count": w.count, "name": w.name,
                           "distance_m": _r(w.waypoint_distance_m, 1)}
    out["inputs"] = {
        k: {"health": h.health, "age_s": _r(h.age_s)} for k, h in record.inputs.items()
    }
    return out


def map_message(record: FrameRecord, grid: Grid) -> dict[str, Any]:
    """The ``MAP`` object of one frame record."""
    return make_map(record.seq, classes_from_costmap(record.costmap), grid, path=record.path,
                    goal=record.goal, lookahead=record.lookahead)
