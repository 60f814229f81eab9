"""The run recorder: what the process hears and decides, off the frame path, into its sinks.

The process attaches one :class:`RunRecorder`'s taps to its devices (each byte driver's
:class:`~drivers.lifecycle.Tap`, the bus session's :class:`~drivers.can_bus.FrameTap`, the road
datagrams) and hands it every decoded scan and fix and every frame. Each of those calls only
appends a tuple to a bounded queue, tagged with the next number of one run-wide sequence: the
event loop runs one thing at a time, so that number is the exact order in which the process
heard and did things, and a replay (:mod:`augv.app.recording.replay`) follows it rather than
the clocks. A full queue drops the item and counts it by kind (``drops``): the frame loop never
waits for the recorder.

A writer thread builds the messages (:mod:`augv.app.recording.channels`: protobuf for the Foxglove
schemas, JSON for the rest) and writes them to every sink: the MCAP file
(:class:`McapSink`, zstd-compressed chunks with their index, the run's metadata and the
configuration, route and DBC as attachments) and the live Foxglove server
(:class:`augv.app.recording.live.LiveSink`). The thread gives the interpreter back at least every
0.3 ms (``YIELD_S``), so the loop thread waits at most that and one item's encoding for it (never a
chunk's compression, which zstd does without holding it); it counts its own CPU time by kind of
item, written with the drops into the ``recorder`` metadata record at the end.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import itertools
import os
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Protocol

import can
import tomli_w
from mcap.writer import CompressionType, Writer

from augv import __version__
from augv.app.config import AugvConfig
from augv.app.recording import channels as rc
from augv.app.recording.truth import TruthFeed
from augv.core.config import spec
from augv.core.costmap import cell_classes
from augv.core.families import run_devices
from augv.core.frame import Command, FrameInputs, FrameRecord
from augv.core.grid import Grid
from augv.core.inputs import digest
from augv.core.log import get_logger
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.timestamps import to_ns
from augv.world.runlog import Contact
from augv.world.world import Pose
from drivers.recording import raw_topic, session_topic

log = get_logger(__name__)

PROFILE = ""  # no ROS profile: the channels name their own encodings
YIELD_S = 0.0003  # the writer thread holds the interpreter at most this long before yielding
LIBRARY = f"augv {__version__}"


@dataclass(frozen=True)
class RecorderOptions:
    """How a run is recorded (``augv run --record``)."""

    queue_items: int = field(
        default=4096,
        metadata=spec(min=16, max=1_000_000, doc="items held for the writer thread; more drop"),
    )
    chunk_bytes: int = field(
        default=1 << 20, metadata=spec(min=4096, max=1 << 28, doc="MCAP chunk size before zstd")
    )
    compression: str = field(default="zstd", metadata=spec(choices=("zstd", "lz4", "none")))
    mounts_period_s: float = field(
        default=1.0,
        metadata=spec(min=0.1, max=3600.0, doc="scanner mounts are published this often"),
    )


def _name_thread(name: bytes) -> None:
    """The OS name of the calling thread (``top -H``, ``/proc/<pid>/task/<tid>/comm``)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, ctypes.c_char_p(name[:15]), 0, 0, 0)  # PR_SET_NAME


# (topic, log time, sequence, data[, publish time]): the log time is when the process had it
# (for a device's bytes, a scan, a fix: when it was received; for a frame: its tick), the publish
# time the message's own where that differs (a CAN frame's receive time)
Message = tuple[str, int, int, bytes] | tuple[str, int, int, bytes, int]


class Sink(Protocol):
    """Where the writer thread puts messages: the MCAP file, the live server. ``publish_ns``
    is the message's own time where it is not its log time ``log_ns``."""

    def open(self, channels: Mapping[str, rc.ChannelSpec]) -> None: ...

    def write(self, topic: str, log_ns: int, seq: int, data: bytes,
              publish_ns: int | None = None) -> None: ...

    def close(self, summary: Mapping[str, str]) -> None: ...


@dataclass(frozen=True)
class Attachment:
    name: str
    media_type: str
    data: bytes


