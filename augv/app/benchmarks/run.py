"""``augv bench run``: the vehicle process for a minute, every device simulated.

The unmodified ``augv run`` process with the shipped vehicle configuration (SCHED_FIFO and
mlockall where allowed), against the simulated GPS (pty), LMS2xx (pty) and CoLa scanner (TCP on
127.0.0.1) and ``augv sim-vcu`` on ``udp_multicast``, all inside a private network namespace made
with ``unshare -n`` (the multicast route must not leave the machine). Rows: start to ``READY=1``
(the process's own sd_notify, received on a notify socket as systemd would), the frame loop's wake
lateness and compute time over the last 600 frames (median, 99th percentile, maximum: the status
socket's FRAME timings), overruns and skipped frames, and the resident memory a few seconds after
READY and at the end. :func:`measure` also runs the process with ``--record`` (and
``--foxglove`` with a viewer that never reads) for ``augv bench recording``
(:mod:`augv.app.benchmarks.recording`), and reports the CPU time the process used over the
measured window (``/proc/<pid>/stat``: user + system) and the size of the recording.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

from augv.app.benchmarks import Progress, silent
from augv.app.netns import GROUP, run_inside
from augv.core.errors import AugvError

TARGET = "run"


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (``/proc/<pid>/stat`` fields 14 and 15,
    in clock ticks)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds so far of each thread of a process, summed by thread name."""
    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
            name = (task / "comm").read_text().strip()
        except OSError:
            continue  # a thread that ended meanwhile
        fields = stat[stat.rindex(")") + 2:].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


async def _stuck_viewer(port: int) -> object:
    """A Foxglove WebSocket client that subscribes to every channel and never reads."""
    import websockets

    ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                  max_queue=1, max_size=None)
    advertised: list[dict[str, object]] = []
    async with asyncio.timeout(30.0):
        while not advertised:
            msg = await ws.recv()
            if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                advertised = json.loads(msg)["channels"]
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": c["id"]} for i, c in enumerate(advertised)]}))
    return ws


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


async def _inner(duration_s: float, folder: Path, mode: str = "none") -> dict[str, object]:
    import tomli_w

    from augv.app.sim.devices import open_ground_devices, process_config
    from augv.app.vehicle.status.client import StatusClient
    from augv.core.resources import shipped_path
    from drivers.sim.gps import straight_line

    devices = open_ground_devices(folder / "dev", straight_line(1.3, 103.8, 3.0, 0.0))
    await devices.start()
    route = folder / "route.csv"
    route.write_text("lat,lon\n1.300000000,103.800000000\n1.310000000,103.8\n")
    base = tomllib.loads(shipped_path("augv.toml").read_text())
    cfg = process_config(base, devices, interface="udp_multicast", channel=GROUP,
                         route_file=route, realtime_priority=20)
    (folder / "augv.toml").write_bytes(tomli_w.dumps(cfg).encode())
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(folder / "notify"))
    notify.setblocking(False)
    vcu = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "sim-vcu", "--interface", "udp_multicast", "--channel",
        GROUP, "--duration", str(duration_s + 60), stdout=asyncio.subprocess.DEVNULL)
    env = dict(os.environ, NOTIFY_SOCKET=str(folder / "notify"))
    extra: list[str] = []
    if mode in ("record", "record+foxglove"):
        extra += ["--record", str(folder / "run.mcap")]
    if mode == "record+foxglove":
        extra += ["--foxglove", "127.0.0.1:8765"]
    t_spawn = time.monotonic()
    run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "run", "--config", str(folder / "augv.toml"),
        "--status-socket", str(folder / "status.sock"), *extra, env=env,
        stdout=(folder / "run.log").open("w"), stderr=subprocess.STDOUT)
    out: dict[str, object] = {"mode": mode}
    viewer: object = None
    try:
        loop = asyncio.get_running_loop()
        ready = None
        while ready is None and time.monotonic() - t_spawn < 60:
            try:
                data = await loop.sock_recv(notify, 4096)
            except BlockingIOError:
                await asyncio.sleep(0.01)
                continue
            if b"READY=1" in data:
                ready = time.monotonic()
        if ready is None:
            raise AugvError("augv run sent no READY=1 within 60 s")
        out["ready_s"] = ready - t_spawn
        if mode == "record+foxglove":
            viewer = await _stuck_viewer(8765)
        await asyncio.sleep(5.0)  # devices found, frames running
        out["rss_start_mb"] = _rss_mb(run.pid)
        cpu0, threads0 = _cpu_s(run.pid), _thread_cpu_s(run.pid)
        await asyncio.sleep(duration_s)
        out["cpu_s"] = _cpu_s(run.pid) - cpu0
        threads1 = _thread_cpu_s(run.pid)
        out["thread_cpu_s"] = {k: round(v - threads0.get(k, 0.0), 3) for k, v in threads1.items()}
        out["rss_end_mb"] = _rss_mb(run.pid)
        client = StatusClient(folder / "status.sock")
        client.connect()
        poll = await asyncio.to_thread(client.request, "?POLL;", "POLL")
        client.close()
        out["frame"] = poll.get("frame")
    finally:
        for p in (run, vcu):
            if p.returncode is None:
                p.send_signal(signal.SIGTERM)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(p.wait(), 20.0)
                if p.returncode is None:
                    p.kill()
        if viewer is not None:
            viewer.transport.abort()  # type: ignore[attr-defined]
        await devices.stop()
        notify.close()
    out["run_exit"] = run.returncode
    mcap = folder / "run.mcap"
    if mcap.exists():
        out["file_bytes"] = mcap.stat().st_size
        out["recorded_s"] = _recorded_s(mcap)
    return out


