"""The LMS2xx scanner's stream, as the LMS2xx driver publishes it.

- Scans are decoded in the measuring mode (13, 14 or 15 range bits) and with the real-time
  index bytes the scanner's newest configuration reply (0xF4/0xF7) of the set-up gave (a reply
  that comes while streaming answers nothing the driver asked: it is a stray);
  ``measuring_mode`` may be given where no such reply is in the bytes (a device set to its
  mode, not configured).
- A scan is published only while the session streams: once the answer to "start streaming"
  (a 0xA0 that accepts) came after the session reached ``starting``, or from a ``streaming``
  state. Before that a scan telegram is a stray of the set-up (the scanner still streaming while
  the driver stops it), given as a :class:`Reply` and not decoded.
- The status byte of every telegram is given as a :class:`~.base.DeviceStatus`; a scan whose
  status is a fault is :class:`~.base.Withheld`.
- A change of line speed (``baud``) and a new session (``open``) start the framer afresh; an
  ``expire`` gives up on the telegram the framer holds, as the driver does when the line went
  quiet (its bytes still hold whatever came with the newest read).
- Every other telegram (a set-up answer, a stray, a rejected scan) is a :class:`Reply`, after
  the ACK (:class:`~augv.core.protocols.lms2xx.Ack`) or NAK that came before it.

A file (``file=True``, ``augv decode``) is read as if the scanner streamed throughout; a mode
given is used throughout, else the first configuration reply in the file applies from its start
(telegrams are held until it comes, or until :meth:`~.base.StreamDecoder.flush`, which applies
:data:`~augv.core.protocols.lms2xx.DEFAULT_MEASURING_MODE`, the shared recordings' mode) and each
later one from where it comes.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from augv.core.log import get_logger
from augv.core.protocols import lms2xx as L
from augv.core.protocols.scan import Scan
from augv.core.streams.base import DeviceStatus, Event, StreamDecoder, Withheld, framer_rejects

log = get_logger(__name__)

SCAN_REPLY = L.CMD_GET_SCAN + 0x80
CONFIG_REPLIES = (L.CMD_CONFIG_READ + 0x80, L.CMD_CONFIG_WRITE + 0x80)


@dataclass(frozen=True, slots=True)
class Reply:
    """A telegram that is not a published scan, and what it says (``None``: a scan telegram
    outside the stream, left undecoded)."""

    telegram: L.Telegram
    reply: L.Reply | None


_STATUS: dict[int, DeviceStatus] = {}


def device_status(status: int) -> DeviceStatus:
    """The :class:`DeviceStatus` of a status byte (one object per value)."""
    got = _STATUS.get(status)
    if got is None:
        level, meaning = L.status_meaning(status)
        got = _STATUS[status] = DeviceStatus(level, meaning, f"0x{status:02X}")
    return got


class Lms2xxStream(StreamDecoder):
    family = "lms2xx"
    message = Scan

    def __init__(self, measuring_mode: int | None = None, *, file: bool = False) -> None:
        super().__init__(file=file)
        self.framer = L.Framer()
        self._old: Counter[str] = Counter()
        self.measuring_mode = measuring_mode
        self.realtime_indices: bool | None = None
        self.follows_config = not (file and measuring_mode is not None)  # a mode given stays
        self.streaming = file
        self._starting = False
        self._last_t = 0.0  # the receive time of the newest chunk
        # a file whose mode is not known yet: its events wait for the first configuration reply
        self._held: list[tuple[L.FramerEvent, float]] | None = (
            [] if file and measuring_mode is None else None)

    @property
    def pending(self) -> int:
        """Bytes of a partial telegram held."""
        return self.framer.pending

    @property
    def rejects(self) -> dict[str, int]:
        return framer_rejects(self._old, self.framer, self._rejects)

    def expect_answer(self) -> None:
        """A request has just been written: the scanner's next 06/15 is its ACK/NAK (the
        driver's call; it changes how a lone 06/15 is read, never which telegrams are)."""
        self.framer.expect_answer()

    # --- the session --------------------------------------------------------------------------

    def _fresh_framer(self) -> None:
        self._old.update(self.framer.rejects)
        self.framer = L.Framer()

    def _open(self) -> list[Event]:
        self._fresh_framer()
        self.streaming, self._starting = self.file, False
        return []

    def _baud(self, baudrate: int) -> list[Event]:
        self._fresh_framer()  # the driver flushes its input at every change of speed
        return []

    def _state(self, state: str) -> list[Event]:
        if self.file:
            return []
        if state == "starting":
            # the driver sends "start streaming" now: the next 06/15 is its answer
            self.framer.expect_answer()
            self.streaming, self._starting = False, True
        elif state == "streaming":
            # the driver streams from now on (the answer to "start streaming" normally came
            # already; a device that is set, not started, says so only this way)
            self.streaming, self._starting = True, False
        else:
            self.streaming = self._starting = False
        return []

    def _expire(self) -> list[Event]:
        return self._handle(self.framer.expire(), self._last_t)

    def feed(self, data: bytes, t: float) -> list[Event]:
        self._last_t = t
        return self._handle(self.framer.feed(data), t)

    def flush(self) -> list[Event]:
        out = self._handle(self.framer.expire(), self._last_t)
        if self._held is not None:
            self.measuring_mode = L.DEFAULT_MEASURING_MODE
            out += self._release()
        return out

    # --- the telegrams ------------------------------------------------------------------------

    def _release(self) -> list[Event]:
        held, self._held = self._held or [], None
        out: list[Event] = []
        for ev, t in held:
            self._one(ev, t, out)
        return out

    def _handle(self, events: list[L.FramerEvent], t: float) -> list[Event]:
        out: list[Event] = []
        for ev in events:
            if self._held is not None:
                self._held.append((ev, t))
                if type(ev) is L.Telegram and ev.cmd in CONFIG_REPLIES:
                    conf = L.decode_reply(ev, t)
                    if type(conf) is L.ConfigReply:
                        self.measuring_mode = conf.measuring_mode
                        self.realtime_indices = conf.realtime_indices
                        out += self._release()
                continue
            self._one(ev, t, out)
        return out

    def _one(self, ev: L.FramerEvent, t: float, out: list[Event]) -> None:
        if type(ev) is not L.Telegram:
            out.append(ev)  # an ACK or a NAK
            return
        status = None if ev.status is None else device_status(ev.status)
        if status is not None:
            out.append(status)
        if not self.streaming:
            reply = None if ev.cmd == SCAN_REPLY else L.decode_reply(ev, t)
            self._take(reply)
            out.append(Reply(ev, reply))
            return
        try:
            msg = L.decode_reply(ev, t, self.measuring_mode, self.realtime_indices)
        except Exception as exc:  # a decoder bug must cost one telegram, not the stream
            self._rejects["decoder_error"] += 1
            log.exception("lms2xx_decoder_error", error=repr(exc))
            return
        if type(msg) is Scan:
            out.append(Withheld(msg) if status is not None and status.level == "fault" else msg)
            return
        if type(msg) is L.Rejected:
            self._rejects[msg.reason] += 1
        self._take(msg)
        out.append(Reply(ev, msg))

    def _take(self, reply: L.Reply | None) -> None:
        """What a reply teaches the stream: a configuration's measuring mode and real-time
        indices, the answer that starts the stream."""
        if type(reply) is L.ConfigReply:
            if self.follows_config and (self.file or not self.streaming):
                self.measuring_mode = reply.measuring_mode
                self.realtime_indices = reply.realtime_indices
        elif self._starting and type(reply) is L.ModeReply and reply.ok:
            self.streaming, self._starting = True, False
