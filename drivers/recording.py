"""Recordings of raw device bytes with their arrival times, and replaying them into a pty.

Recordings are MCAP files now (docs/recording.md): ``augv record`` and ``augv run --record``
write one raw channel per device (``/raw/<device>``, ``application/octet-stream``, the log time
the host receive time) beside its session events (``/session/<device>``, JSON). The earlier
home-made format stays readable, so nothing recorded with it is lost, and ``augv convert`` turns
such a file into MCAP.

Format (``augv-raw v1``, docs/drivers.md):

- one ASCII header line: ``#augv-raw v1`` then space-separated ``key=value`` pairs (values
  percent-encoded: ``device``, ``source``, ``start_utc``), ending in ``\\n``;
- then records, each ``<d B I`` little-endian: f64 seconds since the recording started (host
  monotonic clock), u8 type (0 bytes received, 1 a note in UTF-8 such as ``gone: ...``), u32
  length, and that many bytes.

A file without the header is a plain log (gpsd's test logs, or ``cat /dev/ttyUSB0 > file``). It is
replayed the way gpsfake does: NMEA is cut into receiver cycles (the run of lines with one UTC time)
and a cycle is sent every 1/epoch_hz seconds, epoch_hz being inferred from the time fields (or
given). ``#`` comment lines are not sent: a receiver never sends them. Other bytes, garbage
included, go out as they are.

:func:`read_device_recording` reads either kind as the same records (seconds since the
recording started, bytes or a note); :func:`payload` and :func:`plan` take any of them. The
planning functions are pure; :func:`replay` and :func:`record` are the asyncio shell.
"""

from __future__ import annotations

import asyncio
import errno
import io
import itertools
import json
import os
import statistics
import struct
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.reader import make_reader

from augv.core.errors import InputError
from augv.core.log import get_logger
from augv.core.protocols import nmea
from drivers.lifecycle import Backoff, Device
from drivers.pty import PtyDevice
from drivers.transport import Transport

log = get_logger(__name__)

MAGIC = b"#augv-raw v1"
RECORD = struct.Struct("<dBI")
DATA, NOTE = 0, 1
MAX_RECORD = 1 << 24  # a length beyond this is corruption, not a read

MCAP_MAGIC = b"\x89MCAP0\r\n"
RAW_ENCODING = "application/octet-stream"  # a raw channel's messages: the bytes as read


RAW_PREFIX, SESSION_PREFIX = "/raw/", "/session/"


def raw_topic(device: str) -> str:
    """The channel of a device's bytes in an MCAP recording."""
    return RAW_PREFIX + device


def session_topic(device: str) -> str:
    """The channel of a device's session events (JSON ``{kind, value}``)."""
    return SESSION_PREFIX + device


def raw_device(topic: str) -> str | None:
    """The device whose bytes ``topic`` carries (:func:`raw_topic`), or None."""
    return topic[len(RAW_PREFIX):] if topic.startswith(RAW_PREFIX) else None


def session_device(topic: str) -> str | None:
    """The device whose session events ``topic`` carries (:func:`session_topic`), or None."""
    return topic[len(SESSION_PREFIX):] if topic.startswith(SESSION_PREFIX) else None


@dataclass(frozen=True)
class Record:
    t: float
    kind: int
    data: bytes


def is_recording(data: bytes) -> bool:
    return data.startswith(MAGIC)


def header_line(**fields: str) -> bytes:
    parts = [MAGIC.decode()] + [f"{k}={urllib.parse.quote(v, safe='')}" for k, v in fields.items()]
    return (" ".join(parts) + "\n").encode("ascii")


def parse_recording(data: bytes) -> tuple[dict[str, str], list[Record]]:
    """Header fields and records; raises InputError if the file is not a whole recording
    (a truncated last record, from a recorder killed mid-write, is dropped and logged)."""
    if not is_recording(data):
        raise InputError("not an augv-raw v1 recording (no '#augv-raw v1' header)")
    nl = data.find(b"\n")
    if nl < 0:
        raise InputError("augv-raw recording: header line has no end")
    header: dict[str, str] = {}
    for part in data[len(MAGIC) : nl].decode("ascii", "replace").split():
        k, _, v = part.partition("=")
        header[k] = urllib.parse.unquote(v)
    records: list[Record] = []
    pos = nl + 1
    while pos < len(data):
        if pos + RECORD.size > len(data):
            log.warning("recording_truncated", at_byte=pos)
            break
        t, kind, n = RECORD.unpack_from(data, pos)
        pos += RECORD.size
        if n > MAX_RECORD or kind not in (DATA, NOTE) or not t >= 0.0:
            raise InputError(f"augv-raw recording: corrupt record at byte {pos - RECORD.size}")
        if pos + n > len(data):
            log.warning("recording_truncated", at_byte=pos)
            break
        records.append(Record(t, kind, data[pos : pos + n]))
        pos += n
    return header, records