def _recorded_s(path: Path) -> float:
    """The span of the recording's messages, seconds."""
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        stats = make_reader(fh).get_summary().statistics  # type: ignore[union-attr]
    return (stats.message_end_time - stats.message_start_time) / 1e9


def measure(duration_s: float, mode: str = "none") -> dict[str, object]:
    """Run the inner measurement inside a new network namespace; its results. ``mode``:
    ``none``, ``record`` or ``record+foxglove``."""
    with tempfile.TemporaryDirectory(prefix="augv-bench-run-") as tmp:
        out = Path(tmp) / "result.json"
        inner = [sys.executable, "-m", "augv.app.benchmarks.run", "--inner",
                 "--duration", str(duration_s), "--dir", tmp, "--out", str(out),
                 "--mode", mode]
        return run_inside(inner, out, duration_s + 180, "augv bench run")


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    duration = 10.0 if quick else 60.0
    progress(f"augv run for {duration:.0f} s against simulated devices (in unshare -n)")
    r = measure(duration)
    yield {"name": "start to READY=1 (warm Numba cache)", "seconds": r["ready_s"]}
    frame = r.get("frame") or {}
    timings = frame.get("timings", {}) if isinstance(frame, dict) else {}
    for key, label in (("lateness_ms", "wake lateness"), ("compute_ms", "frame compute")):
        t = timings.get(key) or {}
        yield {"name": f"{label} (last 600 frames)", "median_ms": t.get("median"),
               "p99_ms": t.get("p99"), "max_ms": t.get("max")}
    yield {"name": "frames", "frames": timings.get("frames"), "overruns": timings.get("overruns"),
           "skipped": timings.get("skipped"), "seconds": duration}
    start, end = float(r["rss_start_mb"]), float(r["rss_end_mb"])  # type: ignore[arg-type]
    yield {"name": "resident memory", "start_mb": start, "end_mb": end,
           "growth_mb": end - start}


def main() -> int:
    p = argparse.ArgumentParser(description="inside the namespace: the measured run")
    p.add_argument("--inner", action="store_true", required=True)
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--dir", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--mode", default="none", choices=("none", "record", "record+foxglove"))
    args = p.parse_args()
    result = asyncio.run(_inner(args.duration, Path(args.dir), args.mode))
    Path(args.out).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
