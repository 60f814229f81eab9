"""Where the status socket lives when the configuration names no path."""

from __future__ import annotations

import socket
import tempfile
from pathlib import Path

from augv.app.vehicle.status.paths import (
    default_socket_path,
    find_socket_path,
    simulation_sockets,
    socket_candidates,
)


def test_systemd_runtime_directory_comes_first() -> None:
    env = {"RUNTIME_DIRECTORY": "/run/augv:/run/augv-extra", "XDG_RUNTIME_DIR": "/run/user/7"}
    assert default_socket_path(env, uid=7) == Path("/run/augv/status.sock")


def test_then_the_user_runtime_directory() -> None:
    env = {"XDG_RUNTIME_DIR": "/run/user/1000"}
    assert default_socket_path(env, uid=1000) == Path("/run/user/1000/augv/status.sock")


def test_then_run_user_if_it_exists_else_the_temp_dir() -> None:
    uid = 987654  # no /run/user/987654 on any test machine
    assert not Path(f"/run/user/{uid}").exists()
    assert default_socket_path({}, uid=uid) == (
        Path(tempfile.gettempdir()) / f"augv-{uid}" / "status.sock"
    )


def test_a_client_finds_the_socket_that_exists(tmp_path: Path) -> None:
    env = {"XDG_RUNTIME_DIR": str(tmp_path)}
    candidates = socket_candidates(env, uid=987654)
    assert candidates[0] == tmp_path / "augv" / "status.sock"
    assert Path("/run/augv/status.sock") in candidates
    # nothing there: the first candidate, for the message that names it
    assert find_socket_path(env, uid=987654) == candidates[0]
    # a regular file at the first candidate is not taken for a socket
    (tmp_path / "augv").mkdir()
    candidates[0].write_text("")
    assert find_socket_path(env, uid=987654) == candidates[0]
    candidates[0].unlink()
    # a socket at a later candidate (the temp-dir fallback) is found
    fallback = candidates[-1]
    assert fallback == Path(tempfile.gettempdir()) / "augv-987654" / "status.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        fallback.parent.mkdir(exist_ok=True)
        s.bind(str(fallback))
        assert find_socket_path(env, uid=987654) == fallback
    finally:
        s.close()
        fallback.unlink(missing_ok=True)
        fallback.parent.rmdir()


def test_a_running_simulations_socket_is_found_from_where_it_was_started(tmp_path: Path) -> None:
    """``augv sim`` serves its process's status in its run directory: without any other augv
    serving, a client started in the same directory finds it; a socket nobody serves is not."""
    env = {"XDG_RUNTIME_DIR": str(tmp_path / "runtime")}
    assert not (Path(tempfile.gettempdir()) / "augv-987654").exists()
    served = tmp_path / "out" / "sim" / "loop-1km-seed1" / "status.sock"
    stale = tmp_path / "out" / "sim" / "paper-fig8-seed8" / "status.sock"
    for path in (served, stale):
        path.parent.mkdir(parents=True)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        listener.bind(str(served))
        listener.listen()
        dead.bind(str(stale))  # bound, never listening: what a killed process leaves
        dead.close()
        assert simulation_sockets(tmp_path) == [served]
        assert find_socket_path(env, uid=987654, cwd=tmp_path) == served
        # another augv serving at a default path comes first
        first = socket_candidates(env, uid=987654)[0]
        first.parent.mkdir(parents=True)
        other = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            other.bind(str(first))
            other.listen()
            assert find_socket_path(env, uid=987654, cwd=tmp_path) == first
        finally:
            other.close()
    finally:
        listener.close()
    # nothing served any more: the first candidate, for the message that names it
    assert simulation_sockets(tmp_path) == []