def is_mcap(data: bytes) -> bool:
    return data.startswith(MCAP_MAGIC)


def parse_mcap_device(
    data: bytes, device: str | None = None
) -> tuple[dict[str, str], list[Record]]:
    """One device of an MCAP recording as :func:`parse_recording` gives an augv-raw one: the
    raw channel's metadata and the file's ``device`` metadata as the header (``device`` names
    the device), its chunks as DATA records and its session events as NOTE records (``open 1``,
    ``state closed``, ``error ...``), times in seconds since the device's first message.
    ``device`` may be left out when the file holds one device; InputError otherwise."""
    try:
        reader = make_reader(io.BytesIO(data))
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except (McapError, ValueError, EOFError, AssertionError) as exc:
        raise InputError(f"unreadable MCAP recording ({exc})") from None
    channels = list(summary.channels.values()) if summary is not None else []
    raws = {raw_device(c.topic): c for c in channels
            if raw_device(c.topic) and c.message_encoding == RAW_ENCODING}
    if not raws:
        raise InputError("MCAP recording without device bytes (no /raw/<device> channel)")
    if device is None:
        if len(raws) > 1:
            raise InputError(f"MCAP recording of {len(raws)} devices ({', '.join(sorted(raws))}): "
                             "name the one to read")
        device = next(iter(raws))
    if device not in raws:
        raise InputError(f"MCAP recording has no device {device!r} "
                         f"(it has {', '.join(sorted(raws))})")
    header = {**meta.get("device", {}), **dict(raws[device].metadata), "device": device}
    records: list[Record] = []
    t0: int | None = None
    try:
        for _, channel, msg in reader.iter_messages(
            topics=[raw_topic(device), session_topic(device)], log_time_order=False
        ):
            t0 = msg.log_time if t0 is None else t0
            t = max(0.0, (msg.log_time - t0) / 1e9)
            if channel.topic == raw_topic(device):
                records.append(Record(t, DATA, bytes(msg.data)))
            else:
                ev = json.loads(msg.data)
                records.append(Record(t, NOTE, f"{ev['kind']} {ev['value']}".encode()))
    except (McapError, ValueError, EOFError, KeyError) as exc:
        raise InputError(f"unreadable MCAP recording ({exc})") from None
    return header, records


def read_device_recording(data: bytes) -> tuple[dict[str, str], list[Record]]:
    """Header and records of an augv-raw or a one-device MCAP recording."""
    return parse_mcap_device(data) if is_mcap(data) else parse_recording(data)


def payload(data: bytes) -> bytes:
    """The device bytes of a recording, in order; a plain log is its own payload."""
    if not (is_recording(data) or is_mcap(data)):
        return data
    return b"".join(r.data for r in read_device_recording(data)[1] if r.kind == DATA)


class RecordingWriter:
    """Appends records to a binary file, flushing each so a killed recorder loses little."""

    def __init__(self, fh: BinaryIO, **header: str) -> None:
        self.fh = fh
        fh.write(header_line(**header))
        fh.flush()
        self.records = 0
        self.bytes = 0

    def write(self, t: float, data: bytes, kind: int = DATA) -> None:
        self.fh.write(RECORD.pack(t, kind, len(data)))
        self.fh.write(data)
        self.fh.flush()
        self.records += 1
        if kind == DATA:
            self.bytes += len(data)

    def note(self, t: float, text: str) -> None:
        self.write(t, text.encode("utf-8"), NOTE)


# --- replay plans (pure) ------------------------------------------------------------------------

Schedule = list[tuple[float, bytes]]
"""(seconds after the start, bytes to send then), in time order."""


def _line_time(line: bytes) -> bytes | None:
    """The UTC time of an NMEA line as ``hhmmss[.f]`` (fraction without trailing zeros, so
    ``030131.00`` and ``030131.000`` are one time), or None when it has none (or is not NMEA)."""
    us = nmea.line_time_us(line)
    if us is None:
        return None
    s, frac = divmod(us, 1_000_000)
    clock = f"{s // 3600:02d}{s // 60 % 60:02d}{s % 60:02d}"
    return (clock + (f".{frac:06d}".rstrip("0") if frac else "")).encode("ascii")


def _seconds(t: bytes) -> float | None:
    """Seconds since midnight of a time as :func:`_line_time` gives it; None if it is none."""
    try:
        us = nmea.parse_time(t.decode("ascii"))
    except (ValueError, UnicodeDecodeError):
        return None
    return None if us is None else us / 1e6