class McapSink:
    """An MCAP file written with the ``mcap`` package: chunked, compressed, indexed, with the
    run's metadata records and attachments; at close a ``recorder`` metadata record with the
    counts of messages written and items dropped."""

    def __init__(
        self,
        path: str | Path | BinaryIO,
        *,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Sequence[Attachment] = (),
        options: RecorderOptions | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        close_file: bool = False,
    ) -> None:
        # a path is opened and closed here; a file object is the caller's unless close_file
        opts = options or RecorderOptions()
        if isinstance(path, str | Path):
            self.path: Path | None = Path(path)
            self._fh: BinaryIO = self.path.open("wb")
            self._owns = True
        else:
            self.path, self._fh, self._owns = None, path, close_file
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE}
        self.writer = Writer(self._fh, chunk_size=opts.chunk_bytes,
                             compression=kinds[opts.compression])
        self._metadata = {k: dict(v) for k, v in (metadata or {}).items()}
        self._attachments = list(attachments)
        self._clock_ns = clock_ns
        self._ids: dict[str, int] = {}
        self.messages = 0

    def open(self, channels: Mapping[str, rc.ChannelSpec]) -> None:
        w = self.writer
        w.start(profile=PROFILE, library=LIBRARY)
        for name, data in self._metadata.items():
            w.add_metadata(name, data)
        now = self._clock_ns()
        for a in self._attachments:
            w.add_attachment(create_time=now, log_time=now, name=a.name, media_type=a.media_type,
                             data=a.data)
        schemas: dict[tuple[str, str, bytes], int] = {}
        for topic, s in channels.items():
            schema_id = 0
            if s.schema_name:
                key = (s.schema_name, s.schema_encoding, s.schema_data)
                if key not in schemas:
                    schemas[key] = w.register_schema(s.schema_name, s.schema_encoding,
                                                     s.schema_data)
                schema_id = schemas[key]
            self._ids[topic] = w.register_channel(topic, s.message_encoding, schema_id,
                                                  dict(s.metadata))

    def write(self, topic: str, log_ns: int, seq: int, data: bytes,
              publish_ns: int | None = None) -> None:
        self.writer.add_message(self._ids[topic], log_time=log_ns, data=data,
                                publish_time=log_ns if publish_ns is None else publish_ns,
                                sequence=seq & 0xFFFFFFFF)
        self.messages += 1

    def close(self, summary: Mapping[str, str]) -> None:
        self.writer.add_metadata("recorder", dict(summary))
        self.writer.finish()
        if self._owns:
            self._fh.close()
        else:
            self._fh.flush()


class _DeviceTap:
    """A byte device's :class:`~drivers.lifecycle.Tap` into the recorder."""

    __slots__ = ("device", "rec")

    def __init__(self, rec: RunRecorder, device: str) -> None:
        self.rec, self.device = rec, device

    def chunk(self, t: float, data: bytes) -> None:
        self.rec.chunk(self.device, t, data)

    def event(self, t: float, kind: str, value: str) -> None:
        self.rec.event(self.device, t, kind, value)


class _CanTap:
    __slots__ = ("channel", "rec")

    def __init__(self, rec: RunRecorder, channel: str) -> None:
        self.rec, self.channel = rec, channel

    def frame(self, t: float, msg: can.Message, direction: str, heard_s: float) -> None:
        self.rec.can_frame(t, msg.arbitration_id, bytes(msg.data), direction, self.channel,
                           msg.is_extended_id, msg.is_error_frame, heard_s=heard_s)


