"""The vehicle process, ``augv run``: devices, the 100 ms frame loop, the bus, the status socket.

One asyncio event loop runs everything:

- the **supervisor** (:mod:`augv.app.vehicle.supervisor`) runs one task per device — the GPS, each
  laser scanner, the CAN bus — and one for the road-centroid datagram socket; a task that dies
  is logged and restarted while the others go on;
- the **frame loop** wakes on absolute deadlines (:mod:`augv.app.vehicle.clock`), takes a snapshot
  of the newest input of each kind, calls the pure frame step (:func:`augv.core.frame.step`), puts
  the protected ``NAV_Command`` on the bus — there is no other sender of it, so its alive
  counter advances only here and a stuck loop looks dead on the bus — then feeds the systemd
  watchdog and publishes the frame on the status socket, which never makes it wait;
- every second a ``NAV_Status`` with each input's health.

The snapshot is the pure :class:`augv.core.inputs.InputAssembler`, fed by the drivers' callbacks:
the piece a replay runs too. With a recorder (``augv run --record``, ``--foxglove``:
:mod:`augv.app.recording.recorder`) every device's bytes, the bus frames, the decoded scans and
fixes and every frame go to it; it never makes the loop wait.

Safety: a frame that raises sends STOP with ``INTERNAL_ERROR`` (and starts from a fresh state);
so does the frame after one whose work after the send failed (the recorder, the status socket,
``NAV_Status``: each guarded, counted, logged, never the end of the process); a frame whose
computation overran its budget sends STOP with ``OVERRUN`` instead of its late command, and so
does a frame that woke later than ``[process] late_fraction`` of the period or after deadlines
that passed with no frame (its STOP goes out at once, before the step's work; it says
``STARTUP`` while the vehicle has not started yet); while a frame with
one of NAV's IDs that this process did not send was seen within ``[can] conflict_hold_s``, STOP
with ``BUS_CONFLICT``; the step itself stops the vehicle on stale inputs. Until the first frame in
which every input was seen, STOP frames say ``STARTUP``. Every catchable signal whose default is
to end the process (:data:`TERMINATING_SIGNALS`: SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGUSR1,
SIGUSR2, ...): a STOP with ``SHUTDOWN`` is the first thing sent, then ``STOPPING=1``, the devices
are closed, exit 0; during the warm-up (the bus not yet open) the signal ends it where it is:
``STOPPING=1``, exit 0. ``NAV_Diag`` carries the process's own fault counters (late frames,
skipped deadlines, internal errors, bus conflicts) every status period and in any frame in which
one moved; the ``FRAME`` on the status socket carries them as ``faults``.

Start-up: every Numba kernel is compiled or loaded from its cache and run once by frames on
synthetic inputs; then ``gc.collect(); gc.freeze()`` (a full collection of a large heap inside a
frame takes tens of milliseconds; frozen, the start-up objects are never scanned again); then
``SCHED_FIFO`` and ``mlockall`` where the process is allowed them (a logged note where not);
then ``READY=1``. The status socket listens before the warm-up, so a second process given
the same socket path is refused at once (the instance lock of :mod:`augv.app.vehicle.lock`,
taken by ``augv run`` before anything else, refuses one on the same bus).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import gc
import os
import signal
import time
from collections import Counter
from collections.abc import Callable, Mapping

from augv.app.config import AugvConfig
from augv.app.recording.recorder import RunRecorder
from augv.app.vehicle.clock import FrameClock, Tick, Window
from augv.app.vehicle.notify import Notifier
from augv.app.vehicle.status.codec import frame_message, map_message
from augv.app.vehicle.status.gpsd import receiver_device
from augv.app.vehicle.status.server import StatusServer
from augv.app.vehicle.supervisor import Supervisor
from augv.core.errors import EncodeError
from augv.core.frame import (
    Command,
    FrameConfig,
    FrameInputs,
    FrameRecord,
    FrameState,
    StopReason,
    command_frame,
    new_state,
    status_signals,
    step,
    stop_command,
    warm_up,
)
from augv.core.inputs import InputAssembler
from augv.core.log import get_logger
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.route import LocalRoute
from drivers.cola import ColaDriver
from drivers.gps import GpsDriver
from drivers.lifecycle import Device
from drivers.lms2xx import Lms2xxConfig, Lms2xxDriver
from drivers.roads import RoadsConfig, RoadsDriver
from drivers.vehicle_link import VehicleLink

log = get_logger(__name__)

#: the catchable signals whose default action ends the process: each ends in STOP SHUTDOWN
TERMINATING_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in (
        "SIGTERM", "SIGINT", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2", "SIGALRM",
        "SIGVTALRM", "SIGPROF", "SIGIO", "SIGPWR", "SIGXCPU",
    ) if hasattr(signal, name)
)


def _try_realtime(priority: int, lock_memory: bool) -> dict[str, object]:
    """SCHED_FIFO at ``priority`` and mlockall, where the process is allowed them."""
    out: dict[str, object] = {}
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            out["sched_fifo"] = priority
            log.info("realtime_scheduling", policy="SCHED_FIFO", priority=priority)
        except (PermissionError, OSError) as exc:
            out["sched_fifo"] = None
            log.info("realtime_unavailable", policy="SCHED_FIFO", priority=priority,
                     why=exc.strerror or str(exc),
                     note="runs with normal scheduling (LimitRTPRIO or CAP_SYS_NICE allows it)")
    if lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        mcl_current, mcl_future, mcl_onfault = 1, 2, 4
        # MCL_ONFAULT (Linux 4.4): lock each page once it is used rather than faulting in every
        # mapping now (Numba's and LLVM's libraries map hundreds of MB that are never touched)
        if libc.mlockall(mcl_current | mcl_future | mcl_onfault) == 0 or libc.mlockall(
            mcl_current | mcl_future
        ) == 0:
            out["mlockall"] = True
            log.info("memory_locked")
        else:
            err = ctypes.get_errno()
            out["mlockall"] = False
            log.info("memory_lock_unavailable", why=os.strerror(err),
                     note="pages may be swapped out (LimitMEMLOCK=infinity allows it)")
    return out


def frame_timings(
    compute: Window, lateness: Window | None, *, overruns: int, skipped: int, frames: int,
    late: int = 0,
) -> dict[str, object]:
    """The ``timings`` of a published ``FRAME`` (docs/status.md): compute time and wake lateness
    in milliseconds, overruns, skipped deadlines, late frames, frames."""
    return {
        "compute_ms": compute.summary(1000.0),
        "lateness_ms": lateness.summary(1000.0) if lateness is not None else None,
        "overruns": overruns,
        "skipped": skipped,
        "late": late,
        "frames": frames,
    }


def frame_faults(
    *, bus_conflict: bool, bus_conflicts: int, late_frames: int, skipped_deadlines: int,
    internal_errors: int, by_place: Mapping[str, int] | None = None,
    recording: Mapping[str, object] | None = None,
) -> dict[str, object]:
    """The ``faults`` of a published ``FRAME`` (docs/status.md): the process's own."""
    return {
        "bus_conflict": bus_conflict,
        "bus_conflicts": bus_conflicts,
        "late_frames": late_frames,
        "skipped_deadlines": skipped_deadlines,
        "internal_errors": internal_errors,
        "internal_errors_by_place": dict(by_place or {}),
        "recording": dict(recording) if recording is not None else None,
    }


