"""The drivers' decoding, as pure stream decoders a replay runs over recorded bytes.

Each device's driver (:mod:`drivers.gps`, :mod:`drivers.lms2xx`, :mod:`drivers.cola`) feeds the
chunks it reads to a pure decoder and publishes what comes out, stamped with the receive time of
the chunk that completed it. A recording keeps those chunks with those times and the session's
events (the transport opened, the state changed); the decoders here take the same three calls
and publish what the driver published:

- :meth:`StreamDecoder.open`: a new session (each driver starts its framer, counters and
  duplicate check afresh);
- :meth:`StreamDecoder.state`: the driver's state changed (``closed`` after a session ends:
  the GPS decoder's partial cycle is flushed, as the driver's ``_closed`` does);
- :meth:`StreamDecoder.feed`: a chunk and its receive time.

What makes a message *published* follows the driver: an LMS2xx scan only once the reply to
"start streaming" has come after the session reached ``starting`` (until then a scan is a stray
telegram of the set-up), a CoLa scan only after the ``sEA LMDscandata`` answer of the session
(every earlier telegram is an answer to the set-up), and never the same CoLa telegram twice.
A scan whose device status is a fault is withheld, as the drivers withhold it. A serial line's
change of speed (a recorded ``baud`` event) starts the framer afresh, as the drivers do. What an
LMS2xx driver does on its own clock, giving up on a telegram cut short when the line has gone
quiet, cannot be read from the bytes: the driver's tap records it (an ``expire`` event) and the
decoder gives up on the telegram at that point of the stream.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from augv.core.protocols import cola as C
from augv.core.protocols import lms2xx as L
from augv.core.protocols.nmea import NmeaDecoder
from augv.core.protocols.scan import CounterUnwrapper, Scan
from augv.core.roads import RoadCentroids, RoadRejection, parse_road_centroids


class StreamDecoder(abc.ABC):
    """One device's decoding; ``publish`` is called with each message the driver published."""

    def __init__(self, publish: Callable[[Any], None]) -> None:
        self.publish = publish
        self.sessions = 0
        self.in_session = False

    def open(self) -> None:
        self.sessions += 1
        self.in_session = True
        self._open()

    def state(self, state: str) -> None:
        if state == "closed" and self.in_session:
            self.in_session = False
            self._closed()
        self._state(state)

    def baud(self, baudrate: int) -> None:
        """The serial line changed speed: what was pending at the old one is dropped."""
        self._baud(baudrate)

    def expire(self) -> None:
        """The driver gave up on the partial telegram it held (the line went quiet)."""
        self._expire()

    @abc.abstractmethod
    def feed(self, data: bytes, t: float) -> None: ...

    def _open(self) -> None:  # noqa: B027 - a hook: most decoders start nothing afresh
        pass

    def _closed(self) -> None:  # noqa: B027 - a hook
        pass

    def _state(self, state: str) -> None:  # noqa: B027 - a hook
        pass

    def _baud(self, baudrate: int) -> None:  # noqa: B027 - a hook
        pass

    def _expire(self) -> None:  # noqa: B027 - a hook
        pass


class NmeaStream(StreamDecoder):
    """The GPS driver: every fix the NMEA decoder emits; at a session's end the partial cycle
    flushed, then the decoder reset."""

    def __init__(self, publish: Callable[[Any], None], max_sentence: int) -> None:
        super().__init__(publish)
        self.decoder = NmeaDecoder(max_sentence)

    def feed(self, data: bytes, t: float) -> None:
        for fix in self.decoder.feed(data, t):
            self.publish(fix)

    def _closed(self) -> None:
        for fix in self.decoder.flush():
            self.publish(fix)
        self.decoder.reset()

    def _baud(self, baudrate: int) -> None:
        self.decoder.framer.reset()  # a partial line at the old rate is noise (the driver's rule)


class Lms2xxStream(StreamDecoder):
    """The LMS2xx driver's streaming: scans decoded in the measuring mode (and with the
    real-time indices) the scanner's last configuration reply gave, once the session is
    streaming; a scan whose status byte says the scanner is at fault is withheld, as the driver
    withholds it. ``measuring_mode`` may be given where no configuration reply is in the bytes
    (a simulated device that is set, not configured)."""

    def __init__(
        self, publish: Callable[[Any], None], measuring_mode: int | None = None
    ) -> None:
        super().__init__(publish)
        self.framer = L.Framer()
        self.measuring_mode = measuring_mode
        self.realtime_indices: bool | None = None
        self.streaming = False
        self._starting = False
        self._last_t = 0.0  # the receive time of the newest chunk

    def _open(self) -> None:
        self.framer = L.Framer()
        self.streaming = self._starting = False

    def _baud(self, baudrate: int) -> None:
        self.framer = L.Framer()  # the driver flushes its input at every change of speed

    def _state(self, state: str) -> None:
        if state == "starting":
            # the driver sends "start streaming" now: the next 06/15 is its answer
            self.framer.expect_answer()
            self._starting = True
        elif state == "streaming":
            # the driver streams from now on (the answer to "start streaming" has normally
            # been seen already; a device that is set, not started, says so only this way)
            self.streaming, self._starting = True, False
        else:
            self.streaming = self._starting = False

    def _expire(self) -> None:
        # what the cut telegram's bytes still hold came with the newest read, as in the driver
        self._handle(self.framer.expire(), self._last_t)

    def feed(self, data: bytes, t: float) -> None:
        self._last_t = t
        self._handle(self.framer.feed(data), t)

    def _handle(self, events: list[L.FramerEvent], t: float) -> None:
        for ev in events:
            if not isinstance(ev, L.Telegram):
                continue
            if not self.streaming:
                self._setup(ev, t)
                continue
            if self.measuring_mode is None:
                continue  # the driver cannot stream without one
            msg = L.decode_reply(ev, t, self.measuring_mode, self.realtime_indices)
            if not isinstance(msg, Scan):
                continue
            if ev.status is not None and L.status_meaning(ev.status)[0] == "fault":
                continue
            self.publish(msg)

    def _setup(self, ev: L.Telegram, t: float) -> None:
        reply = L.decode_reply(ev, t)
        if isinstance(reply, L.ConfigReply) and L.range_bits(reply.measuring_mode) is not None:
            self.measuring_mode = reply.measuring_mode
            self.realtime_indices = reply.realtime_indices
        elif self._starting and isinstance(reply, L.ModeReply) and reply.ok:
            self.streaming = True
            self._starting = False


