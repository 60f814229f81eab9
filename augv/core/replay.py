"""A recorded run, replayed: decoders, the input assembly and the frame step, time from the file.

A recording (:mod:`augv.app.recording.recorder`) holds, in the order the process heard and did them,
every chunk each device read with its receive time, each device's session events, every CAN
frame received, and per frame the tick time, a digest of what the frame was given and the
command the step returned. :class:`Replay` takes those records in that order and does what the
process did, purely:

- a chunk, and a device's session event, go to the device's stream decoder (the one its driver
  ran: :mod:`augv.core.streams`, made by the registry :mod:`augv.core.families` for the raw
  channel's family), whose published messages go to the
  :class:`~augv.core.inputs.InputAssembler`;
- a received ``VCU_State`` goes to the assembler's :class:`~augv.core.inputs.VcuStateInput`, and
  so does every ``NAV_Command`` sent (its echo is judged against them);
- a tick takes the assembler's snapshot at the recorded tick time with the recorded faults (the
  drivers' health is no decoding matter), compares its digest with the recorded one, runs
  :func:`~augv.core.frame.step` and compares the command with the recorded one.

Each tick gives a :class:`FrameCheck`. A frame whose inputs digest matches and whose command
matches is the run reproduced; the first that does not is where the decoding-based
reconstruction and the recorded run part, and the differences say in which input.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from augv.core.families import stream_decoder
from augv.core.frame import Command, FrameConfig, FrameState, new_state, step
from augv.core.inputs import InputAssembler, VcuStateInput, digest, digest_difference
from augv.core.protocols.nmea import MAX_SENTENCE
from augv.core.route import LocalRoute
from augv.core.streams.base import Event, StreamDecoder


@dataclass(frozen=True)
class Chunk:
    seq: int
    device: str
    t: float
    data: bytes


@dataclass(frozen=True)
class SessionEvent:
    seq: int
    device: str
    t: float
    kind: str  # open / state / baud / expire / dialect / error
    value: str


@dataclass(frozen=True)
class CanFrame:
    seq: int
    t: float
    arbitration_id: int
    extended: bool
    error: bool
    data: bytes
    direction: str  # rx / tx / tx_refused


@dataclass(frozen=True)
class Tick:
    seq: int
    frame: int
    tick_s: float
    inputs: Mapping[str, Any] | None  # the recorded digest; None: the snapshot failed
    step: Mapping[str, Any] | None  # the command the step returned; None: it raised
    sent: Mapping[str, Any]
    overrun: bool = False


Record = Chunk | SessionEvent | CanFrame | Tick


@dataclass(frozen=True)
class FrameCheck:
    """One frame replayed against its record."""

    frame: int
    tick_s: float
    inputs_equal: bool
    differences: list[str]
    recorded: Mapping[str, Any] | None
    replayed: Command | None
    commands_equal: bool
    overrun: bool = False


def command_fields(c: Command) -> dict[str, Any]:
    return {"mode": c.mode, "heading_deg": c.heading_deg, "speed_mps": c.speed_mps,
            "stop_reason": c.stop_reason}


def _same(recorded: Mapping[str, Any] | None, replayed: Command | None) -> bool:
    if recorded is None or replayed is None:
        return recorded is None and replayed is None
    got = command_fields(replayed)
    for k, v in got.items():
        r = recorded.get(k)
        if isinstance(v, float) and isinstance(r, float | int) and math.isnan(v):
            if not math.isnan(r):
                return False
        elif r != v:
            return False
    return True


def recorded_decoder(
    family: str, max_sentence: int = MAX_SENTENCE, options: Mapping[str, str] | None = None
) -> StreamDecoder:
    """The stream decoder of a recorded device of ``family``; ``options`` are its raw channel's
    metadata: an LMS2xx set to a ``measuring_mode`` rather than configured through its bytes
    says so there."""
    mode = (options or {}).get("measuring_mode")
    return stream_decoder(family, max_sentence=max_sentence,
                          measuring_mode=int(mode) if mode else None)


@dataclass
class Replay:
    """See the module docstring. ``devices`` maps each recorded device to its family."""

    cfg: FrameConfig
    route: LocalRoute | None
    vcu: VcuStateInput
    devices: Mapping[str, str]
    max_sentence: int = MAX_SENTENCE
    options: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    assembler: InputAssembler = field(init=False)
    decoders: dict[str, StreamDecoder] = field(init=False)
    state: FrameState = field(init=False)
    published: dict[str, int] = field(init=False)

    def __post_init__(self) -> None:
        lasers = sorted(d.removeprefix("lasers.") for d in self.devices if d.startswith("lasers."))
        self.assembler = InputAssembler(lasers, self.vcu)
        self.state = new_state(self.cfg, self.route)
        self.published = {}
        self.decoders = {}
        self._publish: dict[str, Callable[[Any], None]] = {}
        for device, family in self.devices.items():
            self.decoders[device] = recorded_decoder(family, self.max_sentence,
                                                     self.options.get(device))
            self._publish[device] = self._publisher(device)

    def _publisher(self, device: str) -> Callable[[Any], None]:
        a = self.assembler
        if device == "gps":
            sink: Callable[[Any], None] = a.on_fix
        elif device == "roads":
            sink = a.on_roads
        else:
            name = device.removeprefix("lasers.")

            def sink(scan: Any) -> None:
                a.on_scan(name, scan)

        def publish(msg: Any) -> None:
            self.published[device] = self.published.get(device, 0) + 1
            sink(msg)

        return publish

    def feed(self, record: Record) -> FrameCheck | None:
        """One record, in the recording's order; a :class:`FrameCheck` for a tick."""
        if isinstance(record, Chunk):
            dec = self.decoders.get(record.device)
            if dec is not None:
                self._published(record.device, dec, dec.feed(record.data, record.t))
        elif isinstance(record, SessionEvent):
            dec = self.decoders.get(record.device)
            if dec is not None:
                self._published(record.device, dec, dec.session(record.kind, record.value))
        elif isinstance(record, CanFrame):
            if record.direction == "rx" and not record.error:
                self.vcu.on_frame(record.arbitration_id, record.extended, record.data, record.t)
            elif record.direction == "tx" and not record.extended:
                self.vcu.on_sent(record.arbitration_id, record.data, record.t)
        else:
            return self._tick(record)
        return None

    def _published(self, device: str, dec: StreamDecoder, events: list[Event]) -> None:
        kind, publish = dec.message, self._publish[device]
        for ev in events:
            if type(ev) is kind:
                publish(ev)

    def _tick(self, tick: Tick) -> FrameCheck:
        if tick.inputs is None:
            return FrameCheck(tick.frame, tick.tick_s, False, ["the run's snapshot failed"],
                              tick.step, None, False, tick.overrun)
        faults = dict(tick.inputs.get("faults") or {})
        inputs = self.assembler.snapshot(float(tick.inputs["now_s"]), faults)
        diff = digest_difference(tick.inputs, digest(inputs))
        replayed: Command | None
        try:
            replayed, self.state, _ = step(inputs, self.state, self.cfg)
        except Exception:  # the run's process starts afresh after a failed frame: so does this
            replayed = None
            self.state = new_state(self.cfg, self.route)
        return FrameCheck(tick.frame, tick.tick_s, not diff, diff, tick.step, replayed,
                          _same(tick.step, replayed), tick.overrun)

    def run(self, records: Iterable[Record]) -> Iterator[FrameCheck]:
        for r in records:
            got = self.feed(r)
            if got is not None:
                yield got
