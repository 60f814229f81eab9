"""gpsd's own clients against the status socket, as a user runs them: Debian's ``gpsd-clients``
(gpspipe, cgps) and ``python3-gps`` (the ``gps`` module of the system's /usr/bin/python3), over
``socat`` (they speak TCP; the status socket is a Unix socket). tools/apt-deps.sh installs
them; where one is missing, :func:`missing` says which and from which package."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tests.terminal import Tmux

SYSTEM_PYTHON = "/usr/bin/python3"
PACKAGES = {"gpspipe": "gpsd-clients", "cgps": "gpsd-clients", "socat": "socat",
            "tmux": "tmux", "gps": "python3-gps"}
CLIENT_TIMEOUT_S = 30.0  # a bound on a hang, not a measurement


def missing(*tools: str) -> str | None:
    """Why one of ``tools`` cannot run here (``gps``: the Python module), or None."""
    for tool in tools:
        if tool == "gps":
            if not Path(SYSTEM_PYTHON).exists():
                return f"{SYSTEM_PYTHON} is not installed"
            probe = subprocess.run([SYSTEM_PYTHON, "-c", "import gps"], capture_output=True,
                                   timeout=CLIENT_TIMEOUT_S, check=False)
            if probe.returncode != 0:
                return (f"the Python gps module is not installed for {SYSTEM_PYTHON} (Debian "
                        "package python3-gps; tools/apt-deps.sh installs it)")
        elif shutil.which(tool) is None:
            return (f"{tool} is not installed (Debian package {PACKAGES[tool]}; "
                    "tools/apt-deps.sh installs it)")
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def tcp_bridge(unix_path: Path) -> Iterator[int]:
    """``socat TCP-LISTEN:<port>,bind=127.0.0.1,fork UNIX-CONNECT:<unix_path>``: the TCP port
    gpsd's clients connect to. Stopped (its process group: the forked children too) after."""
    port = _free_port()
    proc = subprocess.Popen(
        ["socat", f"TCP-LISTEN:{port},bind=127.0.0.1,fork,reuseaddr", f"UNIX-CONNECT:{unix_path}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        end = time.monotonic() + 10.0
        while True:  # listening yet? (ss would do; a connect is one line and needs nothing)
            if proc.poll() is not None:
                raise AssertionError(f"socat exited: {proc.stderr.read().decode()!r}")  # type: ignore[union-attr]
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 1):
                break
            if time.monotonic() > end:
                raise AssertionError("socat did not listen within 10 s")
            time.sleep(0.05)
        yield port
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10)
        if proc.stderr is not None:
            proc.stderr.close()


def gpspipe(port: int, lines: int = 10) -> list[dict[str, Any]]:
    """``gpspipe -w -n LINES 127.0.0.1:PORT``: every line it printed, parsed."""
    out = subprocess.run(["gpspipe", "-w", "-n", str(lines), f"127.0.0.1:{port}"],
                         capture_output=True, text=True, timeout=CLIENT_TIMEOUT_S, check=False)
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines() if line.strip()]


# What a user of the gps module writes: stream with WATCH_ENABLE | WATCH_JSON, read reports, use
# the fix the module keeps (gps.fix), not the raw JSON.
_GPS_SCRIPT = r"""
import json, sys
import gps
session = gps.gps(host="127.0.0.1", port=int(sys.argv[1]), mode=gps.WATCH_ENABLE | gps.WATCH_JSON)
want, seen = int(sys.argv[2]), 0
while seen < want:
    report = session.next()
    if report["class"] == "TPV":
        seen += 1
        f = session.fix
        print(json.dumps({"device": session.device, "mode": f.mode, "time": f.time,
                          "lat": f.latitude, "lon": f.longitude, "track": f.track,
                          "speed": f.speed, "epx": f.epx, "epy": f.epy, "status": f.status}),
              flush=True)
    elif report["class"] == "SKY":
        print(json.dumps({"class": "SKY", "hdop": session.hdop}), flush=True)
"""


def python_gps(port: int, tpvs: int = 5) -> list[dict[str, Any]]:
    """The Python gps module's view of the first ``tpvs`` TPVs (and the SKYs among them)."""
    out = subprocess.run([SYSTEM_PYTHON, "-c", _GPS_SCRIPT, str(port), str(tpvs)],
                         capture_output=True, text=True, timeout=CLIENT_TIMEOUT_S, check=False)
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines()]


def cgps(tmux: Tmux, port: int) -> None:
    """``cgps -s`` in ``tmux``'s session on a 100 x 30 terminal; read it with ``tmux.screen()``."""
    tmux("new-session", "-d", "-s", tmux.session, "-x", "100", "-y", "30",
         f"exec cgps -s 127.0.0.1:{port}")


def cgps_latitude(lat: float) -> str:
    """How cgps shows a latitude (degrees, 8 decimals, hemisphere)."""
    return f"{abs(lat):.8f} {'N' if lat >= 0 else 'S'}"