class WarmUpInterrupted(BaseException):
    """SIGTERM or SIGINT during the warm-up. A BaseException, as KeyboardInterrupt is: the
    compiler's own ``except Exception`` must not swallow it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signal_name = signal.Signals(signum).name


class Process:
    """``augv run``: see the module docstring. :meth:`run` until a terminating signal
    (:data:`TERMINATING_SIGNALS`) or ``stop()``."""

    def __init__(
        self,
        cfg: AugvConfig,
        route: LocalRoute | None,
        *,
        notifier: Notifier | None = None,
        status: StatusServer | None = None,
        clock: Callable[[], float] = time.monotonic,
        recorder: RunRecorder | None = None,
    ) -> None:
        self.cfg = cfg
        self.route = route
        self.frame_cfg: FrameConfig = cfg.nav
        self.clock = clock
        self.notifier = notifier or Notifier()
        self.status = status
        self.recorder = recorder
        self.supervisor = Supervisor()
        self.link = VehicleLink(cfg.can)
        # every scan since the last frame by scanner (the fusion takes them all), the newest
        # fix, the newest accepted VCU_State: the pure assembly a replay runs too
        self.inputs = InputAssembler(cfg.lasers, self.link.vcu)
        self.gps = GpsDriver(cfg.gps, on_message=self._on_fix)
        self.lasers: dict[str, Device[Scan]] = {}
        for name, laser in sorted(cfg.lasers.items()):
            dev = laser.device
            on_scan = self._scan_handler(name)
            if isinstance(dev, Lms2xxConfig):
                self.lasers[name] = Lms2xxDriver(dev, on_message=on_scan)
            else:
                self.lasers[name] = ColaDriver(dev, on_message=on_scan)
        proc = cfg.process
        self.roads: RoadsDriver | None = None
        if proc.road_port > 0:
            self.roads = RoadsDriver(RoadsConfig(proc.road_host, proc.road_port),
                                     on_message=self.inputs.on_roads, clock=clock)
        if recorder is not None:
            self.gps.tap = recorder.device_tap("gps")
            for name, laser_dev in self.lasers.items():
                laser_dev.tap = recorder.device_tap(f"lasers.{name}")
            self.link.session.frame_tap = recorder.can_tap(cfg.can.channel)
            if self.roads is not None:
                self.roads.tap = recorder.device_tap("roads")
        self.state: FrameState = new_state(self.frame_cfg, route)
        self.compute = Window()
        self.frames = 0
        self.overruns = 0  # frames whose computation overran the budget
        self.late_frames = 0  # frames that woke late, or after skipped deadlines
        self.skipped = 0  # deadlines that passed with no frame
        self.internal_errors = 0
        self.failures: Counter[str] = Counter()  # internal errors by where they happened
        self._failed_after_send = False  # the next frame stops: INTERNAL_ERROR
        self.last_record: FrameRecord | None = None
        self.last_command: Command | None = None
        self.realtime: dict[str, object] = {}
        self.stop_signal: str | None = None
        self._started = False  # a step has said something else than STARTUP
        self._stop = asyncio.Event()
        self._diag_sent: tuple[int, ...] | None = None  # NAV_Diag's counters when last sent
        self._diag_late_s = 0.0  # the latest wake since the last NAV_Diag

    # --- inputs ------------------------------------------------------------------------------

    def _scan_handler(self, name: str) -> Callable[[Scan], None]:
        inputs, rec = self.inputs, self.recorder
        if rec is None:
            return lambda scan: inputs.on_scan(name, scan)

        def on_scan(scan: Scan) -> None:
            inputs.on_scan(name, scan)
            rec.scan(name, scan)

        return on_scan

    def _on_fix(self, fix: GpsFix) -> None:
        self.inputs.on_fix(fix)
        if self.recorder is not None:
            self.recorder.fix(fix)

    def snapshot(self, now: float) -> FrameInputs:
        faults = {f"lasers.{n}": str(d.health.detail["fault"])
                  for n, d in self.lasers.items() if d.health.detail.get("fault")}
        snap = self.inputs.snapshot(now, faults)
        self.link.latest_state(now)  # the verdict counts into the link's health record
        return snap

    # --- the bus -----------------------------------------------------------------------------

    def send(self, command: Command) -> bool:
        """Put ``command`` on the bus now (a value the DBC does not allow is an internal error:
        ``STOP INTERNAL_ERROR`` goes out instead, see :func:`augv.core.frame.command_frame`)."""
        sent, ok = self.link.send_command(command)
        if sent is not command:
            self._internal_error("command")
            log.error("command_not_encodable", command=repr(command))
        self.last_command = sent
        return ok

    def _internal_error(self, where: str) -> None:
        self.internal_errors += 1
        self.failures[where] += 1

    def send_status(self, record: FrameRecord | None) -> None:
        """``NAV_Status``: each input's health, the fix quality, overruns, rejected states
        (:func:`augv.core.frame.status_signals`, as the fast simulation sends it)."""
        signals = status_signals(record.inputs if record is not None else {}, self.gps.latest,
                                 overruns=self.overruns, can_rejects=self.link.rejected_states())
        try:
            self.link.send_status(signals)
        except EncodeError as exc:
            log.error("status_not_encodable", error=str(exc))

    def diag_counters(self) -> tuple[int, ...]:
        """NAV_Diag's counters: late frames, skipped deadlines, internal errors, bus
        conflicts."""
        return (self.late_frames, self.skipped, self.internal_errors, self.link.conflicts)

    def send_diag(self, now: float) -> None:
        """``NAV_Diag``: the process's own faults (docs/can.md)."""
        late, skipped, errors, conflicts = counters = self.diag_counters()
        try:
            self.link.send_diag({
                "BusConflict": "ACTIVE" if self.link.conflict_active(now) else "CLEAR",
                "LateFrames": late, "SkippedDeadlines": skipped, "InternalErrors": errors,
                "BusConflicts": conflicts, "MaxLateness": self._diag_late_s * 1000.0,
            })
        except EncodeError as exc:
            log.error("diag_not_encodable", error=str(exc))
        self._diag_sent = counters
        self._diag_late_s = 0.0

    def faults(self, now: float) -> dict[str, object]:
        """The ``faults`` of a published ``FRAME`` (docs/status.md)."""
        rec = self.recorder
        return frame_faults(
            bus_conflict=self.link.conflict_active(now), bus_conflicts=self.link.conflicts,
            late_frames=self.late_frames, skipped_deadlines=self.skipped,
            internal_errors=self.internal_errors, by_place=self.failures,
            recording=rec.state() if rec is not None else None,
        )

    # --- start-up ----------------------------------------------------------------------------

    def warm_up(self) -> None:
        """Every Numba kernel compiled or loaded from its cache and run once, the CAN codec
        once (:func:`augv.core.frame.warm_up`)."""
        warm_up(self.frame_cfg, self.route)
        command_frame(self.link.codec, stop_command(StopReason.STARTUP), counter=0, data_id=0)

    # --- the frame loop ----------------------------------------------------------------------

    async def _sleep(self, delay: float) -> None:
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(delay):
                await self._stop.wait()

    async def _frames(self) -> None:
        period = self.cfg.process.frame_period_s
        clock = FrameClock(period, clock=self.clock, sleep=self._sleep)
        self.frame_clock = clock
        self._next_status = self.clock()
        if self._stop.is_set():
            return  # stopped before the first frame: SHUTDOWN is the one command sent
        while True:
            tick = await clock.tick()
            if self._stop.is_set():
                return
            self._frame(tick)

    def _frame(self, tick: Tick) -> None:
        """One frame: the step, its command (or the STOP that replaces it) on the bus, then the
        work after the send, each piece guarded: nothing here ends the process."""
        proc = self.cfg.process
        t0 = time.perf_counter()
        self.skipped += tick.skipped
        # how long after the first deadline that got no frame this one woke
        behind_s = tick.lateness_s + tick.skipped * proc.frame_period_s
        self._diag_late_s = max(self._diag_late_s, behind_s)
        late = behind_s > proc.late_fraction * proc.frame_period_s
        heading = self.last_command.heading_deg if self.last_command is not None else 0.0
        if late:
            # the vehicle has waited long enough: its STOP goes out before the step's work;
            # before the vehicle has started it goes on saying STARTUP (counted all the same)
            self.late_frames += 1
            log.warning("frame_late", late_s=round(behind_s, 4), skipped=tick.skipped,
                        seq=tick.seq)
            reason = StopReason.OVERRUN if self._started else StopReason.STARTUP
            self._guarded("send", lambda: self.send(stop_command(reason, heading)))
        record: FrameRecord | None = None
        inputs: FrameInputs | None = None
        stepped: Command | None = None
        try:
            inputs = self.snapshot(tick.woke)
            stepped, self.state, record = step(
                inputs, self.state, self.frame_cfg, timer=time.perf_counter
            )
            command = stepped
            self._started = self._started or stepped.stop_reason is not StopReason.STARTUP
        except Exception as exc:  # a bug in the frame: stop, say so, and go on afresh
            self._internal_error("step")
            log.exception("frame_failed", error=repr(exc), seq=tick.seq)
            command = stop_command(StopReason.INTERNAL_ERROR, heading)
            self.state = new_state(self.frame_cfg, self.route)
        spent = time.perf_counter() - t0
        self.compute.add(spent)
        overrun = spent > proc.frame_budget_s
        if overrun:
            self.overruns += 1
            log.warning("frame_overrun", compute_s=round(spent, 4), budget_s=proc.frame_budget_s)
        if not late:
            command = self._override(command, overrun, tick.woke)
            self._guarded("send", lambda: self.send(command))
        self.notifier.watchdog()
        self.frames += 1
        if record is not None:
            self.last_record = record
        sent = self.last_command or command
        rec = self.recorder
        if rec is not None:
            self._guarded("recorder", lambda: rec.frame(
                self.frames, inputs, record, stepped, sent, tick_s=tick.woke,
                overrun=overrun or late, compute_s=spent))
        self._guarded("publish", lambda: self._publish(record, sent, tick.woke))
        now = tick.woke
        due = now >= self._next_status
        if due:
            self._next_status += proc.nav_status_period_s
            if self._next_status <= now:  # after a stall: the next one a period from now
                self._next_status = now + proc.nav_status_period_s
            self._guarded("status", lambda: self._status(record))
        if due or self.diag_counters() != self._diag_sent:
            self._guarded("diag", lambda: self.send_diag(now))

    def _status(self, record: FrameRecord | None) -> None:
        self.send_status(record)
        self.notifier.status(self.summary())

    def _override(self, command: Command, overrun: bool, now: float) -> Command:
        """The process's own reasons to stop, which replace the step's command: an internal
        error (in this frame, or after the last one's send), a bus conflict, an overrun."""
        if self._failed_after_send:
            self._failed_after_send = False
            return stop_command(StopReason.INTERNAL_ERROR, command.heading_deg)
        if command.stop_reason is StopReason.INTERNAL_ERROR:
            return command
        if self.link.conflict_active(now):
            return stop_command(StopReason.BUS_CONFLICT, command.heading_deg)
        if overrun:
            return stop_command(StopReason.OVERRUN, command.heading_deg)
        return command

    def _guarded(self, where: str, work: Callable[[], object]) -> None:
        """Run a piece of the frame's work after the step; a failure is an internal error,
        counted and logged, and the next frame's command is STOP INTERNAL_ERROR."""
        try:
            work()
        except Exception as exc:
            self._internal_error(where)
            self._failed_after_send = True
            # one event per place (frame_publish_failed, ...): each rate-limited on its own
            log.exception(f"frame_{where}_failed", error=repr(exc))

    def summary(self) -> str:
        c = self.last_command
        cmd = "no command" if c is None else (
            f"{c.mode} {c.stop_reason}" if c.mode == "STOP" else
            f"DRIVE {c.speed_mps:.1f} m/s {c.heading_deg:+.0f} deg"
        )
        return (f"frame {self.frames}: {cmd}; overruns {self.overruns}, late {self.late_frames}"
                f", internal errors {self.internal_errors}, bus conflicts {self.link.conflicts}")

    def _publish(self, record: FrameRecord | None, command: Command, woke: float) -> None:
        if self.status is None:
            return
        clock = getattr(self, "frame_clock", None)
        timings = frame_timings(self.compute, clock.lateness if clock else None,
                                overruns=self.overruns, skipped=self.skipped,
                                frames=self.frames, late=self.late_frames)
        now = record.time_s if record is not None else woke
        # the frame the pose is in: the route's, or the first fix's without a route
        estimator = self.state.estimator
        self.status.publish(frame_message(
            record, command, seq=self.frames, time_s=now, fix=self.gps.latest, timings=timings,
            local_frame=estimator.frame if estimator is not None else None,
            faults=self.faults(woke),
        ))
        if record is not None:
            self.status.set_map(map_message(record, self.state.work.grid))

    # --- the whole run -----------------------------------------------------------------------

    def stop(self, sig: signal.Signals | None = None) -> None:
        if sig is not None and self.stop_signal is None:
            self.stop_signal = sig.name
            log.info("signal_received", signal=sig.name)
        self._stop.set()

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        try:
            return await self._run(loop)
        finally:
            for sig in TERMINATING_SIGNALS:
                loop.remove_signal_handler(sig)  # none after a warm-up a signal ended

    async def _run(self, loop: asyncio.AbstractEventLoop) -> int:
        t_start = time.perf_counter()
        # The warm-up holds the event loop (a cold cache compiles for minutes on a busy
        # machine), so the loop's own handlers could not run before it ends: until they are in
        # place a stop signal ends the warm-up where it is (the first one; any later one, and one
        # after the warm-up, only asks the loop to stop). The bus is not open yet: there is
        # nobody to send the SHUTDOWN stop to. The handlers go in before the status socket
        # listens and raise only inside the warm-up's try: a signal in between is looked at
        # there (one that came while they were put in place ended the process with a traceback).
        warming = [False]

        def on_stop_signal(signum: int, _frame: object) -> None:
            # no logging here: the signal may have come in the middle of a log write
            if self.stop_signal is None:
                self.stop_signal = signal.Signals(signum).name
            self._stop.set()
            if warming[0]:
                warming[0] = False
                raise WarmUpInterrupted(signum)

        for sig in TERMINATING_SIGNALS:
            signal.signal(sig, on_stop_signal)
        if self.status is not None:
            # before the warm-up: a second process given this path is refused at once
            self.status.set_devices(receiver_device(self.cfg.gps.transport),
                                    self.cfg.process.frame_period_s)
            await self.status.start()
        try:
            log.info("warming_up")
            try:
                warming[0] = True
                if self.stop_signal is not None:  # it came before the warm-up began
                    warming[0] = False
                    raise WarmUpInterrupted(signal.Signals[self.stop_signal].value)
                self.warm_up()
                gc.collect()
                gc.freeze()
                warming[0] = False
                if self.stop_signal is not None:
                    # the raise was lost (inside a __del__ or a finaliser of the compiler's,
                    # Python only reports it): the stop is taken here, before READY, all the same
                    raise WarmUpInterrupted(signal.Signals[self.stop_signal].value)
            except (WarmUpInterrupted, Exception) as exc:
                # a stop raised inside Numba's compiler can leave it half done, and its clean-up
                # then raise an error of its own in the stop's place: after a stop signal that is
                # the stop too (the process is ending; nothing compiled is used again)
                if not isinstance(exc, WarmUpInterrupted) and self.stop_signal is None:
                    raise
                name = exc.signal_name if isinstance(exc, WarmUpInterrupted) else self.stop_signal
                # ignored from here on: one stop is enough, and a handler of Python's is put
                # back to the default action while the interpreter exits, where a second signal
                # (augv sim's SIGTERM after a Ctrl-C) would kill the process
                for sig in TERMINATING_SIGNALS:
                    signal.signal(sig, signal.SIG_IGN)
                self.notifier.stopping("shutting down during the warm-up")
                log.info("shutdown", during="warm_up", signal=name,
                         after_s=round(time.perf_counter() - t_start, 3), frames=0,
                         **({} if isinstance(exc, WarmUpInterrupted) else {"error": repr(exc)}))
                if self.recorder is not None:  # a valid recording without frames, no empty file
                    self.recorder.start()
                    await asyncio.to_thread(self.recorder.close)
                return 0
            for sig in TERMINATING_SIGNALS:
                loop.add_signal_handler(sig, self.stop, sig)
            if self.recorder is not None:
                # its threads (the writer, the live server's) start before SCHED_FIFO, so they
                # keep the normal policy: recording never competes with the frame loop
                self.recorder.start()
            self.realtime = _try_realtime(self.cfg.process.realtime_priority,
                                          self.cfg.process.lock_memory)
            self.supervisor.add("gps", self.gps.run)
            for name, dev in self.lasers.items():
                self.supervisor.add(f"lasers.{name}", dev.run)
            self.supervisor.add("can", self.link.session.run)
            if self.roads is not None:
                self.supervisor.add("roads", self.roads.run)
            self.supervisor.start()
            ready_s = time.perf_counter() - t_start
            log.info("ready", after_s=round(ready_s, 3), **self.realtime)
            self.notifier.ready(f"ready after {ready_s:.2f} s: warming up inputs")
            try:
                await self._frames()
            finally:
                # the first thing on the way out: the vehicle is told to stop, and why
                self._guarded("send", lambda: self.send(stop_command(StopReason.SHUTDOWN)))
                self.notifier.stopping("shutting down: STOP sent")
                log.info("shutdown", frames=self.frames, overruns=self.overruns,
                         late_frames=self.late_frames, internal_errors=self.internal_errors,
                         bus_conflicts=self.link.conflicts, signal=self.stop_signal)
                await self.supervisor.stop()
                await self.link.session.stop()
                if self.recorder is not None:
                    # what is still queued is written, and the file finished (off the loop)
                    await asyncio.to_thread(self.recorder.close)
        finally:
            if self.status is not None:
                await self.status.close()
        return 0
