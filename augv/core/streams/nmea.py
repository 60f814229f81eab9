"""The GPS receiver's stream: every fix the NMEA decoder gives, as the GPS driver publishes it.

A fix with ``revision > 0`` refines one already given (a sentence of its cycle came late). At a
session's end (``closed``) the cycle still open is given and what was learnt about the receiver
forgotten; at a change of line speed the partial line is dropped (noise at the old rate). A file
(``file=True``: gpsd's logs, recordings) may hold ``#`` comment lines.
"""

from __future__ import annotations

from augv.core.protocols.nmea import MAX_SENTENCE, GpsFix, NmeaDecoder
from augv.core.streams.base import Event, StreamDecoder


class NmeaStream(StreamDecoder):
    family = "nmea"
    message = GpsFix

    def __init__(self, max_sentence: int = MAX_SENTENCE, *, file: bool = False) -> None:
        super().__init__(file=file)
        self.decoder = NmeaDecoder(max_sentence, comments=file)

    @property
    def sentences(self) -> int:
        """Checksum-valid sentences framed so far: proof of the right line speed."""
        return self.decoder.sentences

    @property
    def rejects(self) -> dict[str, int]:
        return dict(self.decoder.rejects)

    def feed(self, data: bytes, t: float) -> list[Event]:
        return self.decoder.feed(data, t)  # type: ignore[return-value]

    def flush(self) -> list[Event]:
        return self.decoder.flush()  # type: ignore[return-value]

    def _closed(self) -> list[Event]:
        out = self.decoder.flush()
        self.decoder.reset()
        return out  # type: ignore[return-value]

    def _baud(self, baudrate: int) -> list[Event]:
        self.decoder.framer.reset()
        return []
