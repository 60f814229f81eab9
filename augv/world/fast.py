"""Fast mode: the navigation frame in a closed loop with the world on simulated time.

No processes, no sockets, no clock: one loop steps simulated time in the VCU's own tick
(``[sim_vcu] tick_ms``, 5 ms) and every device speaks its real bytes to the real decoders, as
``augv run`` would receive them, each device's bytes into the stream decoder its driver runs
(:mod:`augv.core.streams`, in a session that streams from the start):

- **front** and any LMS2xx scanner: 37.5 Hz (a 0.5° scan is two interlaced 75 Hz turns), each
  scan ray-cast in the world at its measurement time, encoded as the 0xB0 telegram of the
  simulated device (:class:`drivers.sim.lms2xx.Lms2xxSim` in the 32 m mode, the driver's unit),
  received after the telegram's time on the line at the driver's baud rate;
- **terrain** and any CoLa scanner: 50 Hz, ``LMDscandata`` from the simulated device's encoder
  in the configured dialect (:class:`augv.core.protocols.cola.Dialect`), received 1 ms later;
- **GPS**: :class:`drivers.sim.gps.GpsSimulator` on the world's truth track at 10 Hz (its noise:
  CEP, wander, jumps, outages), NMEA bytes received 40 ms after the epoch;
- **road detection**: the world's datagram at the camera's rate, parsed by
  :func:`augv.core.roads.parse_road_centroids`;
- **VCU**: :func:`augv.world.vcu.vcu_step` every tick with the ``NAV_Command`` frames the
  navigation sent (encoded by :class:`augv.core.protocols.can.CanCodec` with the frame step's
  own alive counter and CRC), its ``VCU_State`` checked (E2E, DBC, command echo) by
  :class:`augv.core.inputs.VcuStateInput` as :class:`drivers.vehicle_link.VehicleLink` does;
  the plant state goes to the world;
- **frames** at 10 Hz: every scan received since the last frame, the newest fix, the newest
  accepted VCU_State and its receive time, the newest road centroids, assembled by
  :class:`augv.core.inputs.InputAssembler` as augv run assembles them; the command goes on the
  bus and reaches the VCU at its next tick; ``NAV_Status`` after it at the first frame and every
  ``status_period_s`` (``[process] nav_status_period_s``), built as augv run builds it.

The scenario's timeline acts on the devices (a cut laser sends nothing, a silent VCU sends no
VCU_State, an outage makes the receiver report no fix, a jump moves the reported fix, the e-stop
latches in the VCU; a laser fault is reported to the frame as the driver would). Everything is
drawn from the seed: a scenario and a seed give the same commands on every run.

A laser's or the GPS's bytes reach their decoder when they are received, as in ``augv run``:
each frame first decodes, in order, every chunk received by its tick. Receive times are whole
nanoseconds (:mod:`augv.core.timestamps`). With a ``recording`` (:class:`Recording`: ``augv sim
--fast --out DIR`` writes ``run.mcap``) every chunk goes to it as it is decoded, every CAN frame
as it is received or sent, and every frame with what it was given, so that ``augv replay`` runs
the same bytes through the same decoders in the same order.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from augv.core.errors import EncodeError
from augv.core.families import run_devices, stream_decoder
from augv.core.frame import (
    Command,
    FrameConfig,
    FrameInputs,
    FrameRecord,
    command_frame,
    new_state,
    status_frame,
    status_signals,
    step,
)
from augv.core.geodesy import LocalFrame
from augv.core.inputs import InputAssembler, VcuStateInput
from augv.core.log import get_logger
from augv.core.protocols import e2e
from augv.core.protocols import lms2xx as L
from augv.core.protocols.can import COMMAND, STATUS, CanCodec
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.roads import RoadCentroids, parse_road_centroids
from augv.core.timestamps import whole_ns
from augv.world.judge import Judge
from augv.world.runlog import Contact, FrameEntry, RunLog
from augv.world.scenario import Scenario
from augv.world.vcu import VcuConfig, VcuSimState, press_estop, release_estop, vcu_step
from augv.world.world import LaserModel, Pose, World
from drivers.can_bus import CanConfig
from drivers.cola import ColaConfig
from drivers.lms2xx import Lms2xxConfig
from drivers.sim.cola import ScanLayout
from drivers.sim.gps import GpsSimConfig, GpsSimulator
from drivers.sim.lms2xx import Lms2xxSim

log = get_logger(__name__)

FRAME_PERIOD_S = 0.1
# the LMS2xx turns at 75 Hz, but a 0.5 deg scan is two interlaced turns of 1 deg: 361 beams
# come at 37.5 Hz
LMS2XX_HZ = 37.5
COLA_HZ = 50.0
LMS2XX_MODE = L.MODE_32M_FA  # range_max_m 30 of the front scanner needs the 32 m mode
LMS2XX_RANGE_M = 80.0  # what the device can see at all
COLA_RANGE_M = 20.0  # an LMS111
COLA_LATENCY_S = 0.001
GPS_LATENCY_S = 0.04
PATH_EVERY = 10  # frames between recorded paths (one a second)
# first measurement times: the devices are not in step with each other or with the frames
PHASE_S = {"lms2xx": 0.003, "cola": 0.007}


class FrameMap:
    """Local points of one tangent plane in another nearby one: the affine map through three
    points taken exactly (through latitude and longitude), good to millimetres over kilometres
    and a hundred times faster than the exact path for every point."""

    def __init__(self, src: LocalFrame, dst: LocalFrame, span_m: float = 1000.0) -> None:
        e = np.array([0.0, span_m, 0.0])
        n = np.array([0.0, 0.0, span_m])
        lat, lon, _ = src.to_geodetic(e, n)
        x, y, _ = dst.to_enu(lat, lon)
        self.offset = np.array([x[0], y[0]])
        self.matrix = np.array([[x[1] - x[0], x[2] - x[0]], [y[1] - y[0], y[2] - y[0]]]) / span_m

    def __call__(self, east_m: float, north_m: float) -> tuple[float, float]:
        m, o = self.matrix, self.offset
        return (float(o[0] + m[0, 0] * east_m + m[0, 1] * north_m),
                float(o[1] + m[1, 0] * east_m + m[1, 1] * north_m))


class Recording(Protocol):
    """Where a fast run's bytes, bus frames and frames go (``augv.app.recording.recorder``)."""

    def chunk(self, device: str, t: float, data: bytes) -> None: ...

    def event(self, device: str, t: float, kind: str, value: str) -> None: ...

    def can_frame(self, t: float, arbitration_id: int, data: bytes, direction: str) -> None: ...

    def scan(self, laser: str, scan: Scan) -> None: ...

    def fix(self, fix: GpsFix) -> None: ...

    def frame(self, seq: int, inputs: FrameInputs | None, record: FrameRecord | None,
              step_command: Command | None, sent: Command, *, tick_s: float, overrun: bool,
              compute_s: float) -> None: ...

    def truth(self, t: float, pose: Pose) -> None: ...

    def contact(self, contact: Contact) -> None: ...