class RunRecorder:
    """See the module docstring. ``devices`` maps each device (``gps``, ``lasers.<name>``,
    ``roads``) to the protocol family of its bytes. :meth:`start` before the devices run,
    :meth:`close` after they stopped. Without a configuration ``cfg`` (``augv record``: one
    device, no frames) only the devices' raw and session channels are recorded. With a
    ``truth`` feed (a fast simulated run) the world's truth channels are recorded too: the
    world's scene at the start, then what :meth:`truth` and :meth:`contact` are given."""

    def __init__(
        self,
        cfg: AugvConfig | None,
        devices: Mapping[str, str],
        sinks: Sequence[Sink],
        options: RecorderOptions | None = None,
        channel_metadata: Mapping[str, Mapping[str, str]] | None = None,
        truth: TruthFeed | None = None,
    ) -> None:
        self.cfg = cfg
        self.truth_feed = truth
        self.options = options or RecorderOptions()
        self.grid = Grid.from_config(cfg.nav.grid) if cfg is not None else None
        self.fix_errors = rc.FixErrorModel.from_estimator(cfg.nav.estimator) \
            if cfg is not None else rc.DEFAULT_FIX_ERRORS
        self.channels = rc.run_channels(devices, frames=cfg is not None,
                                        metadata=channel_metadata)
        if truth is not None:
            self.channels |= truth.channels()
        self.sinks = list(sinks)
        self._queue: deque[tuple[Any, ...]] = deque()
        self._limit = self.options.queue_items
        self._seq = itertools.count()
        self.drops: Counter[str] = Counter()
        self.items = 0
        self.max_depth = 0
        self.write_errors = 0
        self._stop = threading.Event()
        self.cpu_build: Counter[str] = Counter()
        self.cpu_write: Counter[str] = Counter()
        self.cpu_yield = 0.0
        self.cpu_total = 0.0
        self._thread: threading.Thread | None = None
        self._next_mounts_s: float | None = None

    # --- the producer side (the event loop) --------------------------------------------------

    def _put(self, item: tuple[Any, ...]) -> None:
        if len(self._queue) >= self._limit:
            self.drops[item[0]] += 1
            return
        self._queue.append((next(self._seq), *item))

    def device_tap(self, device: str) -> _DeviceTap:
        return _DeviceTap(self, device)

    def chunk(self, device: str, t: float, data: bytes) -> None:
        """Bytes ``device`` read at ``t`` (a chunk of a stream, a road datagram)."""
        self._put(("chunk", device, t, data))

    def event(self, device: str, t: float, kind: str, value: str) -> None:
        """A session event of ``device`` (:class:`drivers.lifecycle.Tap`)."""
        self._put(("event", device, t, kind, value))

    def can_frame(self, t: float, arbitration_id: int, data: bytes, direction: str,
                  channel: str = "", extended: bool = False, error: bool = False,
                  heard_s: float | None = None) -> None:
        """A CAN frame received (``rx``) or sent (``tx``, ``tx_refused``) at ``t``, handed to the
        recorder at ``heard_s`` (default ``t``): its log time, while ``t`` is its publish time.
        The frames' own times need not be in order (:class:`drivers.can_bus.FrameTap`)."""
        self._put(("can", t, arbitration_id, extended, error, data, direction, channel,
                   t if heard_s is None else heard_s))

    def can_tap(self, channel: str) -> _CanTap:
        return _CanTap(self, channel)

    def scan(self, laser: str, scan: Scan) -> None:
        self._put(("scan", laser, scan))

    def fix(self, fix: GpsFix) -> None:
        self._put(("fix", fix))

    def frame(
        self,
        seq: int,
        inputs: FrameInputs | None,
        record: FrameRecord | None,
        step_command: Command | None,
        sent: Command,
        *,
        tick_s: float,
        overrun: bool,
        compute_s: float,
    ) -> None:
        """One frame: what it was given, what the step returned (None: it raised), what was
        sent. ``inputs`` is None only if the snapshot itself failed."""
        self._put(("frame", seq, tick_s, inputs, record, step_command, sent, overrun, compute_s))

    def truth(self, t: float, pose: Pose) -> None:
        """The true front axle pose at world time ``t`` (a simulated run)."""
        self._put(("truth", t, pose.x_m, pose.y_m, pose.yaw_rad))

    def contact(self, contact: Contact) -> None:
        """The simulated body met something (a simulated run)."""
        self._put(("contact", contact))

    # --- the writer thread -------------------------------------------------------------------

    def start(self) -> None:
        for sink in self.sinks:
            sink.open(self.channels)
        if self.truth_feed is not None:
            self._put(("truth_start",))
        self._thread = threading.Thread(target=self._drain, name="augv-recorder", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Write what is queued, then close every sink with the counts."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        summary = {
            "items": str(self.items), "max_queue": str(self.max_depth),
            "write_errors": str(self.write_errors),
            "drops": ",".join(f"{k}={v}" for k, v in sorted(self.drops.items())),
            "dropped": str(sum(self.drops.values())),
            "cpu_s": f"{self.cpu_total:.3f}",
            "cpu_build_s": ",".join(f"{k}={v:.3f}" for k, v in sorted(self.cpu_build.items())),
            "cpu_write_s": ",".join(f"{k}={v:.3f}" for k, v in sorted(self.cpu_write.items())),
            "cpu_yield_s": f"{self.cpu_yield:.3f}",
        }
        for sink in self.sinks:
            try:
                sink.close(summary)
            except Exception as exc:  # a sink that cannot finish must not stop the others
                log.error("recorder_sink_close_failed", sink=type(sink).__name__, error=str(exc))
        if self.drops:
            log.warning("recorder_dropped", **{k: v for k, v in self.drops.items()})

    def _drain(self) -> None:
        with contextlib.suppress(AttributeError, OSError):
            # the normal policy for this thread, whatever the one that started it had
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        _name_thread(b"augv-recorder")
        q = self._queue
        held_since = time.perf_counter()
        while True:
            try:
                item = q.popleft()
            except IndexError:
                if self._stop.is_set():
                    self.cpu_total = time.thread_time()
                    return
                time.sleep(0.02)  # nothing to do: look again soon (the loop never signals)
                held_since = time.perf_counter()
                continue
            self.max_depth = max(self.max_depth, len(q) + 1)
            self.items += 1
            c0 = time.thread_time()
            try:
                msgs = self._messages(item)
                c1 = time.thread_time()
                for msg in msgs:
                    for sink in self.sinks:
                        sink.write(*msg)
            except Exception as exc:  # a bad item costs that item, not the recording
                self.write_errors += 1
                log.exception("recorder_write_failed", kind=item[1], error=repr(exc))
                c1 = c0
            c2 = time.thread_time()
            self.cpu_build[item[1]] += c1 - c0
            self.cpu_write[item[1]] += c2 - c1
            now = time.perf_counter()
            if now - held_since >= YIELD_S:
                # give the interpreter back: the loop may be waiting for it (a device's bytes,
                # the frame tick); at most YIELD_S and one item after it asked
                time.sleep(0)
                held_since = time.perf_counter()
                self.cpu_yield += time.thread_time() - c2

    def _messages(self, item: tuple[Any, ...]) -> list[Message]:
        seq, kind = item[0], item[1]
        if kind == "chunk":
            _, _, device, t, data = item
            return [(raw_topic(device), to_ns(t), seq, data)]
        if kind == "event":
            _, _, device, t, ekind, value = item
            return [(session_topic(device), to_ns(t), seq, rc.session_json(ekind, value))]
        if kind == "can":
            _, _, t, arb, ext, err, data, direction, channel, heard = item
            return [(rc.CAN, to_ns(heard), seq,
                     rc.can_json(arb, ext, err, data, direction, channel), to_ns(t))]
        if kind == "scan":
            _, _, laser, scan = item
            return [(rc.scan_topic(laser), to_ns(scan.host_time), seq, rc.laser_scan(laser, scan))]
        if kind == "fix":
            _, _, fix = item
            data = rc.location_fix(fix, self.fix_errors)
            return [] if data is None else [(rc.GPS_FIX, to_ns(fix.host_time), seq, data)]
        if kind == "frame":
            return self._frame_messages(seq, *item[2:])
        if kind in ("truth_start", "truth", "contact"):
            feed = self.truth_feed
            assert feed is not None, "truth needs a feed"
            got = (feed.start() if kind == "truth_start" else feed.pose(*item[2:])
                   if kind == "truth" else feed.contact(item[2]))
            return [(topic, to_ns(t), seq, data) for topic, t, data in got]
        raise ValueError(f"unknown recorder item {kind!r}")

    def _frame_messages(
        self,
        seq: int,
        frame_seq: int,
        tick_s: float,
        inputs: FrameInputs | None,
        record: FrameRecord | None,
        step_command: Command | None,
        sent: Command,
        overrun: bool,
        compute_s: float,
    ) -> list[Message]:
        cfg, grid = self.cfg, self.grid
        assert cfg is not None and grid is not None, "frames need the run's configuration"
        t = to_ns(tick_s)
        frame: dict[str, Any] = {
            "seq": frame_seq, "tick_s": tick_s,
            "inputs": digest(inputs) if inputs is not None else None,
            "step": rc.command_fields(step_command) if step_command is not None else None,
            "sent": rc.command_fields(sent), "overrun": overrun, "compute_s": compute_s,
        }
        out = [(rc.COMMAND, t, seq, rc.command_json(frame_seq, sent))]
        if record is not None:
            vcu = inputs.vcu if inputs is not None else None
            frame.update(
                clearance_m=rc.path_clearance_m(record),
                vehicle_speed_mps=vcu.speed_mps if vcu is not None else None,
                speed_limits=dict(record.speed_limits),
            )
            out.append((rc.INPUTS, t, seq, rc.inputs_json(frame_seq, record)))
            out.append((rc.GRID_CLASSES, t, seq,
                        rc.grid_message(cell_classes(record.costmap), grid, "class",
                                        tick_s)))
            out.append((rc.GRID_COST, t, seq,
                        rc.grid_message(record.costmap.cost, grid, "cost", tick_s)))
            out.append((rc.PLAN, t, seq, rc.scene(record, grid, cfg.nav.vehicle)))
            pose = rc.pose_transform(record)
            if pose is not None:
                out.append((rc.TF, t, seq, pose))
        if self._next_mounts_s is None or tick_s >= self._next_mounts_s:
            # a viewer that joins late, or a panel opened mid-file, finds them within a period
            self._next_mounts_s = tick_s + self.options.mounts_period_s
            for name, scanner in sorted(cfg.nav.scanners.items()):
                out.append((rc.TF, t, seq, rc.mount_transform(name, scanner.mount, tick_s)))
            out.append((rc.TF, t, seq, rc.antenna_transform(cfg.nav.estimator, tick_s)))
        out.append((rc.FRAME, t, seq, rc.dumps(frame)))
        return out