class ColaStream(StreamDecoder):
    """The CoLa driver's streaming: after the session's ``sEA LMDscandata`` (or its
    ``streaming`` state), every scan telegram not a repeat of the one before and whose device
    status is not a fault, with the u16 telegram counter and the u32 µs clock unwrapped per
    session."""

    def __init__(self, publish: Callable[[Any], None], protocol: str) -> None:
        super().__init__(publish)
        self.protocol = protocol
        self._open()

    def _open(self) -> None:
        self.framer: C.FramerA | C.FramerB = C.FramerA() if self.protocol == "a" else C.FramerB()
        self.tcount = CounterUnwrapper(16)
        self.clock_us = CounterUnwrapper(32)
        self.last_payload: bytes | None = None
        self.streaming = False

    def _parse(self, payload: bytes) -> C.Telegram | C.ColaError | None:
        return C.parse_a(payload) if self.protocol == "a" else C.parse_b(payload)

    def _state(self, state: str) -> None:
        # only the stream loop publishes: any other state (``stopping`` included) ends it
        self.streaming = state == "streaming"

    def feed(self, data: bytes, t: float) -> None:
        for payload in self.framer.feed(data):
            tg = self._parse(payload)
            if not self.streaming:
                if isinstance(tg, C.Telegram) and tg.kind == "sEA" and tg.name == "LMDscandata":
                    self.streaming = True
                continue
            if isinstance(tg, C.ColaError):
                self.streaming = False  # the driver ends the session on it
                continue
            if tg is None or not C.is_scandata(tg) or payload == self.last_payload:
                continue
            self.last_payload = payload
            try:
                sd = C.decode_telegram(tg)
                scan = sd.to_scan(t)
            except C.BadScan:
                continue
            if scan is None:
                continue
            extra = dict(scan.extra)
            extra["telegram_counter_unwrapped"] = self.tcount.update(sd.telegram_counter)
            extra["device_time_us_unwrapped"] = self.clock_us.update(sd.time_since_startup_us)
            if C.status_meaning(sd.status)[0] == "fault":
                continue  # withheld by the driver (after its counters moved on)
            self.publish(dataclasses.replace(scan, extra=extra))


class RoadStream(StreamDecoder):
    """The road-centroid socket: each accepted datagram."""

    def feed(self, data: bytes, t: float) -> None:
        got = parse_road_centroids(data, t)
        if isinstance(got, RoadCentroids):
            self.publish(got)
        else:
            assert isinstance(got, RoadRejection)


# --- a device's file, as ``augv decode`` reads one --------------------------------------------

_CONFIG_REPLIES = (L.CMD_CONFIG_READ + 0x80, L.CMD_CONFIG_WRITE + 0x80)


def decode_chunks(
    family: str, chunks: Iterable[tuple[float, bytes | None]]
) -> Iterator[Any]:
    """The messages of one device's recorded chunks ``(t, data)``, stamped with the time of the
    chunk that completed each; ``data`` None marks the end of a session (the device went away:
    a GPS cycle still open is flushed). No driver states are known here, so the decisions are
    ``augv decode``'s (:mod:`augv.core.protocols.records`): every fix; every LMS2xx scan, in the
    measuring mode of the stream's first configuration reply (the shared recordings' mode if it
    has none) and of each later one from where it comes; every CoLa scan telegram but a repeat
    of the one before. Yields :class:`~augv.core.protocols.nmea.GpsFix` or
    :class:`~augv.core.protocols.scan.Scan`."""
    items = list(chunks)
    if family == "nmea":
        nmea = NmeaDecoder()
        for t, data in items:
            if data is None:
                yield from nmea.flush()
                nmea.reset()
            else:
                yield from nmea.feed(data, t)
        yield from nmea.flush()
    elif family == "lms2xx":
        yield from _lms2xx_chunks(items)
    elif family in ("cola-a", "cola-b"):
        stream = ColaStream(lambda msg: None, family[-1])
        stream.streaming = True  # a file of scans: no set-up to wait for
        out: list[Scan] = []
        stream.publish = out.append
        for t, data in items:
            if data is not None:
                stream.feed(data, t)
                yield from out
                out.clear()
    else:
        raise ValueError(f"no decoder for family {family!r}")


def _lms2xx_chunks(items: list[tuple[float, bytes | None]]) -> Iterator[Any]:
    framer = L.Framer()
    timed: list[tuple[float, L.Telegram]] = []
    for t, data in items:
        if data is not None:
            timed += [(t, ev) for ev in framer.feed(data) if isinstance(ev, L.Telegram)]
    mode = L.DEFAULT_MEASURING_MODE
    for _, ev in timed:
        if ev.cmd in _CONFIG_REPLIES:
            conf = L.decode_reply(ev, 0.0)
            if isinstance(conf, L.ConfigReply):
                mode = conf.measuring_mode
                break
    for t, ev in timed:
        msg = L.decode_reply(ev, t, mode)
        if isinstance(msg, L.ConfigReply):
            mode = msg.measuring_mode
        elif isinstance(msg, Scan):
            yield msg