@dataclass(frozen=True)
class Devices:
    """The device side of the vehicle's configuration the fast mode needs: each scanner's
    driver table (its protocol, baud rate, unit), the bus, the simulated VCU and GPS."""

    lasers: Mapping[str, Lms2xxConfig | ColaConfig]
    can: CanConfig = field(default_factory=CanConfig)
    vcu: VcuConfig = field(default_factory=VcuConfig)
    gps: GpsSimConfig = field(default_factory=GpsSimConfig)
    status_period_s: float = 1.0  # [process] nav_status_period_s: NAV_Status this often


def laser_models(cfg: FrameConfig, devices: Devices) -> dict[str, LaserModel]:
    """Each scanner of ``cfg`` with its device's range."""
    out = {}
    for name, scanner in cfg.scanners.items():
        dev = devices.lasers[name]
        rng = LMS2XX_RANGE_M if isinstance(dev, Lms2xxConfig) else COLA_RANGE_M
        out[name] = LaserModel(scanner.mount, rng)
    return out


@dataclass
class _Laser:
    """One simulated scanner and the host's framer/decoder for it."""

    name: str
    kind: str  # lms2xx / cola
    period_s: float
    latency_s: float
    next_s: float
    encode: Callable[[float], bytes]
    decode: Callable[[bytes, float], list[Scan]]


