"""``augv sim`` in real time: the unmodified ``augv run`` drives a vehicle in the simulated world.

Nothing of the vehicle process is simulated: ``augv run`` is started as its own process with a
configuration that points it at simulated devices, and meets them as it meets real ones —

- the **GPS** receiver on a pseudo-terminal, NMEA from :class:`drivers.sim.gps.GpsSimulator` on
  the world's truth track, with the scenario's outages and jumps
  (:meth:`augv.world.world.World.reported_epoch`);
- each **LMS2xx** scanner on a pseudo-terminal and each **CoLa** scanner on TCP at 127.0.0.1
  (:mod:`drivers.sim`), every scan ray-cast in the world when the device makes it; a
  ``laser_cut`` event pulls the device's plug, a ``laser_fault`` sets its status bytes to an
  error;
- the **VCU** (:class:`augv.world.vcu.SimVcu`) on the CAN bus — python-can ``udp_multicast``,
  so the whole run happens inside a private network namespace (``unshare -n``, entered by the
  command itself: outside one the multicast frames would leave the machine) — whose plant moves
  the world's vehicle; ``vcu_silence`` silences its transmitter, ``estop_press`` presses its
  emergency stop;
- the **road camera**'s datagrams on UDP to the process's ``[process] road_port``.

``augv run`` starts first; its warm-up (every Numba kernel compiled or loaded, minutes on a
cold cache on a busy machine) is waited for while the process lives and its CPU time grows (the
progress shows it), and the world's own kernels warm up meanwhile. Once the process says
``READY=1`` on the notification socket it is given (``NOTIFY_SOCKET``, as systemd gives the
service: the process says it after its warm-up, and its status socket listens before the warm-up,
so a connection to that proves nothing) the world and its devices start: the scenario's time 0,
as the fast mode's is its first frame.

The run's end is judged from the process and the truth, whoever watches what: the fast mode's
:class:`augv.world.judge.Judge` takes every VCU tick and every ``NAV_Command`` the VCU hears on
the bus (the process's frames as it sent them), so it ends as the judge decides (a contact, the
route's end reached by the truth and the vehicle at rest, stuck), at the scenario's time limit
(its own timer), when the process exits, or on SIGINT/SIGTERM; then ``augv run`` gets SIGTERM
and must end with exit status 0. The status socket (``?WATCH``: a ``FRAME`` per frame, and a
``MAP`` every second for the planned path) fills the same :class:`augv.world.runlog.RunLog` as
the fast mode with the frames up to the end, so the summary, the table and the pictures are the
same; a stream the server drops (a client too slow: ``[status] queue_lines``, 4096 in
``augv-sim.toml``) is opened again and the frames it skipped are counted in the summary's
``realtime`` block. The progress comes from the run's own clock: a bar on a terminal, a line
every 10 s elsewhere.

The run directory holds ``augv.toml`` (the process's configuration: the base configuration with
the simulated devices, the route and the scenario's overrides laid over it), ``route.csv``,
``augv-run.log`` (the process's JSON log lines), ``run.mcap`` (the process's own recording,
``augv run --record``, with the scenario and seed in its metadata: ``augv replay`` replays it;
the world's truth is added to it when the run has ended, :mod:`augv.app.recording.truth`),
``summary.json`` and the pictures. The pseudo-terminal links (``sim/``), the status socket and
the notification socket are removed when the run ends. A run directory that holds an earlier
run's files is refused before anything starts, unless ``--force``
(:func:`augv.app.files.output_dir`, :data:`RUN_FILES`).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import dataclasses
import datetime
import functools
import json
import math
import os
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from mcap.exceptions import McapError

from augv.app.config import AugvConfig
from augv.app.netns import GROUP, NETNS_SETUP
from augv.app.recording.truth import TruthFeed, add_truth
from augv.app.sim.devices import SimDevices, SimLaser
from augv.core.errors import AugvError
from augv.core.grid import Grid
from augv.core.log import get_logger
from augv.core.protocols.can import COMMAND
from augv.core.resources import shipped_path
from augv.world.fast import Devices, FrameMap, laser_models
from augv.world.judge import Judge
from augv.world.runlog import FrameEntry, RunLog
from augv.world.scenario import Scenario
from augv.world.vcu import SimVcu, VcuSimState
from augv.world.world import World
from drivers.can_bus import CanConfig
from drivers.sim.gps import SimEpoch

log = get_logger(__name__)

SIM_CONFIG = shipped_path("augv-sim.toml")
CAN_PORT = 43113
COLA_PORT = 2112  # the first CoLa scanner's; the next ones count up
ROAD_PORT = 5600
INSIDE_ENV = "AUGV_SIM_NAMESPACE"
MAP_EVERY = 10  # frames between MAP requests (one planned path a second, as the fast mode)
# The warm-up compiles every kernel on a cold cache: minutes on a busy machine. It is waited for
# while the process lives and its CPU time grows; this long without any is a stalled process.
WARM_UP_STALL_S = 120.0
STOP_TIMEOUT_S = 15.0
EVENT_PERIOD_S = 0.02
# what a run writes in its directory (and the pictures, augv.app.sim.pictures.picture_names)
RUN_FILES = ("augv.toml", "route.csv", "augv-run.log", "run.mcap", "summary.json",
             "status.sock", "notify.sock", "sim")
WATCH_RETRY_S = 0.2


# --- the process's readiness --------------------------------------------------------------------


def _notify_socket(path: Path) -> socket.socket:
    """The datagram socket ``augv run`` says ``READY=1`` on, as to systemd (its sd_notify)."""
    path.unlink(missing_ok=True)  # a run killed before its end left it
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.setblocking(False)
    return sock


def _said_ready(sock: socket.socket) -> bool:
    """Whether a datagram waiting on ``sock`` has a ``READY=1`` line (the others, STATUS= and
    WATCHDOG=1, are read and let go)."""
    while True:
        try:
            data = sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return False
        if b"READY=1" in data.split(b"\n"):
            return True


# --- the namespace ------------------------------------------------------------------------------


def inside_namespace() -> bool:
    return os.environ.get(INSIDE_ENV) == "1"


def _namespace_prefix() -> list[str]:
    """``unshare -n`` (root), else ``unshare -rn`` (a user namespace, mapped to root in it)."""
    problems = []
    for prefix in (["unshare", "-n"], ["unshare", "-rn"]):
        try:
            probe = subprocess.run([*prefix, "sh", "-c", NETNS_SETUP], capture_output=True,
                                   text=True, timeout=10)
        except FileNotFoundError:
            raise AugvError("augv sim: the real-time mode runs in a private network namespace "
                            "and needs unshare (util-linux); augv sim --fast needs none") from None
        except subprocess.TimeoutExpired:
            problems.append(f"{' '.join(prefix)}: timed out")
            continue
        if probe.returncode == 0:
            return prefix
        problems.append(f"{' '.join(prefix)}: {probe.stderr.strip() or probe.returncode}")
    raise AugvError(
        "augv sim: the real-time mode runs in a private network namespace (the simulated CAN "
        f"bus is IP multicast on loopback), and none can be made here: {'; '.join(problems)}. "
        "augv sim --fast needs none"
    )


PR_SET_PDEATHSIG = 1  # prctl(2)


def _die_with_parent(parent: int) -> None:
    """In a child, before its exec: SIGTERM when the parent ends, however it ends. A killed
    ``augv sim`` (Ctrl-\\, a test's timeout, an OOM kill) leaves no simulated world and no
    navigation process running; SIGTERM lets ``augv run`` send its SHUTDOWN STOP first."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # the parent ended before the request was made
        os.kill(os.getpid(), signal.SIGTERM)


def run_in_namespace(argv: list[str]) -> int:
    """Run ``augv <argv>`` again inside a new network namespace with loopback multicast; the
    exit status of that run. Ctrl-C reaches the run inside (same process group), which ends
    cleanly; this process only waits for it."""
    prefix = _namespace_prefix()
    env = dict(os.environ, **{INSIDE_ENV: "1"})
    cmd = [*prefix, "sh", "-c", f'{NETNS_SETUP} && exec "$@"', "augv-sim", sys.executable,
           "-m", "augv", *argv]
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        orphan_guard = functools.partial(_die_with_parent, os.getpid())
        return subprocess.run(cmd, env=env, preexec_fn=orphan_guard).returncode
    finally:
        signal.signal(signal.SIGINT, previous)


def _cpu_seconds(pid: int) -> float | None:
    """User and system CPU time of process ``pid`` (every thread), or None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _in_daemon_thread(fn: Callable[[], None]) -> asyncio.Future[None]:
    """``fn()`` in a daemon thread: a run that ends meanwhile (Ctrl-C) does not wait for it, as
    it would for the loop's default executor."""
    loop = asyncio.get_running_loop()
    done: asyncio.Future[None] = loop.create_future()

    def settle(exc: BaseException | None) -> None:
        if not done.done():
            if exc is None:
                done.set_result(None)
            else:
                done.set_exception(exc)

    def target() -> None:
        outcome: BaseException | None = None
        try:
            fn()
        except BaseException as exc:  # handed to the loop, raised where it is awaited
            outcome = exc
        with contextlib.suppress(RuntimeError):  # the loop is gone: nobody waits any more
            loop.call_soon_threadsafe(settle, outcome)

    threading.Thread(target=target, name="sim-warm-up", daemon=True).start()
    return done


# --- one run -------------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What a real-time run adds to the summary: how the process ended, and its frame timing
    as it reported it."""

    process_exit: int | None = None
    last_command: tuple[str, str] = ("", "")  # mode, reason of the last NAV_Command on the bus
    frames: int = 0
    lateness_ms: dict[str, float] = field(default_factory=dict)
    compute_ms: dict[str, float] = field(default_factory=dict)
    overruns: int = 0
    warm_up_s: float | None = None  # from the process's start to its READY=1
    world_start_utc: str | None = None  # the scenario's time 0 (ISO 8601, as the log's times)
    commands: int = 0  # NAV_Commands heard on the bus while the run went on
    frames_logged: int = 0  # frames in the run's log (the summary's, the pictures'): the stream's
    watch_drops: int = 0  # the status stream ended under the watcher, the process alive
    frames_missed: int = 0  # frames the status stream skipped (its seq numbers)
    signal: str | None = None  # the signal that interrupted the run

    def as_dict(self) -> dict[str, object]:
        return {"process_exit": self.process_exit, "last_command": list(self.last_command),
                "frames": self.frames, "lateness_ms": self.lateness_ms,
                "compute_ms": self.compute_ms, "overruns": self.overruns,
                "warm_up_s": self.warm_up_s, "world_start_utc": self.world_start_utc,
                "commands": self.commands,
                "frames_logged": self.frames_logged,
                "watch_drops": self.watch_drops, "frames_missed": self.frames_missed,
                "signal": self.signal}


Progress = Callable[[str, int], None]  # the run's state in a line, the waypoints reached
Connection = tuple[asyncio.StreamReader, asyncio.StreamWriter]


class RealTimeRun:
    """One real-time run of ``scenario``: :meth:`run` to its end; :attr:`log` and
    :attr:`outcome` hold what it did."""

    def __init__(
        self,
        scenario: Scenario,
        cfg: AugvConfig,
        devices: Devices,
        seed: int,
        folder: Path,
        *,
        base_config: Path = SIM_CONFIG,
        progress: Progress | None = None,
        process_args: tuple[str, ...] = (),
        progress_period_s: float = 10.0,
    ) -> None:
        self.scenario = scenario
        self.cfg = cfg
        self.devices = devices
        self.seed = seed
        self.folder = folder
        self.base_config = base_config
        self.progress = progress
        self.progress_period_s = progress_period_s
        self.process_args = process_args
        self.recording = folder / "run.mcap"
        self.socket_path = folder / "status.sock"
        self.notify_path = folder / "notify.sock"
        self.world = World(scenario, laser_models(cfg.nav, devices), cfg.nav.vehicle,
                           devices.vcu.wheelbase_m)
        route = scenario.local_route(cfg.nav)
        self.nav_to_world = FrameMap(route.frame, self.world.frame)
        self.log = RunLog(scenario.name, seed, scenario.route_xy(), route.length_m(),
                          route.count)
        self.outcome = Outcome()
        self.grid = Grid.from_config(cfg.nav.grid)
        self.sim = SimDevices(
            folder / "sim", self.world.gps_track, self._lasers(), gps_cfg=devices.gps,
            seed=seed, epoch_filter=self._reported,
        )
        self.judge = Judge.for_run(self.world, scenario, cfg.nav, devices.vcu.limits())
        self._t0 = 0.0
        self._world_started = False
        self._warming: tuple[float, float] = (0.0, 0.0)  # seconds since the start, CPU seconds
        self._last_frame: tuple[Any, Any] = (None, None)
        self._last_seq: int | None = None
        self._stop = asyncio.Event()
        self._ended = ""
        self._end_s = math.inf  # world time of the end: frames after it are not the run's
        self._supervision = ""
        self._codec: Any = None
        self._command_id = -1

    # --- the world's devices -------------------------------------------------------------------

    def now(self) -> float:
        """World time: seconds since the devices started (monotonic, as every process's)."""
        return time.monotonic() - self._t0

    def _lasers(self) -> list[SimLaser]:
        out = []
        cola = 0
        for name, laser in sorted(self.cfg.lasers.items()):
            kind = laser.driver
            port = 0
            if kind == "cola":
                port, cola = COLA_PORT + cola, cola + 1

            def ranges(angles: np.ndarray, scanner: str = name) -> np.ndarray:
                return self.world.ranges(scanner, angles, self.now())

            out.append(SimLaser(name, kind, ranges, port=port))
        return out

    def _warm_world(self) -> None:
        """Every scanner's ray cast and the clearance once, at the start pose."""
        angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
        for name in self.cfg.lasers:
            self.world.ranges(name, angles, 0.0)
        self.world.clearance_m(0.0)

    def _reported(self, e: SimEpoch) -> SimEpoch:
        """The receiver's epoch under the timeline, and the fix it reports into the log."""
        e = self.world.reported_epoch(e)
        if e.has_fix:
            x, y, _ = self.world.frame.to_enu(e.lat, e.lon)
            truth = self.world.pose_at(min(e.t, self.world.time_s))
            self.log.fixes.append((e.t, float(x), float(y),
                                   math.hypot(float(x) - truth.x_m, float(y) - truth.y_m)))
        return e

    def _on_tick(self, state: VcuSimState, mono: float) -> None:
        """After every VCU step: the world follows the plant; the truth is judged (once the
        run has ended the world stands as it ended)."""
        t = mono - self._t0
        if t < self.world.time_s or self.judge.ended or self._ended:
            return
        self.world.apply_vehicle(state.vehicle, t)
        if self.judge.tick(t):
            self._end("collision")
        self._supervision = state.supervision

    async def _events(self, vcu: SimVcu) -> None:
        """The scenario's timeline acted out on the devices."""
        cut: frozenset[str] = frozenset()
        faulted: frozenset[str] = frozenset()
        estop = False
        while True:
            cond = self.world.events_at(self.now())
            for name in sorted(cond.lasers_cut - cut):
                await self.sim.cut(f"lasers.{name}")
            for name in sorted(cut - cond.lasers_cut):
                await self.sim.restore(f"lasers.{name}")
            for name in sorted(cond.lasers_faulted ^ faulted):
                self.sim.fault(f"lasers.{name}", name in cond.lasers_faulted)
            cut, faulted = cond.lasers_cut, cond.lasers_faulted
            vcu.silent = cond.vcu_silent
            if cond.estop != estop:
                (vcu.trigger_estop if cond.estop else vcu.release_estop)()
                estop = cond.estop
            await asyncio.sleep(EVENT_PERIOD_S)

    async def _camera(self) -> None:
        """The road camera: the world's datagram at the camera's rate, on UDP."""
        cam = self.scenario.spec.camera
        period = 1.0 / cam.rate_hz
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        try:
            k = 0
            while True:
                deadline = self._t0 + cam.latency_s + k * period
                await asyncio.sleep(max(0.0, deadline - time.monotonic()))
                data = self.world.road_datagram(self.now())
                if data is not None:
                    with contextlib.suppress(OSError):  # nobody listening yet
                        sock.sendto(data, ("127.0.0.1", ROAD_PORT))
                k += 1
        finally:
            sock.close()

    # --- the process ---------------------------------------------------------------------------

    def write_config(self) -> Path:
        """The process's configuration: the base file with the simulated devices, the bus, the
        route and the scenario's overrides laid over it."""
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "route.csv").write_text(self.scenario.route_csv())
        tables = self.sim.config_tables()
        lasers: dict[str, Any] = {name: dict(t) for name, t in tables["lasers"].items()}  # type: ignore[union-attr]
        for name, table in lasers.items():
            if "lms2xx" in table:
                table["lms2xx"] = {**table["lms2xx"], "port": f"sim/lms2xx-{name}"}
        overlay: dict[str, Any] = {
            "base": str(self.base_config.resolve()),
            **{k: dict(v) for k, v in self.scenario.overrides.items()},
        }
        overlay["gps"] = {"transport": {"kind": "serial", "port": "sim/gps", "baudrate": 9600}}
        overlay["lasers"] = lasers
        overlay["can"] = {"interface": "udp_multicast", "channel": GROUP, "port": CAN_PORT}
        process = dict(overlay.get("process", {}))
        process.update(route_file="route.csv", realtime_priority=0, lock_memory=False)
        if self.world.road_lines:
            process["road_port"] = ROAD_PORT
        overlay["process"] = process
        path = self.folder / "augv.toml"
        path.write_bytes(tomli_w.dumps(overlay).encode())
        return path

    def _entry(self, frame: dict[str, Any]) -> FrameEntry:
        t = float(frame["time"]) - self._t0
        p = self.world.pose_at(min(t, self.world.time_s))
        command = frame.get("command") or {}
        pose = frame.get("pose")
        est = (math.nan, math.nan, math.nan)
        if pose is not None:
            x, y = self.nav_to_world(float(pose["east_m"]), float(pose["north_m"]))
            est = (x, y, float(pose.get("std_m") or math.nan))
        wp = frame.get("waypoint")
        compute = (frame.get("timings") or {}).get("compute_ms") or {}
        entry = FrameEntry(
            t_s=t, x_m=p.x_m, y_m=p.y_m, yaw_rad=p.yaw_rad, speed_mps=p.speed_mps,
            odometer_m=self.judge.odometer_m, on_road=self.world.on_road(p.t_s),
            clearance_m=self.judge.take_clearance(), mode=str(frame.get("mode", "STOP")),
            heading_deg=float(command.get("heading_deg", 0.0)),
            speed_cmd_mps=float(command.get("speed_mps", 0.0)),
            stop_reason=str(frame.get("stop_reason", "NONE")),
            step_s=float(compute.get("last", math.nan)) / 1000.0,
            est_x_m=est[0], est_y_m=est[1], est_sigma_m=est[2],
            waypoint_index=int(wp["index"]) if wp else None,
            arrived=frame.get("stop_reason") == "ARRIVED",
            supervision=self._supervision, reached=self.judge.reached,
        )
        self._last_frame = (frame.get("seq"), p)
        return entry

    def _add_map(self, m: dict[str, Any]) -> None:
        """A MAP answers for the newest frame: its goal and path, in the world, join that
        frame's entry (the vehicle frame of that frame is the truth pose then)."""
        seq, p = self._last_frame
        if seq is None or m.get("seq") != seq or not self.log.frames:
            return
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)

        def to_world(cells: list[list[int]]) -> np.ndarray:
            xy = self.grid.cells_to_metres(np.asarray(cells, dtype=np.int64).reshape(-1, 2))
            return np.stack([p.x_m + c * xy[:, 0] - s * xy[:, 1],
                             p.y_m + s * xy[:, 0] + c * xy[:, 1]], axis=1)

        goal = None
        if m.get("goal") is not None:
            g = to_world([m["goal"]])[0]
            goal = (float(g[0]), float(g[1]))
        path = to_world(m["path"]) if m.get("path") else None
        self.log.frames[-1] = dataclasses.replace(self.log.frames[-1], goal_xy=goal,
                                                  path_xy=path)

    async def _wait_ready(self, run: asyncio.subprocess.Process,
                          notify: socket.socket) -> Connection | None:
        """The process's ``READY=1`` on ``notify`` (its warm-up done), then a connection to its
        status socket; None when the run ended first (the process exited, a signal) or the
        process stalled: alive, no CPU time for :data:`WARM_UP_STALL_S`."""
        start = time.monotonic()
        cpu, progressed = 0.0, start
        while not self._stop.is_set():
            if _said_ready(notify):
                self.outcome.warm_up_s = round(time.monotonic() - start, 3)
                with contextlib.suppress(OSError):
                    return await asyncio.open_unix_connection(str(self.socket_path))
                return None  # the watcher opens it again
            now = time.monotonic()
            used = _cpu_seconds(run.pid)
            if used is not None and used > cpu:
                cpu, progressed = used, now
            self._warming = (now - start, cpu)
            if now - progressed > WARM_UP_STALL_S:
                log.error("sim_process_stalled", after_s=round(now - start, 1),
                          cpu_s=round(cpu, 2), without_cpu_s=WARM_UP_STALL_S)
                self._end("not_ready")
                return None
            if run.returncode is not None:
                return None  # its exit is ended on by _process_exit
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), 0.2)
        return None

    async def _watch(self, run: asyncio.subprocess.Process, conn: Connection | None) -> None:
        """Every FRAME of the process into the log, for as long as the process runs: a stream
        that ends under the watcher (the server dropped it as too slow) is opened again and
        the frames it skipped are counted. The run's end is decided elsewhere (the bus, the
        truth, the process, the clock), never by this stream."""
        while True:
            if conn is None:
                try:
                    conn = await asyncio.open_unix_connection(str(self.socket_path))
                except OSError:
                    if run.returncode is not None:
                        return
                    await asyncio.sleep(WATCH_RETRY_S)
                    continue
            reader, writer = conn
            conn = None
            why = "end of stream"
            try:
                writer.write(b'?WATCH={"enable":true}\n')
                await writer.drain()
                await self._read(reader, writer)
            except (OSError, ValueError) as exc:  # a reset connection, a line cut short
                why = repr(exc)
            except Exception as exc:  # a frame this watcher cannot read: said, and read on
                log.exception("sim_watch_failed", error=repr(exc))
                why = repr(exc)
            finally:
                writer.close()
                with contextlib.suppress(OSError):
                    await writer.wait_closed()
            if run.returncode is not None or self._ended:
                return
            self.outcome.watch_drops += 1
            log.warning("sim_watch_dropped", why=why, drops=self.outcome.watch_drops,
                        note="the status stream is opened again")

    async def _read(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while True:
            line = await reader.readline()
            if not line:
                return
            obj = json.loads(line)
            kind = obj.get("class")
            if kind == "MAP":
                self._add_map(obj)
            if kind != "FRAME":
                continue
            seq = obj.get("seq")
            if isinstance(seq, int):
                if self._last_seq is not None and seq > self._last_seq + 1:
                    self.outcome.frames_missed += seq - self._last_seq - 1
                self._last_seq = seq
            self._note_timings(obj)
            t = float(obj["time"]) - self._t0
            if t < 0.0 or t > self._end_s:
                continue  # before the world started, after the end (the stream lags the bus)
            entry = self._entry(obj)
            self.log.add(entry)
            if len(self.log.frames) % MAP_EVERY == 0:
                writer.write(b"?MAP;\n")  # answered before the next FRAME, mostly

    async def _process_exit(self, run: asyncio.subprocess.Process) -> None:
        await run.wait()
        self._end("process_exit")

    async def _time_limit(self) -> None:
        await asyncio.sleep(max(0.0, self._t0 + self.scenario.spec.time_limit_s
                                - time.monotonic()))
        self._end("time_limit")

    async def _ticker(self) -> None:
        """The progress, every ``progress_period_s``, whatever the status stream does."""
        if self.progress is None:
            return
        while True:
            self.progress(*self.state_line())
            await asyncio.sleep(self.progress_period_s)

    def state_line(self) -> tuple[str, int]:
        """The run's state in a line (the truth, the bus), and the waypoints the truth reached."""
        if not self._world_started:
            waited, cpu = self._warming
            return f"augv run warming up {waited:5.0f} s (cpu {cpu:.0f} s)", 0
        t = self.now()
        p = self.world.pose_at(min(t, self.world.time_s))
        mode, reason = self.outcome.last_command
        what = mode if mode == "DRIVE" else reason or "waiting for the first command"
        done = self.judge.reached
        line = (f"t {t:6.1f} s  {p.speed_mps:4.1f} m/s  {what:<20} "
                f"waypoint {done}/{self.log.waypoints_total}  {self.judge.odometer_m:7.1f} m")
        if self.outcome.watch_drops:
            line += f"  (status stream reopened {self.outcome.watch_drops}x)"
        return line, done

    def _note_timings(self, frame: dict[str, Any]) -> None:
        timings = frame.get("timings") or {}
        self.outcome.frames = int(timings.get("frames", self.outcome.frames))
        self.outcome.overruns = int(timings.get("overruns", 0))
        self.outcome.lateness_ms = dict(timings.get("lateness_ms") or {})
        self.outcome.compute_ms = dict(timings.get("compute_ms") or {})

    def _end(self, why: str) -> None:
        if not self._ended:
            self._ended = why
            self._end_s = self.now() if self._world_started else 0.0
            log.info("sim_run_ending", why=why)
        self._stop.set()

    def request_stop(self, signum: int = signal.SIGINT) -> None:
        """SIGINT/SIGTERM: end the run now (its summary is what happened until then)."""
        if self.outcome.signal is None:
            self.outcome.signal = signal.Signals(signum).name
        self._end("interrupted")

    @property
    def world_started(self) -> bool:
        """The process came up and the world with it (the scenario's time runs)."""
        return self._world_started

    @property
    def interrupted_by(self) -> int | None:
        """The number of the signal that interrupted the run, or None."""
        return None if self.outcome.signal is None else int(signal.Signals[self.outcome.signal])

    async def run(self) -> RunLog:
        """The process first; once it says READY=1 (its warm-up done, however long that
        takes) the world and its devices: the scenario's time 0 is when the process is up, as
        the fast mode's is its first frame. Ends as :meth:`_end` is told, then the process gets
        SIGTERM."""
        config = self.write_config()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.request_stop, sig)
        tasks: list[asyncio.Task[None]] = []
        out = (self.folder / "augv-run.log").open("wb")
        run: asyncio.subprocess.Process | None = None
        notify: socket.socket | None = None
        try:
            record = ["--record", str(self.recording.resolve()),
                      "--record-meta", f"scenario={self.scenario.name}",
                      "--record-meta", f"seed={self.seed}"]
            notify = _notify_socket(self.notify_path)
            run = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "augv", "run", "--config", str(config),
                "--status-socket", str(self.socket_path), *record, *self.process_args,
                stdout=out, stderr=subprocess.STDOUT, cwd=self.folder,
                env={**os.environ, "NOTIFY_SOCKET": str(self.notify_path.resolve())},
                preexec_fn=functools.partial(_die_with_parent, os.getpid()),
            )
            tasks.append(asyncio.create_task(self._process_exit(run), name="sim-process"))
            tasks.append(asyncio.create_task(self._ticker(), name="sim-progress"))
            # the world's own kernels too, meanwhile: loaded or compiled at the first scan they
            # would stall every device at the start of the run
            warm = _in_daemon_thread(self._warm_world)
            conn = await self._wait_ready(run, notify)
            if self.outcome.warm_up_s is not None and not self._stop.is_set():  # READY=1
                await asyncio.shield(warm)
                await self._drive(run, conn, tasks)
            else:
                await self._stop_process(run)
        finally:
            if run is not None and run.returncode is None:
                run.kill()
                await run.wait()
            for task in tasks:
                task.cancel()
            for task in tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
            if self._world_started:
                await self.sim.stop()
            out.close()
            if notify is not None:
                notify.close()
                self.notify_path.unlink(missing_ok=True)
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
        self.log.ended = self._ended
        self.log.verdict = self.judge.verdict()
        self.outcome.frames_logged = len(self.log.frames)
        self._add_truth()
        return self.log

    async def _drive(self, run: asyncio.subprocess.Process, conn: Connection | None,
                     tasks: list[asyncio.Task[None]]) -> None:
        """The world and its devices around the ready process, until the run ends; then the
        process is stopped while the bus is still there to hear its SHUTDOWN."""
        await self.sim.start()
        self._t0 = self.sim.t0
        self.outcome.world_start_utc = datetime.datetime.now(datetime.UTC).strftime(
            "%Y-%m-%dT%H:%M:%S.%fZ")
        self._world_started = True
        can_cfg = CanConfig(interface="udp_multicast", channel=GROUP, port=CAN_PORT)
        vcu = SimVcu(self.devices.vcu, can_cfg, vehicle=self.world.initial_vehicle(),
                     on_tick=self._on_tick, on_frame=self._on_frame)
        self._codec = vcu.codec
        self._command_id = vcu.codec.frame_id(COMMAND)
        async with vcu:
            tasks.append(asyncio.create_task(self._events(vcu), name="sim-events"))
            if self.world.road_lines:
                tasks.append(asyncio.create_task(self._camera(), name="sim-camera"))
            tasks.append(asyncio.create_task(self._time_limit(), name="sim-limit"))
            watcher = asyncio.create_task(self._watch(run, conn), name="sim-watch")
            tasks.append(watcher)
            await self._stop.wait()
            await self._stop_process(run)
            # the frames the stream still held up to the end (it ends with the process)
            with contextlib.suppress(TimeoutError, Exception):
                await asyncio.wait_for(asyncio.shield(watcher), 2.0)

    def _add_truth(self) -> None:
        """The world's truth into the process's recording, beside its estimate: the scene,
        the true pose and footprint at every frame the run logged, the contact."""
        if not self.recording.exists():
            return
        feed = TruthFeed(self.world, self.nav_to_world, offset_s=self._t0)
        messages = feed.start()
        for f in self.log.frames:
            messages += feed.pose(f.t_s, f.x_m, f.y_m, f.yaw_rad)
        contact = self.log.verdict.contact
        if contact is not None:
            messages += feed.pose(contact.t_s, *contact.vehicle) + feed.contact(contact)
        try:
            add_truth(self.recording, feed.channels(), messages)
        except (OSError, McapError, ValueError) as exc:  # the recording stays as it was
            log.error("sim_truth_not_recorded", path=str(self.recording), error=repr(exc))

    def _on_frame(self, frame_id: int, data: bytes, now: float) -> None:
        """Every NAV_Command the VCU hears: the last one's mode and reason, from the bus; while
        the run goes on each is a frame of the process for the judge, with the truth then (what
        the process did, whoever watches its status)."""
        if frame_id != self._command_id:
            return
        decoded = self._codec.decode(frame_id, data)
        if decoded is None or decoded.out_of_range:
            return
        mode, reason = str(decoded.signals["Mode"]), str(decoded.signals["StopReason"])
        self.outcome.last_command = (mode, reason)
        if self._ended:
            return
        self.outcome.commands += 1
        t = now - self._t0
        p = self.world.pose_at(min(t, self.world.time_s))
        ended = self.judge.frame(FrameEntry(
            t_s=t, x_m=p.x_m, y_m=p.y_m, yaw_rad=p.yaw_rad, speed_mps=p.speed_mps,
            odometer_m=self.judge.odometer_m, on_road=True, clearance_m=math.inf, mode=mode,
            heading_deg=float(decoded.signals["Heading"]),
            speed_cmd_mps=float(decoded.signals["Speed"]), stop_reason=reason,
            step_s=math.nan, arrived=reason == "ARRIVED",
        ))
        if ended:
            self._end(ended)

    async def _stop_process(self, run: asyncio.subprocess.Process) -> None:
        if run.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                run.send_signal(signal.SIGTERM)
            try:
                await asyncio.wait_for(run.wait(), STOP_TIMEOUT_S)
            except TimeoutError:
                log.error("sim_process_did_not_stop", after_s=STOP_TIMEOUT_S)
                run.kill()
                await run.wait()
        self.outcome.process_exit = run.returncode
        await asyncio.sleep(0.2)  # the SHUTDOWN frame's way through the bus


