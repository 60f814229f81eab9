"""``augv bench starved``: the bus of a starved vehicle process.

The unmodified ``augv run`` against every simulated device and ``augv sim-vcu`` (as ``augv bench
run``, inside ``unshare -n``), driving, while ``busy`` processes spin on the CPU at ``nice 19``
(two on a two-core machine: every core taken), and, to show where the scheduler stops
helping, at ``nice 0`` beside the process. A tap on the bus takes each ``NAV_Command``'s
kernel receive time (SO_TIMESTAMPNS, so the tap's own starvation does not count) and reports
the longest time the bus went without one (against the VCU's 300 ms), how many gaps exceeded
300 ms, whether a DRIVE ever came right after such a gap (it must not: the frame after a gap
is late and says STOP OVERRUN), and the process's own counts from ``NAV_Diag`` (late frames,
skipped deadlines) and its status socket (wake lateness). Rows for the normal scheduler
(unloaded, busy loops at nice 19, at nice 0) and for ``SCHED_FIFO`` (where the process is
allowed it: root, or ``LimitRTPRIO`` under systemd) with busy loops at nice 0. The machine's
load average is in each row: other work on the machine counts too. Nothing here is asserted
by a test.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from augv.app.benchmarks import Progress, silent
from augv.app.netns import GROUP, run_inside
from augv.core.errors import AugvError

TARGET = "starved"
VCU_TIMEOUT_S = 0.3
BUSY = "while True: pass"


class _Tap:
    """NAV_Command and NAV_Diag frames with their kernel receive times, on a thread."""

    def __init__(self) -> None:
        import can

        from augv.core.protocols.can import CanCodec

        self.bus = can.Bus(interface="udp_multicast", channel=GROUP, port=43113, fd=False)
        self.codec = CanCodec()
        self.commands: list[tuple[float, str, str]] = []
        self.diags: list[dict[str, Any]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()

    def _listen(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.1)
            if msg is None or msg.arbitration_id not in (0x200, 0x301):
                continue
            d = self.codec.decode(msg.arbitration_id, bytes(msg.data))
            if d is None:
                continue
            if msg.arbitration_id == 0x200:
                self.commands.append((msg.timestamp, str(d.signals["Mode"]),
                                      str(d.signals["StopReason"])))
            else:
                self.diags.append(dict(d.signals))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.bus.shutdown()


def _gaps(frames: list[tuple[float, str, str]]) -> dict[str, object]:
    gaps = [(b[0] - a[0], b) for a, b in itertools.pairwise(frames)]
    if not gaps:
        return {"frames": len(frames)}
    values = sorted(g for g, _ in gaps)
    over = [(g, f) for g, f in gaps if g > VCU_TIMEOUT_S]
    return {
        "frames": len(frames),
        "gap_max_ms": round(values[-1] * 1000, 1),
        "gap_p99_ms": round(values[int(0.99 * (len(values) - 1))] * 1000, 1),
        "gaps_over_300ms": len(over),
        "drive_after_gap": sum(1 for _, f in over if f[1] == "DRIVE"),
        "drive_after_late_gap": sum(1 for g, f in gaps if g > 0.15 and f[1] == "DRIVE"),
        "stops": sorted({f[2] for _, f in gaps if f[1] == "STOP"}),
    }


async def _inner(duration_s: float, folder: Path, priority: int, busy: int,
                 busy_nice: int = 19) -> dict[str, object]:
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
                         route_file=route, realtime_priority=priority)
    (folder / "augv.toml").write_bytes(tomli_w.dumps(cfg).encode())
    tap = _Tap()
    vcu = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "sim-vcu", "--interface", "udp_multicast", "--channel",
        GROUP, "--duration", str(duration_s + 120), stdout=asyncio.subprocess.DEVNULL)
    run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "run", "--config", str(folder / "augv.toml"),
        "--status-socket", str(folder / "status.sock"),
        env=dict(os.environ, RUNTIME_DIRECTORY=str(folder)),
        stdout=(folder / "run.log").open("w"), stderr=subprocess.STDOUT)
    spinners: list[asyncio.subprocess.Process] = []
    out: dict[str, object] = {"priority": priority, "busy": busy, "busy_nice": busy_nice}
    try:
        t0 = time.monotonic()
        while not any(m == "DRIVE" for _, m, _ in tap.commands):
            if time.monotonic() - t0 > 90 or run.returncode is not None:
                raise AugvError("augv run did not drive within 90 s")
            await asyncio.sleep(0.1)
        await asyncio.sleep(2.0)
        for _ in range(busy):
            spinners.append(await asyncio.create_subprocess_exec(
                "nice", "-n", str(busy_nice), sys.executable, "-c", BUSY))
        load0 = os.getloadavg()[0]
        n0, diag0 = len(tap.commands), len(tap.diags)
        await asyncio.sleep(duration_s)
        window = tap.commands[n0:]
        out.update(_gaps(window))
        diags = tap.diags[diag0:]
        if diags:
            first, last = tap.diags[max(diag0 - 1, 0)], diags[-1]
            out["late_frames"] = (int(last["LateFrames"]) - int(first["LateFrames"])) % 256
            out["skipped_deadlines"] = (
                int(last["SkippedDeadlines"]) - int(first["SkippedDeadlines"])) % 256
            out["worst_wake_ms"] = max(float(d["MaxLateness"]) for d in diags)
        client = StatusClient(folder / "status.sock")
        client.connect()
        poll = await asyncio.to_thread(client.request, "?POLL;", "POLL")
        client.close()
        timings = ((poll.get("frame") or {}).get("timings") or {})
        late = timings.get("lateness_ms") or {}
        out["lateness_p99_ms"], out["lateness_max_ms"] = late.get("p99"), late.get("max")
        out["load_avg"] = round((load0 + os.getloadavg()[0]) / 2, 2)
        out["realtime"] = next((json.loads(line).get("sched_fifo") for line in
                                (folder / "run.log").read_text().splitlines()
                                if '"ready"' in line), None)
    finally:
        for p in spinners:
            with contextlib.suppress(ProcessLookupError):
                p.kill()
            await p.wait()
        for p in (run, vcu):
            if p.returncode is None:
                p.send_signal(signal.SIGTERM)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(p.wait(), 20.0)
                if p.returncode is None:
                    p.kill()
                    await p.wait()
        tap.close()
        await devices.stop()
    return out


def measure(duration_s: float, priority: int, busy: int, busy_nice: int = 19) -> dict[str, Any]:
    if shutil.which("nice") is None:
        raise AugvError("augv bench starved needs nice (coreutils)")
    with tempfile.TemporaryDirectory(prefix="augv-bench-starved-") as tmp:
        out = Path(tmp) / "result.json"
        inner = [sys.executable, "-m", "augv.app.benchmarks.starved", "--duration",
                 str(duration_s), "--dir", tmp, "--out", str(out), "--priority", str(priority),
                 "--busy", str(busy), "--nice", str(busy_nice)]
        return run_inside(inner, out, duration_s + 240, "augv bench starved")


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    duration = 10.0 if quick else 30.0
    busy = os.cpu_count() or 2
    for priority, n, nice in ((0, 0, 19), (0, busy, 19), (0, busy, 0), (20, busy, 0)):
        policy = "SCHED_FIFO 20" if priority else "normal scheduling"
        load = f"{n} busy loops at nice {nice}" if n else "no busy loop"
        progress(f"augv run, {policy}, {load}, {duration:.0f} s")
        r = measure(duration, priority, n, nice)
        yield {"name": f"bus gaps, {policy}, {load}", **r}


def main() -> int:
    p = argparse.ArgumentParser(description="inside the namespace: the measured run")
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--dir", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--priority", type=int, required=True)
    p.add_argument("--busy", type=int, required=True)
    p.add_argument("--nice", type=int, default=19)
    args = p.parse_args()
    result = asyncio.run(_inner(args.duration, Path(args.dir), args.priority, args.busy,
                                args.nice))
    Path(args.out).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
