"""A CoLa scanner's stream (LMS1xx/5xx/TiM), as the CoLa driver publishes it.

- Scans are published only while the session streams: after the ``sEA LMDscandata 1`` that
  answers "start streaming" in the session's ``starting`` state, or from a ``streaming`` state;
  every telegram before is an answer to the set-up, given as a :class:`Reply`. An ``sFA`` while
  streaming ends the stream (the driver ends the session on it).
- A scan telegram repeating the previous one's bytes is dropped (TCP captures carry
  duplicates: ``duplicate``).
- The u16 telegram counter and the u32 µs clock are unwrapped per session, in the scan's
  ``extra`` (``telegram_counter_unwrapped``, ``device_time_us_unwrapped``): a new connection
  may be to a device that rebooted, so they start again from the raw values.
- Each decoded scan telegram is given as its :class:`~augv.core.protocols.cola.ScanData`, its
  device status (:class:`~.base.DeviceStatus`), then the scan, or the scan
  :class:`~.base.Withheld` when the status is a fault.
- The dialect is the configuration's (:class:`~augv.core.protocols.cola.Dialect`); a
  ``dialect`` session event switches to the one named, with a fresh framer, until the next
  session (the driver probing or switching a device that speaks the other one).

What is not published is counted by reason: ``syntax`` (a frame neither dialect's parser
reads), ``duplicate``, ``no_distance``, ``decoder_error`` and the LMDscandata decoder's
reasons (``angle``, ``scale``, ``length``, ``syntax``, ``field_count``), and the framer's.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from augv.core.log import get_logger
from augv.core.protocols.cola import scandata
from augv.core.protocols.cola.device import first_uint, status_meaning
from augv.core.protocols.cola.dialect import Dialect, dialect
from augv.core.protocols.cola.telegram import BadScan, ColaError, Telegram
from augv.core.protocols.scan import CounterUnwrapper, Scan
from augv.core.streams.base import DeviceStatus, Event, StreamDecoder, Withheld, framer_rejects

log = get_logger(__name__)


@dataclass(frozen=True, slots=True)
class Reply:
    """A telegram that is not a scan of the stream: a set-up answer, a refusal, a stray."""

    telegram: Telegram | ColaError


_STATUS: dict[tuple[int, int], DeviceStatus] = {}


def device_status(status: tuple[int, int]) -> DeviceStatus:
    """The :class:`DeviceStatus` of LMDscandata's two status bytes (one object per value)."""
    got = _STATUS.get(status)
    if got is None:
        level, meaning = status_meaning(status)
        got = _STATUS[status] = DeviceStatus(level, meaning, f"{status[0]} {status[1]}")
    return got


def _starts_stream(tg: Telegram | ColaError) -> bool:
    return (type(tg) is Telegram and tg.kind == "sEA" and tg.name == "LMDscandata"
            and first_uint(tg) == 1)


class ColaStream(StreamDecoder):
    message = Scan

    def __init__(self, configured: Dialect, *, file: bool = False) -> None:
        super().__init__(file=file)
        self.configured = configured
        self.family = configured.family  # type: ignore[misc]
        self._old: Counter[str] = Counter()
        self.dialect = configured
        self.framer = configured.framer()
        self._fresh()

    @property
    def rejects(self) -> dict[str, int]:
        return framer_rejects(self._old, self.framer, self._rejects)

    def _use(self, d: Dialect) -> None:
        self._old.update(self.framer.rejects)
        self.dialect, self.framer = d, d.framer()

    def _fresh(self) -> None:
        self.tcount = CounterUnwrapper(16)
        self.clock_us = CounterUnwrapper(32)
        self.last_payload: bytes | None = None
        self.streaming, self._starting = self.file, False

    def _open(self) -> list[Event]:
        self._use(self.configured)
        self._fresh()
        return []

    def _dialect(self, name: str) -> list[Event]:
        self._use(dialect(name))
        return []

    def _state(self, state: str) -> list[Event]:
        if not self.file:
            # only the stream loop publishes: any other state (``stopping`` included) ends it
            self.streaming, self._starting = state == "streaming", state == "starting"
        return []

    def flush(self) -> list[Event]:
        self.framer.flush()
        return []

    def feed(self, data: bytes, t: float) -> list[Event]:
        out: list[Event] = []
        parse = self.dialect.parse
        for payload in self.framer.feed(data):
            tg = parse(payload)
            if tg is None:
                self._rejects["syntax"] += 1
            elif not self.streaming:
                if self._starting and _starts_stream(tg):
                    self.streaming, self._starting = True, False
                out.append(Reply(tg))
            elif type(tg) is ColaError or not scandata.is_scandata(tg):
                if type(tg) is ColaError and not self.file:
                    self.streaming = False  # the driver ends the session on it
                out.append(Reply(tg))
            elif payload == self.last_payload:
                self._rejects["duplicate"] += 1
            else:
                self.last_payload = payload
                self._scan(tg, t, out)
        return out

    def _scan(self, tg: Telegram, t: float, out: list[Event]) -> None:
        """One LMDscandata telegram: whatever goes wrong costs this telegram only."""
        try:
            sd = scandata.decode_telegram(tg)
            if sd.channel("DIST") is None:
                self._rejects["no_distance"] += 1
                return
            extra = {"telegram_counter_unwrapped": self.tcount.update(sd.telegram_counter),
                     "device_time_us_unwrapped": self.clock_us.update(sd.time_since_startup_us)}
            scan = sd.to_scan(t, extra)
        except BadScan as exc:
            self._rejects[str(exc.args[0])] += 1
            return
        except Exception as exc:  # a decoder bug must cost one telegram, not the stream
            self._rejects["decoder_error"] += 1
            log.exception("cola_decoder_error", error=repr(exc))
            return
        status = device_status(sd.status)
        out.append(sd)
        out.append(status)
        out.append(scan if status.level != "fault" else Withheld(scan))