# --- the command's side --------------------------------------------------------------------------


class _Bar:
    """A progress bar on a terminal (rich), refreshed every second; a line every ten seconds
    elsewhere. Fed by the run's own clock, not by the frames it sees."""

    def __init__(self, scenario: Scenario, total: int) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.console = Console(stderr=True)
        self.scenario = scenario
        self.total = max(1, total)
        self.progress: Progress | None = None
        self.period_s = 10.0
        if self.console.is_terminal:
            self.period_s = 1.0
            self.progress = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(),
                TextColumn("{task.fields[state]}"), TimeElapsedColumn(),
                console=self.console, transient=False,
            )
            self.task = self.progress.add_task(scenario.name, total=self.total, state="starting")

    def __enter__(self) -> _Bar:
        if self.progress is not None:
            self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.stop()

    def __call__(self, state: str, done: int) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=done, state=state)
        else:
            print(f"augv sim: {self.scenario.name}: {state}", file=sys.stderr, flush=True)


def drive(
    scenario: Scenario,
    cfg: AugvConfig,
    devices: Devices,
    seed: int,
    folder: Path,
    base_config: Path,
    *,
    as_json: bool = False,
    force: bool = False,
) -> int:
    """One real-time run inside the namespace: progress, then the summary (a table, or JSON),
    ``summary.json`` and the pictures in ``folder``. Exit status 0 when the vehicle met nothing
    and the process ended cleanly (exit 0, a SHUTDOWN stop the last command on the bus); 128 +
    the signal's number when SIGINT (130) or SIGTERM ended the run early."""
    from augv.app.sim.pictures import draw_run
    from augv.app.sim.table import print_table
    from augv.world.runlog import summarise

    runner = RealTimeRun(scenario, cfg, devices, seed, folder, base_config=base_config,
                         process_args=("--force",) if force else ())
    socket = shlex.quote(str(runner.socket_path.resolve()))
    print(f"augv sim: the process's status: augv status --socket {socket} (or augv watch "
          f"--socket {socket})", file=sys.stderr, flush=True)
    with _Bar(scenario, runner.log.waypoints_total) as bar:
        runner.progress, runner.progress_period_s = bar, bar.period_s
        log_ = asyncio.run(runner.run())
    summary = summarise(log_)
    summary["realtime"] = runner.outcome.as_dict()
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    pictures = []
    if log_.frames:
        pictures = draw_run(scenario, log_, folder, cfg.nav.vehicle.crossable_trench_width_m,
                            cfg.nav.cspace.lateral_margin_m)
    if as_json:
        print(json.dumps(summary), flush=True)
    else:
        if log_.frames:
            print_table([summary], mode="")
        o = runner.outcome
        print(f"augv run: exit {o.process_exit}, last command on the bus "
              f"{' '.join(o.last_command) or 'none'}; {o.frames} frames, {o.overruns} overruns, "
              f"wake lateness p99 {o.lateness_ms.get('p99', '-')} ms, "
              f"step p99 {o.compute_ms.get('p99', '-')} ms, warm-up {o.warm_up_s} s")
        if o.watch_drops or o.frames_missed:
            print(f"augv sim: the status stream was dropped {o.watch_drops}x and reopened; "
                  f"{o.frames_missed} frames are missing from the summary's frame counts "
                  f"({len(log_.frames)} of them in it; the judge heard {o.commands} commands "
                  "on the bus)")
        if o.signal is not None:
            when = (f"at t {summary['time_s']} s" if runner.world_started else
                    "during the process's warm-up, before the world started")
            print(f"augv sim: interrupted ({o.signal}) {when}")
        written = ["augv.toml", "augv-run.log"]
        if runner.recording.exists():
            written.append(runner.recording.name)
        written += ["summary.json", *(p.name for p in pictures)]
        print(f"augv sim: run directory {folder} ({', '.join(written)})")
    if runner.interrupted_by is not None:
        return 128 + runner.interrupted_by  # as a shell reports a command a signal ended
    clean = runner.outcome.process_exit == 0 and runner.outcome.last_command == ("STOP",
                                                                                 "SHUTDOWN")
    collided = int(summary["collisions"]) > 0  # type: ignore[call-overload]
    return 0 if clean and not collided and log_.frames else 1
