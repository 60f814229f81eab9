"""The status server on a real Unix socket in tmp_path, driven by a fake frame loop.

Clients here are plain asyncio streams reading JSON lines: nothing of the module's own client is
used to check the server.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import json
import os
import socket
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import structlog
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import augv
from augv.app.config import StatusConfig
from augv.app.vehicle.status import server as status_server
from augv.app.vehicle.status.server import StatusServer
from augv.core.config import load_section
from augv.core.errors import AugvError, ConfigError
from tests.status_fakes import frame, small_map

LINE_TIMEOUT_S = 10.0  # a bound on a hang, not a measurement


class Peer:
    """One client connection, reading objects line by line."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def connect(cls, path: Path) -> Peer:
        reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 20)
        return cls(reader, writer)

    async def obj(self) -> dict[str, Any]:
        line = await asyncio.wait_for(self.reader.readline(), LINE_TIMEOUT_S)
        assert line.endswith(b"\n"), f"connection ended: {line!r}"
        return json.loads(line)

    async def send(self, data: bytes) -> None:
        self.writer.write(data)
        await self.writer.drain()

    async def until(self, cls: str) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Objects before the first of class ``cls``, and that one."""
        seen = []
        while True:
            o = await self.obj()
            if o["class"] == cls:
                return seen, o
            seen.append(o)

    async def eof(self) -> bool:
        try:
            rest = await asyncio.wait_for(self.reader.read(), LINE_TIMEOUT_S)
        except ConnectionResetError:
            return True
        return rest == b"" or rest.endswith(b"\n")

    async def close(self) -> None:
        self.writer.close()
        with contextlib.suppress(ConnectionError, BrokenPipeError):
            await self.writer.wait_closed()


async def frame_loop(server: StatusServer, n: int, period_s: float = 0.01,
                     stop_when: Any = None) -> int:
    """The fake frame loop: one ``publish`` per iteration, as the process calls it."""
    published = 0
    for seq in range(1, n + 1):
        assert server.publish(frame(seq)) is None
        published += 1
        if stop_when is not None and stop_when():
            break
        await asyncio.sleep(period_s)
    return published


def drain_to_end(sock: socket.socket) -> bool:
    """Read a plain socket until its end (EOF or reset); False if it stays open."""
    sock.settimeout(LINE_TIMEOUT_S)
    try:
        while sock.recv(1 << 16):
            pass
    except ConnectionResetError:
        pass
    except TimeoutError:
        return False
    return True


def sock_path(tmp_path: Path) -> Path:
    (tmp_path / "run").mkdir(exist_ok=True)  # no folder is made for a socket path given
    return tmp_path / "run" / "status.sock"


# --- connect, requests ----------------------------------------------------------------------------


def test_version_on_connect_and_on_request(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            first = await peer.obj()
            assert first == {"class": "VERSION", "release": augv.__version__, "proto_major": 1,
                             "proto_minor": 1}
            await peer.send(b"?VERSION;")
            assert await peer.obj() == first
            await peer.close()

    run(body())


def test_watch_sends_every_frame_in_order_until_disabled(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            server.publish(frame(1))  # before the subscription: not sent
            await peer.send(b'?WATCH={"enable":true}\n')
            assert await peer.obj() == {"class": "WATCH", "enable": True}
            assert await frame_loop(server, 20) == 20
            got = [await peer.obj() for _ in range(20)]
            assert [o["class"] for o in got] == ["FRAME"] * 20
            assert [o["seq"] for o in got] == list(range(1, 21))
            # the server adds the class and nothing else
            assert got[4] == {"class": "FRAME", **frame(5)}
            await peer.send(b'?WATCH={"enable":false};')
            before, echo = await peer.until("WATCH")
            assert echo == {"class": "WATCH", "enable": False}
            assert all(o["class"] == "FRAME" for o in before)
            await frame_loop(server, 5, period_s=0.0)
            await peer.send(b"?POLL;")
            assert (await peer.obj())["class"] == "POLL"  # no FRAME came before it
            await peer.close()

    run(body())


def test_poll_holds_null_before_the_first_frame_then_the_latest(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            await peer.send(b"?POLL;")
            assert await peer.obj() == {"class": "POLL", "frame": None}
            server.publish(frame(7))
            server.publish(frame(8))
            await peer.send(b"?POLL;")
            assert await peer.obj() == {"class": "POLL", "frame": {"class": "FRAME", **frame(8)}}
            await peer.close()

    run(body())


def test_map_answers_the_latest_map_and_an_error_before_any(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            await peer.send(b"?MAP;")
            err = await peer.obj()
            assert err["class"] == "ERROR" and "no map yet" in err["message"]
            server.set_map(small_map(3))
            server.set_map(small_map(4))
            await peer.send(b"?MAP;")
            got = await peer.obj()
            assert got == json.loads(json.dumps(small_map(4)))
            assert got["seq"] == 4 and got["rows"] == 30 and got["cols"] == 40
            await peer.close()

    run(body())


@pytest.mark.parametrize(
    ("data", "classes"),
    [
        (b"?POLL;", ["POLL"]),
        (b"?POLL\n", ["POLL"]),
        (b"?POLL\r\n", ["POLL"]),
        (b"  ?POLL ;", ["POLL"]),
        (b"\t? POLL\t\n", ["POLL"]),
        (b"?VERSION;?POLL;?MAP;\n", ["VERSION", "POLL", "ERROR"]),
        (b"\n\n;;  ;?POLL;", ["POLL"]),
        (b"?WATCH;", ["WATCH"]),
        (b'?WATCH = { "enable" : false } \n', ["WATCH"]),
        (b"?WATCH={};", ["WATCH"]),
    ],
)
def test_request_forms(tmp_path: Path, run: Any, data: bytes, classes: list[str]) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            await peer.send(data)
            got = [await peer.obj() for _ in classes]
            assert [o["class"] for o in got] == classes
            await peer.send(b"?VERSION;")
            assert (await peer.obj())["class"] == "VERSION"  # and nothing more came before it
            for o in got:
                if o["class"] == "WATCH":
                    assert o == {"class": "WATCH", "enable": False}
            assert server.stats()["errors_sent"] == classes.count("ERROR")
            await peer.close()

    run(body())


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b'?WATCH={"enable":tru};', "not JSON"),
        (b"?FOO;", "'FOO'"),
        (b"?poll;", "'poll'"),
        (b'?WATCH={"enable":true,"frames":1};', "unknown key 'frames'"),
        (b'?WATCH={"enable":true,"json":1};', "'json' must be true or false"),
        (b'?WATCH={"enable":true,"raw":5};', "'raw' must be 0, 1 or 2"),
        (b'?WATCH={"enable":true,"device":"/dev/nope"};', "no such device as '/dev/nope'"),
        (b"?DEVICES=1;", "takes no argument"),
        (b'?WATCH={"enable":"yes"};', "'enable' must be true or false"),
        (b"?WATCH=[1];", "JSON object"),
        (b"POLL;", "starts with '?'"),
        (b"?POLL=1;", "takes no argument"),
        (b"\xff\xfe?POLL;", "not UTF-8"),
        (b"?" + b"x" * 5000 + b";", "longer than 4096 bytes"),
        (b"?" + b"x" * 70000 + b"\n", "longer than 4096 bytes"),
    ],
)
def test_a_bad_request_gets_one_error_naming_it_and_the_connection_stays(
    tmp_path: Path, run: Any, data: bytes, needle: str
) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            server.publish(frame(1))
            await peer.send(data)
            err = await peer.obj()
            assert err["class"] == "ERROR" and set(err) == {"class", "message"}
            assert needle in err["message"]
            await peer.send(b"?POLL;")
            poll = await peer.obj()
            assert poll["class"] == "POLL" and poll["frame"]["seq"] == 1
            assert server.stats()["errors_sent"] == 1
            assert server.stats()["clients"] == 1
            await peer.close()

    run(body())


def test_an_over_long_request_in_pieces_is_one_error(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path), max_request_bytes=100) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            for _ in range(5):
                await peer.send(b"?WATCH=" + b" " * 60)
                await asyncio.sleep(0.01)
            await peer.send(b'{"enable":true};?POLL;')
            err = await peer.obj()
            assert err["class"] == "ERROR" and "longer than 100 bytes" in err["message"]
            # the tail of the long request was skipped, not taken as a WATCH
            assert (await peer.obj())["class"] == "POLL"
            assert server.stats()["watching"] == 0
            await peer.close()

    run(body())


def test_a_client_that_half_closes_gets_its_answers_then_eof(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            server.publish(frame(2))
            peer = await Peer.connect(server.path)
            await peer.send(b'?WATCH={"enable":true};?POLL;')
            peer.writer.write_eof()  # as `echo '?POLL;' | socat - UNIX-CONNECT:...` does
            assert [(await peer.obj())["class"] for _ in range(3)] == ["VERSION", "WATCH", "POLL"]
            server.publish(frame(3))
            assert await asyncio.wait_for(peer.reader.read(), LINE_TIMEOUT_S) == b""
            await peer.close()

    run(body())


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    parts=st.lists(
        st.one_of(
            st.binary(max_size=300),
            st.sampled_from([b'?WATCH={"enable":true};', b'?WATCH={"enable":false};',
                             b"?POLL;", b"?MAP;", b"?VERSION;", b";", b"\n", b"?WATCH=",
                             b'{"enable":', b"?", b"\x00", b"x" * 5000]),
        ),
        max_size=12,
    )
)
def test_nothing_a_client_sends_changes_what_the_process_shows(
    tmp_path: Path, run: Any, parts: list[bytes]
) -> None:
    """Any bytes from one client: its connection still answers, the latest frame is the one the
    process published, and another client's subscription goes on unchanged."""

    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            watcher = await Peer.connect(server.path)
            await watcher.obj()
            await watcher.send(b'?WATCH={"enable":true};')
            await watcher.until("WATCH")
            server.publish(frame(1))
            assert (await watcher.obj())["seq"] == 1
            other = await Peer.connect(server.path)
            lines: list[dict[str, Any]] = []

            async def collect() -> None:
                # until an answer to ?POLL holds frame 2: what this client's bytes did meanwhile
                # (errors, its own subscription) is read and kept
                while True:
                    lines.append(await other.obj())
                    last = lines[-1]
                    if last["class"] == "POLL" and (last["frame"] or {}).get("seq") == 2:
                        return

            reader = asyncio.create_task(collect())
            await other.send(b"".join(parts))
            await other.send(b'\n;?WATCH={"enable":false};')
            server.publish(frame(2))
            await other.send(b"?POLL;")
            await asyncio.wait_for(reader, LINE_TIMEOUT_S)
            assert lines[-1] == {"class": "POLL", "frame": {"class": "FRAME", **frame(2)}}
            assert await watcher.obj() == {"class": "FRAME", **frame(2)}
            assert server.stats()["clients"] == 2
            assert server.stats()["frames_published"] == 2
            await other.close()
            await watcher.close()

    run(body())


