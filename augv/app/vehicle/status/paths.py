"""Where the status socket is: the default path, the candidates a client tries, and the ``[status]``
configuration of the server (``docs/status.md``); a running ``augv sim``'s socket in its run
directory (``out/sim/<scenario>-seed<N>/status.sock``).
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import stat
import tempfile
from collections.abc import Mapping
from pathlib import Path

SOCKET_NAME = "status.sock"
SIM_RUNS = Path("out") / "sim"  # augv sim's run directories, under the working directory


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


def simulation_sockets(cwd: Path | None = None) -> list[Path]:
    """The status sockets of the simulations running from ``cwd`` (default: the working
    directory): ``out/sim/*/status.sock`` that a process serves, the newest first."""
    found = []
    for path in (cwd or Path.cwd()).joinpath(SIM_RUNS).glob(f"*/{SOCKET_NAME}"):
        with contextlib.suppress(OSError):
            st = path.lstat()
            if stat.S_ISSOCK(st.st_mode) and _served(path):
                found.append((st.st_mtime, path))
    return [path for _, path in sorted(found, reverse=True)]


def _served(path: Path) -> bool:
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.setblocking(False)
    try:
        return probe.connect_ex(str(path)) in (0, errno.EAGAIN, errno.EINPROGRESS)
    finally:
        probe.close()


def find_socket_path(
    environ: Mapping[str, str] | None = None, uid: int | None = None, cwd: Path | None = None
) -> Path:
    """The first candidate (:func:`socket_candidates`) that is a socket, else the newest running
    simulation's from ``cwd`` (:func:`simulation_sockets`), else the first candidate."""
    candidates = socket_candidates(environ, uid)
    for path in candidates:
        with contextlib.suppress(OSError):
            if stat.S_ISSOCK(path.lstat().st_mode):
                return path
    sims = simulation_sockets(cwd)
    return sims[0] if sims else candidates[0]
