"""Reading a run recording back for :class:`augv.core.replay.Replay` (``augv replay``).

The file says everything the replay needs: the configuration, route and DBC the run had (its
attachments), its devices and their protocol families (the raw channels' metadata), and the
records in the order the process heard and did them (the file order, which the recorder's
single writer keeps; each message's ``sequence`` is that order's number). The records are read
one by one, so a long recording is replayed in constant memory.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.reader import McapReader, NonSeekingReader, make_reader

from augv.app.config import AugvConfig, config_from_table
from augv.app.recording import channels as rc
from augv.core.errors import InputError
from augv.core.frame import Command
from augv.core.inputs import VcuStateInput
from augv.core.protocols.can import CanCodec
from augv.core.replay import CanFrame, Chunk, FrameCheck, Record, Replay, SessionEvent, Tick
from augv.core.route import LocalRoute, parse_route, to_local
from augv.core.timestamps import from_ns
from drivers.recording import RAW_ENCODING, raw_device, session_device


@dataclass
class Recording:
    """What a run recording says about its run."""

    path: Path
    cfg: AugvConfig
    route: LocalRoute | None
    devices: dict[str, str]  # device -> family
    metadata: dict[str, dict[str, str]]
    device_options: dict[str, dict[str, str]] = field(default_factory=dict)  # raw channels
    dbc: bytes | None = None
    attachments: dict[str, bytes] = field(default_factory=dict)


MCAP_MAGIC = b"\x89MCAP0\r\n"  # the first 8 bytes of every MCAP file (the format's spec)


def _reader(fh: BinaryIO, path: Path) -> McapReader:
    size = os.fstat(fh.fileno()).st_size
    if size == 0:
        raise InputError(f"{path}: empty file (0 bytes), not an MCAP file: nothing to replay")
    head = fh.read(len(MCAP_MAGIC))
    fh.seek(0)
    if head != MCAP_MAGIC:
        raise InputError(f"{path}: not an MCAP file ({size} bytes that do not start with the "
                         "MCAP magic)")
    try:
        return make_reader(fh)
    except (McapError, ValueError, EOFError, struct.error) as exc:
        why = str(exc) or type(exc).__name__  # some of the reader's errors carry no text
        raise InputError(f"{path}: not an MCAP file ({why})") from None


def open_recording(path: str | Path) -> Recording:
    """The run's configuration, route, devices and metadata; InputError if ``path`` is not a
    run recording (no configuration attached, no frames)."""
    p = Path(path)
    try:
        fh = p.open("rb")
    except OSError as exc:
        raise InputError(f"{p}: cannot be read: {exc.strerror}") from None
    with fh:
        reader = _reader(fh, p)
        try:
            files = {a.name: a.data for a in reader.iter_attachments()}
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            summary = reader.get_summary()
        except (McapError, ValueError, EOFError, OSError, struct.error) as exc:
            # a truncated file fails as a seek before its start, an OSError
            why = str(exc) or type(exc).__name__
            raise InputError(f"{p}: unreadable MCAP, damaged or cut short ({why})") from None
    meta = metadata.get("augv", {})
    cfg_name = meta.get("config", "config/augv.toml")
    if cfg_name not in files or summary is None:
        raise InputError(f"{p}: not a run recording (no {cfg_name} attached)")
    where = f"{p} [attachment {cfg_name}]"
    try:
        table = tomllib.loads(files[cfg_name].decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{where}: not valid TOML: {exc}") from None
    cfg = config_from_table(table, where)
    route = None
    route_name = meta.get("route", "")
    if route_name:
        text = files[route_name].decode("utf-8")
        suffix = Path(route_name).suffix.lower().lstrip(".")
        fmt = suffix if suffix in ("gpx", "csv") else None
        route = to_local(parse_route(text, f"{p} [attachment {route_name}]", fmt), cfg.nav.route)
    raws = [ch for ch in summary.channels.values()
            if ch.message_encoding == RAW_ENCODING and "device" in ch.metadata]
    devices = {ch.metadata["device"]: ch.metadata["family"] for ch in raws}
    dbc_name = meta.get("dbc", "")
    return Recording(p, cfg, route, devices, metadata,
                     device_options={ch.metadata["device"]: dict(ch.metadata) for ch in raws},
                     dbc=files.get(dbc_name) if dbc_name else None, attachments=files)


def _record(topic: str, seq: int, log_time: int, data: bytes,
            publish_time: int | None = None) -> Record | None:
    device = raw_device(topic)
    if device is not None:
        return Chunk(seq, device, from_ns(log_time), data)
    device = session_device(topic)
    if device is not None:
        ev = json.loads(data)
        return SessionEvent(seq, device, from_ns(log_time), ev["kind"], ev["value"])
    if topic == rc.CAN:
        # the frame's own time (received, sent), which the receiver was given, is its publish
        # time; its log time is when the process heard it
        f = json.loads(data)
        own = log_time if publish_time is None else publish_time
        return CanFrame(seq, from_ns(own), f["id"], f["extended"], f["error"],
                        bytes.fromhex(f["data"]), f["direction"])
    if topic == rc.FRAME:
        f = json.loads(data)
        return Tick(seq, f["seq"], f["tick_s"], f["inputs"], f["step"], f["sent"],
                    bool(f.get("overrun")))
    return None


def iter_records(path: str | Path) -> Iterator[Record]:
    """The replay's records in the recording's order."""
    p = Path(path)
    with p.open("rb") as fh:
        # the non-seeking reader streams the file in its order, a chunk at a time (the seeking
        # one, out of log-time order, expands every chunk before it yields the first message)
        reader = NonSeekingReader(fh)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            got = _record(channel.topic, message.sequence, message.log_time, message.data,
                          message.publish_time)
            if got is not None:
                yield got


def make_replay(rec: Recording) -> Replay:
    """The pure replay of ``rec``'s run, with the run's configuration, route and DBC."""
    can = rec.cfg.can
    if rec.dbc is not None:
        with tempfile.TemporaryDirectory(prefix="augv-replay-") as tmp:
            dbc = Path(tmp) / "augv.dbc"
            dbc.write_bytes(rec.dbc)
            codec = CanCodec(dbc)
    else:
        codec = CanCodec(can.dbc or None)
    vcu = VcuStateInput(codec, can.state_data_id, can.e2e_params(), can.state_timeout_ms / 1000.0,
                        echo_latency_s=can.echo_latency_ms / 1000.0)
    return Replay(rec.cfg.nav, rec.route, vcu, rec.devices, rec.cfg.gps.max_sentence,
                  rec.device_options)


def _cmd(c: Command | None) -> dict[str, Any] | None:
    return None if c is None else rc.command_fields(c)


@dataclass
class ReplayReport:
    """The identical-commands report of one replay."""

    path: str
    frames: int = 0
    identical_commands: int = 0
    identical_inputs: int = 0
    overruns: int = 0
    first_difference: dict[str, Any] | None = None
    first_input_difference: dict[str, Any] | None = None
    differing_frames: list[int] = field(default_factory=list)
    published: dict[str, int] = field(default_factory=dict)
    recorder: dict[str, str] = field(default_factory=dict)

    def add(self, check: FrameCheck) -> None:
        self.frames += 1
        self.overruns += int(check.overrun)
        self.identical_inputs += int(check.inputs_equal)
        self.identical_commands += int(check.commands_equal)
        if not check.inputs_equal and self.first_input_difference is None:
            self.first_input_difference = {"frame": check.frame, "tick_s": check.tick_s,
                                           "differences": check.differences}
        if not check.commands_equal:
            self.differing_frames.append(check.frame)
            if self.first_difference is None:
                self.first_difference = {
                    "frame": check.frame, "tick_s": check.tick_s,
                    "recorded": check.recorded, "replayed": _cmd(check.replayed),
                    "inputs_equal": check.inputs_equal, "differences": check.differences,
                }

    @property
    def identical(self) -> bool:
        return self.frames > 0 and self.identical_commands == self.frames

    def as_json(self) -> dict[str, Any]:
        return {
            "file": self.path, "frames": self.frames,
            "identical_commands": self.identical_commands,
            "identical_inputs": self.identical_inputs, "overruns": self.overruns,
            "first_difference": self.first_difference,
            "first_input_difference": self.first_input_difference,
            "differing_frames": self.differing_frames[:100],
            "published": self.published, "recorder": self.recorder,
        }


def replay_file(path: str | Path, on_frame: Any = None) -> ReplayReport:
    """Replay a run recording; ``on_frame(check)`` for each frame if given."""
    rec = open_recording(path)
    replay = make_replay(rec)
    report = ReplayReport(str(path), recorder=rec.metadata.get("recorder", {}))
    for check in replay.run(iter_records(rec.path)):
        report.add(check)
        if on_frame is not None:
            on_frame(check)
    report.published = dict(sorted(replay.published.items()))
    return report