# --- the socket file ------------------------------------------------------------------------------


def test_socket_mode_is_0660_whatever_the_umask(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        old = os.umask(0)
        try:
            async with StatusServer(sock_path(tmp_path)) as server:
                assert os.umask(0) == 0  # the server put the umask back
                st = server.path.lstat()
                assert stat.S_ISSOCK(st.st_mode)
                assert stat.S_IMODE(st.st_mode) == 0o660
        finally:
            os.umask(old)

    run(body())


def test_a_stale_socket_is_replaced(tmp_path: Path, run: Any) -> None:
    path = sock_path(tmp_path)
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(str(path))  # a process that died left its socket file
    dead.close()
    assert stat.S_ISSOCK(path.lstat().st_mode)

    async def body() -> None:
        async with StatusServer(path) as server:
            peer = await Peer.connect(server.path)
            assert (await peer.obj())["class"] == "VERSION"
            await peer.close()

    run(body())
    assert not path.exists()


def test_a_socket_another_server_serves_is_refused(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as first:
            second = StatusServer(first.path)
            with pytest.raises(AugvError, match="another process is serving it"):
                await second.start()
            peer = await Peer.connect(first.path)  # the first one still serves
            assert (await peer.obj())["class"] == "VERSION"
            await peer.close()

    run(body())


@pytest.mark.parametrize("kind", ["file", "directory"])
def test_something_else_at_the_path_is_refused_and_left_intact(
    tmp_path: Path, run: Any, kind: str
) -> None:
    path = tmp_path / "status.sock"
    if kind == "file":
        path.write_text("a user's notes\n")
    else:
        path.mkdir()
        (path / "inside").write_text("kept")

    async def body() -> None:
        server = StatusServer(path)
        with pytest.raises(AugvError) as info:
            await server.start()
        assert str(path) in str(info.value) and "left alone" in str(info.value)
        await server.close()

    run(body())
    if kind == "file":
        assert path.read_text() == "a user's notes\n"
    else:
        assert (path / "inside").read_text() == "kept"


def test_close_ends_every_client_and_removes_the_file(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        server = StatusServer(sock_path(tmp_path))
        await server.start()
        peers = [await Peer.connect(server.path) for _ in range(3)]
        for p in peers:
            await p.obj()
        await peers[0].send(b'?WATCH={"enable":true};')
        await peers[0].until("WATCH")
        await server.close()
        assert not server.path.exists()
        for p in peers:
            assert await p.eof()
            await p.close()
        assert server.stats()["clients"] == 0

    run(body())


def test_close_leaves_a_file_that_replaced_the_socket(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        server = StatusServer(sock_path(tmp_path))
        await server.start()
        server.path.unlink()
        server.path.write_text("not ours")
        await server.close()
        assert server.path.read_text() == "not ours"

    run(body())


# --- back-pressure and limits ---------------------------------------------------------------------


def test_publish_and_set_map_are_plain_functions() -> None:
    assert not inspect.iscoroutinefunction(StatusServer.publish)
    assert not inspect.iscoroutinefunction(StatusServer.set_map)
    assert not inspect.iscoroutinefunction(StatusServer.stats)


def test_a_client_that_never_reads_is_dropped_and_the_others_get_every_frame(
    tmp_path: Path, run: Any
) -> None:
    n_max = 3000  # far more bytes than the slow client's queue and buffers hold

    async def body() -> None:
        async with StatusServer(sock_path(tmp_path), queue_lines=32) as server:
            # a plain socket nobody reads: no stream reader buffering on its side either
            slow = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            slow.connect(str(server.path))
            slow.sendall(b'?WATCH={"enable":true};')
            readers = [await Peer.connect(server.path) for _ in range(2)]
            received: list[list[int]] = [[], []]
            for p in readers:
                await p.obj()
                await p.send(b'?WATCH={"enable":true};')
                await p.until("WATCH")

            async def read_all(i: int) -> None:
                while True:
                    o = await readers[i].obj()
                    if o["class"] == "POLL":
                        return
                    assert o["class"] == "FRAME"
                    received[i].append(o["seq"])

            tasks = [asyncio.create_task(read_all(i)) for i in range(2)]
            await asyncio.sleep(0.05)
            assert server.stats()["watching"] == 3
            with structlog.testing.capture_logs() as logs:
                n = await frame_loop(server, n_max, period_s=0.002,
                                     stop_when=lambda: server.stats()["dropped_slow"] > 0)
            # the loop published every frame it meant to, and the drop ended the loop early
            assert n < n_max
            assert server.stats()["frames_published"] == n
            assert server.stats()["dropped_slow"] == 1
            assert server.stats()["clients"] == 2
            dropped = [e for e in logs if e["event"] == "status_client_dropped"]
            assert len(dropped) == 1 and dropped[0]["reason"] == "queue_full"
            assert dropped[0]["log_level"] == "warning" and dropped[0]["pid"] == os.getpid()
            for p in readers:
                await p.send(b"?POLL;")
            await asyncio.wait_for(asyncio.gather(*tasks), LINE_TIMEOUT_S)
            assert received[0] == list(range(1, n + 1))
            assert received[1] == list(range(1, n + 1))
            # the slow client's connection was closed: reading what was left ends
            assert await asyncio.to_thread(drain_to_end, slow)
            slow.close()
            for p in readers:
                await p.close()

    run(body())


def test_a_client_that_never_reads_its_answers_is_dropped(
    tmp_path: Path, run: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(status_server, "REPLY_WAIT_S", 0.2)

    async def body() -> None:
        async with StatusServer(sock_path(tmp_path), queue_lines=4) as server:
            server.set_map(small_map(1))
            flooder = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            flooder.connect(str(server.path))
            flooder.setblocking(False)
            requests = memoryview(b"?MAP;" * 20000)  # ~ 30 MB of answers, never read
            with contextlib.suppress(BlockingIOError):
                while requests:
                    requests = requests[flooder.send(requests):]
            with structlog.testing.capture_logs() as logs:
                for _ in range(500):
                    if server.stats()["dropped_slow"]:
                        break
                    await asyncio.sleep(0.01)
            assert server.stats()["dropped_slow"] == 1
            assert server.stats()["clients"] == 0
            assert [e["reason"] for e in logs if e["event"] == "status_client_dropped"] == [
                "not_reading"
            ]
            peer = await Peer.connect(server.path)  # the server still serves
            assert (await peer.obj())["class"] == "VERSION"
            await peer.close()
            flooder.close()

    run(body())


def test_fifty_clients_receive_every_frame_and_the_fifty_first_is_refused(
    tmp_path: Path, run: Any
) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path), max_clients=50) as server:
            peers = [await Peer.connect(server.path) for _ in range(50)]
            for p in peers:
                assert (await p.obj())["class"] == "VERSION"
                await p.send(b'?WATCH={"enable":true};')
            for p in peers:
                await p.until("WATCH")
            assert server.stats()["watching"] == 50

            async def frames(p: Peer) -> list[int]:
                return [(await p.obj())["seq"] for _ in range(30)]

            tasks = [asyncio.create_task(frames(p)) for p in peers]
            assert await frame_loop(server, 30, period_s=0.01) == 30
            got = await asyncio.wait_for(asyncio.gather(*tasks), LINE_TIMEOUT_S)
            assert got == [list(range(1, 31))] * 50

            extra = await Peer.connect(server.path)
            err = await extra.obj()
            assert err == {"class": "ERROR", "message": "too many clients: the limit is 50"}
            assert await extra.eof()
            await extra.close()
            s = server.stats()
            assert (s["clients"], s["accepted"], s["refused_over_limit"]) == (50, 50, 1)
            assert s["dropped_slow"] == 0
            for p in peers:
                await p.close()

    run(body())


def test_the_client_limit_counts_clients_now(tmp_path: Path, run: Any) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path), max_clients=2) as server:
            a, b = await Peer.connect(server.path), await Peer.connect(server.path)
            assert (await a.obj())["class"] == (await b.obj())["class"] == "VERSION"
            c = await Peer.connect(server.path)
            assert (await c.obj())["class"] == "ERROR"
            await c.close()
            await a.close()
            for _ in range(500):  # the server sees a's end
                if server.stats()["clients"] == 1:
                    break
                await asyncio.sleep(0.01)
            d = await Peer.connect(server.path)
            assert (await d.obj())["class"] == "VERSION"
            s = server.stats()
            assert (s["clients"], s["accepted"], s["refused_over_limit"], s["errors_sent"]) == (
                2, 3, 1, 1)
            await b.close()
            await d.close()

    run(body())


def test_a_frame_with_nan_or_numpy_values_is_sent_and_a_bad_one_is_skipped(
    tmp_path: Path, run: Any
) -> None:
    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            f = frame(1)
            f["pose"]["std_m"] = float("nan")
            f["pose"]["east_m"] = np.float32(1.5)
            f["seq"] = np.int64(1)
            server.publish(f)
            with structlog.testing.capture_logs() as logs:
                server.publish({"seq": 2, "pose": object()})  # a bug upstream: not raised
            await peer.send(b"?POLL;")
            got = (await peer.obj())["frame"]
            assert got["pose"]["std_m"] is None and got["pose"]["east_m"] == 1.5
            assert got["seq"] == 1
            s = server.stats()
            assert (s["frames_published"], s["frames_unencodable"]) == (1, 1)
            assert [e["event"] for e in logs] == ["status_frame_unencodable"]
            await peer.close()

    run(body())


# --- configuration --------------------------------------------------------------------------------


def test_status_config_section() -> None:
    assert load_section(StatusConfig, {}, "augv.toml [status]") == StatusConfig()
    cfg = load_section(StatusConfig, {"max_clients": 50, "socket_path": "/run/x.sock"}, "f")
    assert StatusServer.from_config(cfg).max_clients == 50
    assert StatusServer.from_config(cfg).path == Path("/run/x.sock")
    with pytest.raises(ConfigError, match=r"key 'max_clients' = 0 .* from 1 to 1024"):
        load_section(StatusConfig, {"max_clients": 0}, "augv.toml [status]")
    with pytest.raises(ConfigError, match="unknown key 'clients'"):
        load_section(StatusConfig, {"clients": 3}, "augv.toml [status]")