def split_epochs(data: bytes) -> tuple[list[bytes], list[float | None]]:
    """A plain log cut into cycles (bytes exactly as in the file, minus ``#`` lines), and each
    cycle's UTC second of day where known."""
    cycles: list[bytes] = []
    times: list[float | None] = []
    cur = io.BytesIO()
    cur_t: bytes | None = None
    for line in data.splitlines(keepends=True):
        if line.startswith(b"#"):
            continue
        t = _line_time(line)
        if t is not None and cur_t is not None and t != cur_t and cur.tell():
            cycles.append(cur.getvalue())
            times.append(_seconds(cur_t))
            cur = io.BytesIO()
        if t is not None:
            cur_t = t
        cur.write(line)
    if cur.tell():
        cycles.append(cur.getvalue())
        times.append(_seconds(cur_t) if cur_t is not None else None)
    return cycles, times


def infer_epoch_hz(times: list[float | None], default_hz: float = 1.0) -> float:
    """The receiver's rate from the median step between successive cycle times."""
    steps = [
        b - a
        for a, b in itertools.pairwise(times)
        if a is not None and b is not None and 0.0 < b - a <= 2.0
    ]
    if not steps:
        return default_hz
    step = statistics.median(steps)
    return 1.0 / step if step > 0 else default_hz


def plan_plain_log(data: bytes, epoch_hz: float | None = None) -> tuple[Schedule, float]:
    cycles, times = split_epochs(data)
    hz = epoch_hz if epoch_hz is not None else infer_epoch_hz(times)
    return [(k / hz, c) for k, c in enumerate(cycles)], hz


def plan_recording(data: bytes) -> Schedule:
    _, records = read_device_recording(data)
    return [(r.t, r.data) for r in records if r.kind == DATA]


def plan(data: bytes, epoch_hz: float | None = None) -> tuple[Schedule, str]:
    """The schedule for any replayable file, and a one-line description of how it is paced."""
    if is_recording(data) or is_mcap(data):
        return plan_recording(data), "recorded arrival times"
    schedule, hz = plan_plain_log(data, epoch_hz)
    how = "given" if epoch_hz is not None else "inferred"
    return schedule, f"plain log: {len(schedule)} cycles at {hz:.3g} Hz ({how})"


# --- the shell ----------------------------------------------------------------------------------


async def replay(schedule: Schedule, device: PtyDevice, rate: float = 1.0) -> int:
    """Write the schedule into ``device`` on absolute deadlines, ``rate`` times the recorded pace
    (0: as fast as the reader takes it). Returns the bytes written."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    sent = 0
    for t, chunk in schedule:
        if rate > 0:
            delay = start + t / rate - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
        sent += await device.write(chunk, timeout_s=5.0)
    return sent


async def wait_listener(
    device: PtyDevice, timeout_s: float | None = None, settle_s: float = 0.2
) -> bool:
    """Wait until someone opens the slave: the master reads EIO while nobody has it open. Then
    wait ``settle_s`` more, because pyserial flushes the input queue just after opening and
    would discard what came in between. False on timeout or once the device is closed."""
    loop = asyncio.get_running_loop()
    deadline = None if timeout_s is None else loop.time() + timeout_s
    while deadline is None or loop.time() < deadline:
        if device.closed:
            return False
        try:
            os.read(device.master, 1)  # a device end that receives nothing it needs
        except BlockingIOError:
            pass
        except OSError as exc:
            if exc.errno != errno.EIO:  # EBADF and the like: no listener will ever come
                return False
            await asyncio.sleep(0.01)
            continue
        await asyncio.sleep(settle_s)
        return True
    return False


class Recorder(Device[bytes]):
    """Reads everything a transport delivers: into an MCAP recorder attached as its tap, or
    into a :class:`RecordingWriter` (augv-raw) with notes for every open and every loss; the
    lifecycle reopens it with back-off like any device."""

    kind = "record"

    def __init__(
        self,
        transport: Transport,
        writer: RecordingWriter | None = None,
        *,
        backoff: Backoff | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(transport.name, transport, backoff=backoff or Backoff(), clock=clock)
        self.transport: Transport
        self.writer = writer  # augv-raw; an MCAP recorder listens through the tap instead
        self.t0 = clock()
        self.bytes = 0

    def _opened(self) -> None:
        if self.writer is not None:
            self.writer.note(self.clock() - self.t0, "open")

    def _closed(self) -> None:
        if self.writer is not None:
            self.writer.note(self.clock() - self.t0, f"gone: {self.health.last_error}")

    async def _session(self) -> None:
        self._set_state("recording")
        while True:
            data = await self._receive()
            now = self.rx_s
            self.bytes += len(data)
            if self.writer is not None:
                self.writer.write(now - self.t0, data)
            self._publish(data, now)


async def record_for(recorder: Recorder, duration_s: float | None = None) -> None:
    """Run ``recorder`` for ``duration_s`` (``None``: until cancelled); its ``health`` and its
    writer say afterwards whether the device ever opened and what it delivered."""
    try:
        async with asyncio.timeout(duration_s):
            await recorder.run()
    except TimeoutError:
        pass