def config_text(cfg: AugvConfig) -> bytes:
    """A process configuration (:class:`augv.app.config.AugvConfig`) as a TOML file that
    loads back into an equal one: every section and key, the scanners (which follow from the
    ``[lasers.<name>]`` tables) and unset optional keys left out."""

    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if x is not None}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    table = clean(dataclasses.asdict(cfg))
    nav = table.pop("nav")
    nav.pop("scanners", None)
    return tomli_w.dumps({**nav, **table}).encode()


def device_families(cfg: AugvConfig) -> dict[str, str]:
    """The devices of a process configuration (:class:`augv.app.config.AugvConfig`) and the
    protocol family of each one's bytes."""
    return run_devices({name: laser.device.family for name, laser in cfg.lasers.items()},
                       cfg.process.road_port > 0)


MONOTONIC_CLOCK = "log times are host CLOCK_MONOTONIC nanoseconds"
SIMULATED_CLOCK = "log times are the simulation's own seconds, in nanoseconds"


def run_metadata(
    *,
    command: str,
    cfg: Any,
    config_path: str | Path | None = None,
    route: Attachment | None = None,
    dbc_path: str | Path | None = None,
    scenario: str = "",
    seed: str = "",
    clock: str = MONOTONIC_CLOCK,
) -> tuple[dict[str, dict[str, str]], list[Attachment]]:
    """The ``augv`` metadata record of a run (version, command, start time, the offset from
    the host monotonic clock of every log time to UTC, scenario and seed) and its attachments,
    which a replay runs with: the configuration ``cfg`` the run ran with as one TOML file that
    stands alone (:func:`config_text`: a file laid over a ``base`` one needs that one too), the
    file it was loaded from byte for byte, the route file and the DBC. With ``clock`` =
    :data:`SIMULATED_CLOCK` the log times are a simulation's, and no offset to UTC is given."""
    mono_ns, wall_ns = time.monotonic_ns(), time.time_ns()
    meta = {
        "version": __version__, "command": command, "start_utc_ns": str(wall_ns),
        "clock": clock, "scenario": scenario, "seed": seed,
        "config": "config/augv.toml", "config_file": "", "route": "", "dbc": "",
    }
    if clock == MONOTONIC_CLOCK:
        meta.update(start_monotonic_ns=str(mono_ns),
                    utc_minus_monotonic_ns=str(wall_ns - mono_ns))
    files = [Attachment("config/augv.toml", "application/toml", config_text(cfg))]
    if config_path:
        meta["config_file"] = f"config/file/{Path(config_path).name}"
        files.append(Attachment(meta["config_file"], "application/toml",
                                Path(config_path).read_bytes()))
    if route is not None:
        meta["route"] = route.name
        files.append(route)
    if dbc_path:
        meta["dbc"] = "config/augv.dbc"
        files.append(Attachment("config/augv.dbc", "text/plain", Path(dbc_path).read_bytes()))
    return {"augv": meta}, files


def route_attachment(path: str | Path) -> Attachment:
    """A route file, byte for byte, as ``route/<its name>``."""
    p = Path(path)
    return Attachment(f"route/{p.name}", "text/plain", p.read_bytes())