class FastRun:
    """One run of a scenario with a seed; :meth:`run` steps it to the end and returns the log.
    ``on_frame(record, entry)`` is called after every frame (pictures, tests)."""

    def __init__(
        self,
        scenario: Scenario,
        cfg: FrameConfig,
        devices: Devices,
        seed: int | None = None,
        *,
        on_frame: Callable[[FrameRecord, FrameEntry], None] | None = None,
        timer: Callable[[], float] = time.perf_counter,
        recording: Recording | None = None,
    ) -> None:
        self.scenario = scenario
        self.cfg = cfg
        self.devices = devices
        self.seed = scenario.spec.seed if seed is None else seed
        self.on_frame = on_frame
        self.timer = timer
        self.recording = recording
        vcu_cfg = devices.vcu
        self.world = World(scenario, laser_models(cfg, devices), cfg.vehicle, vcu_cfg.wheelbase_m)
        self.route = scenario.local_route(cfg)
        self.nav_to_world = FrameMap(self.route.frame, self.world.frame)
        self.state = new_state(cfg, self.route)
        self.codec = CanCodec(devices.can.dbc or None)
        self.vcu = VcuSimState(vehicle=self.world.initial_vehicle(), drive_mode=vcu_cfg.drive_mode)
        can = devices.can
        # the acceptance of VCU_State as augv run's (augv.core.inputs): E2E, DBC, command echo
        self.vcu_input = VcuStateInput(
            self.codec, can.state_data_id, can.e2e_params(), can.state_timeout_ms / 1000.0,
            echo_latency_s=can.echo_latency_ms / 1000.0,
        )
        self.receiver = self.vcu_input.receiver
        self.inbox: list[tuple[int, bytes]] = []
        self.counter = e2e.COUNTER_MODULO - 1
        self.status_counter = e2e.COUNTER_MODULO - 1  # NAV_Status's own, as augv run's
        self.next_status_s: float | None = None  # the first frame sends the first one
        self.statuses_sent = 0
        self.latest_fix: GpsFix | None = None  # the newest fix decoded, valid or not
        self.gps = GpsSimulator(self.world.gps_track, devices.gps, self.seed)
        self.nmea = stream_decoder("nmea")
        self.lasers = [self._laser(name, dev) for name, dev in sorted(devices.lasers.items())
                       if name in cfg.scanners]
        self.pending: dict[str, list[Scan]] = {las.name: [] for las in self.lasers}
        # bytes on their way: (receive time, bytes) per laser; (receive time, bytes, epoch) GPS
        self.pending_bytes: dict[str, list[tuple[float, bytes]]] = {
            las.name: [] for las in self.lasers}
        self.pending_gps: list[tuple[float, bytes, float, Pose]] = []
        self._now = 0.0  # the tick being run
        self.fixes: list[GpsFix] = []
        # the frame's inputs assembled as augv run assembles them: what is received by a tick
        # goes in, the snapshot comes out (the newest VCU_State accepted by vcu_input)
        self.inputs = InputAssembler([las.name for las in self.lasers], self.vcu_input)
        self.log = RunLog(scenario.name, self.seed, scenario.route_xy(), self.route.length_m(),
                          self.route.count)
        self.judge = Judge.for_run(self.world, scenario, cfg, vcu_cfg.limits())

    # --- the devices -------------------------------------------------------------------------

    def _laser(self, name: str, dev: Lms2xxConfig | ColaConfig) -> _Laser:
        world = self.world
        when = [0.0]  # the measurement time of the scan being encoded

        def ranges(angles: np.ndarray) -> np.ndarray:
            return world.ranges(name, angles, when[0])

        # the host decodes as the device's driver does: its family's stream decoder, in a
        # session that streams from the start (no set-up in the fast mode), the LMS2xx set to
        # its measuring mode rather than configured through its bytes
        stream = stream_decoder(dev.family, measuring_mode=LMS2XX_MODE)
        stream.session("open", "1")
        stream.session("state", "streaming")
        if isinstance(dev, Lms2xxConfig):
            unit = L.Unit.MM if dev.unit == "mm" else L.Unit.CM
            sim = Lms2xxSim(ranges_fn=ranges, unit=unit, measuring_mode=LMS2XX_MODE,
                            variant=(dev.angle_deg, dev.resolution_cdeg))

            def encode_l(t: float) -> bytes:
                when[0] = t
                return sim.scan_telegram()

            n = dev.angle_deg * 100 // dev.resolution_cdeg + 1
            line_s = (2 * n + 10) * 10 / dev.baudrate  # the telegram's time on the line
            return _Laser(name, "lms2xx", 1 / LMS2XX_HZ, line_s, PHASE_S["lms2xx"], encode_l,
                          stream.messages)

        layout = ScanLayout()
        counters = {"telegram": 0, "scan": 0, "us": 1_000_000}
        encode = dev.dialect.scandata
        angles = layout.angles_rad()
        time_block = (1970, 1, 1, 0, 0, 0, 0) if dev.time_block else None  # a clock never set

        def encode_c(t: float) -> bytes:
            when[0] = t
            r = ranges(angles)
            # remission as the simulated device gives it: weaker with range, 0 for no return
            rssi = np.where(np.isfinite(r), 200.0 - np.clip(r, 0.0, 100.0), 0.0) \
                if dev.remission else None
            counters["us"] = 1_000_000 + round(t * 1e6)
            data = encode(layout, r, counters["telegram"], counters["scan"], counters["us"],
                          counters["us"] + 1200, rssi, time_block, dev.name)
            counters["telegram"] += 1
            counters["scan"] += 1
            return data

        return _Laser(name, "cola", 1 / COLA_HZ, COLA_LATENCY_S, PHASE_S["cola"], encode_c,
                      stream.messages)

    def _gps_epoch(self, t: float) -> None:
        e = self.world.reported_epoch(self.gps.step(t))
        # the truth as the epoch is taken, for the fixes its bytes will give
        self.pending_gps.append((whole_ns(t + GPS_LATENCY_S), self.gps.nmea(e), t,
                                 self.world.pose_at(t)))

    def _receive_gps(self, now: float) -> None:
        """Decode the GPS bytes received by ``now`` (each fix is compared with the truth at
        the epoch its bytes belong to)."""
        while self.pending_gps and self.pending_gps[0][0] <= now:
            host, data, t, truth = self.pending_gps.pop(0)
            if self.recording is not None:
                self.recording.chunk("gps", host, data)
            self._gps_fixes(data, host, t, truth)

    def _gps_fixes(self, data: bytes, host: float, t: float, truth: Pose) -> None:
        for fix in self.nmea.messages(data, host):
            self.fixes.append(fix)
            self.latest_fix = fix
            if self.recording is not None:
                self.recording.fix(fix)
            if fix.valid and fix.lat is not None and fix.lon is not None:
                x, y, _ = self.world.frame.to_enu(fix.lat, fix.lon)
                err = math.hypot(float(x) - truth.x_m, float(y) - truth.y_m)
                self.log.fixes.append((t, float(x), float(y), err))

    def _vcu_due(self, t: float, estop: bool) -> bool:
        """Would the VCU's tick at ``t`` do more than integrate the plant? A received frame, a
        report due, an e-stop change or a command timeout. Between such ticks a step only
        integrates, in the same 5 ms sub-steps whether it is called every tick or once."""
        v = self.vcu
        if self.inbox or estop != v.estop or v.time_s is None:
            return True
        if t >= self.judge.check_by_s - 1e-9:  # the body may reach something by now
            return True
        if v.next_report_s is not None and t >= v.next_report_s - 1e-6:
            return True
        timeout = self.devices.vcu.command_timeout_ms / 1000.0
        return v.supervision in ("TRACKING", "RESUMING") and (
            v.last_valid_s is None or t - v.last_valid_s > timeout
        )

    def _vcu_tick(self, t: float) -> bool:
        cond = self.world.events_at(t)
        if not self._vcu_due(t, cond.estop):
            return False
        if cond.estop and not self.vcu.estop:
            self.vcu = press_estop(self.vcu)
        elif not cond.estop and self.vcu.estop:
            self.vcu = release_estop(self.vcu)
        inbox, self.inbox = self.inbox, []
        self.vcu, out = vcu_step(self.devices.vcu, self.devices.can, self.codec, self.vcu, t,
                                 inbox)
        self.world.apply_vehicle(self.vcu.vehicle, t)
        if cond.vcu_silent:
            return True
        rx = whole_ns(t)
        for frame_id, data in out:
            if self.recording is not None:
                self.recording.can_frame(rx, frame_id, data, "rx")
            self.vcu_input.on_frame(frame_id, False, data, rx)
        return True

    def _send(self, command: Command) -> Command:
        """NAV_Command on the bus as ``augv run`` sends it (:func:`command_frame`)."""
        counter = e2e.next_counter(self.counter)
        command, data = command_frame(self.codec, command, counter=counter,
                                      data_id=self.devices.can.command_data_id)
        self.counter = counter
        self.inbox.append((self.codec.frame_id(COMMAND), data))
        self.vcu_input.on_sent(self.codec.frame_id(COMMAND), data, whole_ns(self._now))
        if self.recording is not None:
            self.recording.can_frame(whole_ns(self._now), self.codec.frame_id(COMMAND), data,
                                     "tx")
        return command

    def _send_status(self, record: FrameRecord) -> None:
        """NAV_Status as ``augv run`` sends it after a frame's command, every
        ``status_period_s`` from the first frame (:func:`status_signals`, :func:`status_frame`):
        the frame's input health, the newest fix's quality, no overruns (simulated time has
        none), the VCU_States refused. The VCU does not listen to it (it takes NAV_Command
        only, as augv sim-vcu's receive filter does), so it goes to the recording alone."""
        signals = status_signals(record.inputs, self.latest_fix, overruns=0,
                                 can_rejects=self.vcu_input.rejected())
        counter = e2e.next_counter(self.status_counter)
        try:
            data = status_frame(self.codec, signals, counter=counter,
                                data_id=self.devices.can.data_ids()[STATUS])
        except EncodeError as exc:  # as augv run: logged, nothing sent, the counter unmoved
            log.error("status_not_encodable", error=str(exc))
            return
        self.status_counter = counter
        self.statuses_sent += 1
        if self.recording is not None:
            self.recording.can_frame(whole_ns(self._now), self.codec.frame_id(STATUS), data,
                                     "tx")

    # --- the loop ----------------------------------------------------------------------------

    def _frame(self, t: float, index: int) -> FrameRecord:
        cond = self.world.events_at(t)
        self._now = t
        for las in self.lasers:  # the bytes received by now reach the decoder
            chunks = self.pending_bytes[las.name]
            while chunks and chunks[0][0] <= t:
                host, data = chunks.pop(0)
                if self.recording is not None:
                    self.recording.chunk(f"lasers.{las.name}", host, data)
                got = las.decode(data, host)
                self.pending[las.name].extend(got)
                if self.recording is not None:
                    for scan in got:
                        self.recording.scan(las.name, scan)
        self._receive_gps(t)
        for name, buf in self.pending.items():
            for scan in buf:
                if scan.host_time <= t:
                    self.inputs.on_scan(name, scan)
            self.pending[name] = [s for s in buf if s.host_time > t]
        while self.fixes and self.fixes[0].host_time <= t:
            self.inputs.on_fix(self.fixes.pop(0))
        faults = {f"lasers.{n}": "driver reports a fault (scenario event)"
                  for n in sorted(cond.lasers_faulted)}
        inputs = self.inputs.snapshot(t, faults)
        t0 = self.timer()
        stepped, self.state, record = step(inputs, self.state, self.cfg)
        step_s = self.timer() - t0
        command = self._send(stepped)
        if self.recording is not None:
            self.recording.frame(index, inputs, record, stepped, command, tick_s=t,
                                 overrun=False, compute_s=step_s)
        if self.next_status_s is None or t >= self.next_status_s - 1e-9:
            self._send_status(record)
            self.next_status_s = (t if self.next_status_s is None else self.next_status_s) \
                + self.devices.status_period_s
        self._record(t, index, command, record, step_s)
        return record

    def _record(self, t: float, index: int, command: Command, record: FrameRecord,
                step_s: float) -> None:
        p = self.world.pose_at(t)
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)

        def to_world(xy: np.ndarray) -> np.ndarray:
            return np.stack([p.x_m + c * xy[:, 0] - s * xy[:, 1],
                             p.y_m + s * xy[:, 0] + c * xy[:, 1]], axis=1)

        grid = self.state.work.grid
        goal = None
        if record.goal is not None:
            g = to_world(np.array([grid.cell_centre(*record.goal)]))[0]
            goal = (float(g[0]), float(g[1]))
        path = None
        if index % PATH_EVERY == 0 and len(record.path):
            path = to_world(grid.cells_to_metres(record.path))
        est = (math.nan, math.nan, math.nan)
        pose = record.pose
        if pose is not None and pose.initialised:
            x, y = self.nav_to_world(pose.east_m, pose.north_m)
            est = (x, y, float(pose.position_sigma_m))
        wp = record.waypoint
        judge = self.judge
        entry = FrameEntry(
            t_s=t, x_m=p.x_m, y_m=p.y_m, yaw_rad=p.yaw_rad, speed_mps=p.speed_mps,
            odometer_m=judge.odometer_m, on_road=self.world.on_road(t),
            clearance_m=judge.take_clearance(), mode=command.mode,
            heading_deg=command.heading_deg, speed_cmd_mps=command.speed_mps,
            stop_reason=command.stop_reason, step_s=step_s, est_x_m=est[0], est_y_m=est[1],
            est_sigma_m=est[2], waypoint_index=wp.index if wp is not None else None,
            arrived=bool(wp is not None and wp.arrived), goal_xy=goal, path_xy=path,
            supervision=self.vcu.supervision, reached=judge.reached,
        )
        self.log.add(entry)
        if self.recording is not None:
            self.recording.truth(t, p)
        if self.on_frame is not None:
            self.on_frame(record, entry)

    def recorded_devices(self) -> dict[str, str]:
        """The devices whose bytes a recording gets, each with its protocol family."""
        return run_devices({las.name: self.devices.lasers[las.name].family for las in self.lasers},
                           bool(self.scenario.spec.roads))

    def run(self) -> RunLog:
        """Step to the end: a contact, the route's end reached and the vehicle at rest, stuck, or
        the scenario's time limit, as :class:`augv.world.judge.Judge` judges the truth (within
        one tick in that order)."""
        tick_s = self.devices.vcu.tick_ms / 1000.0
        per_frame = round(FRAME_PERIOD_S / tick_s)
        if abs(per_frame * tick_s - FRAME_PERIOD_S) > 1e-9:
            raise ValueError(f"[sim_vcu] tick_ms {self.devices.vcu.tick_ms} does not divide the "
                             f"frame period {FRAME_PERIOD_S} s")
        cam = self.scenario.spec.camera
        cam_period = 1.0 / cam.rate_hz
        next_cam = cam.latency_s  # the first image is exposed at t = 0
        gps_period = 1.0 / self.devices.gps.rate_hz
        next_gps = 0.0
        limit = self.scenario.spec.time_limit_s
        if self.recording is not None:
            # every device streams from the start: no set-up in the fast mode (the camera's
            # datagrams have no session)
            for device, family in self.recorded_devices().items():
                if family == "roads":
                    continue
                self.recording.event(device, 0.0, "open", "1")
                self.recording.event(device, 0.0, "state", "streaming")
        k = 0
        index = 0
        judge = self.judge
        while True:
            k += 1
            t = k * tick_s
            if self._vcu_tick(t) and judge.tick(t):
                return self._end_at_contact(t)
            cond = self.world.events_at(t)
            for las in self.lasers:
                while las.next_s <= t + 1e-12:
                    tm = las.next_s
                    las.next_s = tm + las.period_s
                    if las.name in cond.lasers_cut:
                        continue
                    data = las.encode(tm)
                    self.pending_bytes[las.name].append((whole_ns(tm + las.latency_s), data))
            while next_gps <= t + 1e-12:
                self._gps_epoch(next_gps)
                next_gps += gps_period
            while next_cam <= t + 1e-12:
                data = self.world.road_datagram(next_cam)
                if data is not None:
                    rx = whole_ns(next_cam)
                    if self.recording is not None:
                        self.recording.chunk("roads", rx, data)
                    got = parse_road_centroids(data, rx)
                    if isinstance(got, RoadCentroids):
                        self.inputs.on_roads(got)
                next_cam += cam_period
            if k % per_frame:
                continue
            index += 1
            self._frame(t, index)
            ended = judge.frame(self.log.frames[-1])
            if not ended and t >= limit - 1e-9:
                ended = "time_limit"
            if ended:
                return self._end(ended)

    def _end_at_contact(self, t: float) -> RunLog:
        """The footprint met something at ``t``: the run ends there, the body where it met."""
        contact = self.judge.contact
        assert contact is not None
        if self.recording is not None:
            self.recording.truth(t, self.world.pose_at(t))
            self.recording.contact(contact)
        return self._end("collision")

    def _end(self, ended: str) -> RunLog:
        self.log.ended = ended
        self.log.verdict = self.judge.verdict()
        return self.log
