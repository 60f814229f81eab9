"""A device's stream decoder: session events and bytes with receive times in, what the device
publishes out; pure, as h11 and wsproto write a protocol.

A decoder is given what a driver hears of its device, in order:

- :meth:`StreamDecoder.feed`: a chunk read and the host time it was received;
- :meth:`StreamDecoder.session` with the session's events as the device lifecycle's tap hears
  them (:class:`drivers.lifecycle.Tap`): ``open`` (a new connection: framers, counters and the
  duplicate check start afresh), ``state`` (the driver's state: a stream is published only
  once the session streams), ``baud`` (the line changed speed: what was half read at the old
  one is noise), ``expire`` (the driver gave up on a partial telegram: the line went quiet),
  ``dialect`` (a CoLa driver speaks the other dialect for a while);

and returns, from each call, the events it gives, in stream order: the messages the device
publishes (scans, fixes, road centroids: instances of the decoder's :attr:`message` type) and
what else the driver needs (:class:`DeviceStatus`, :class:`Withheld`, the set-up answers of its
family). What it did not publish and why is counted in :attr:`StreamDecoder.rejects`, by the
reasons ``augv decode`` prints.

Because the driver, the replay of a recording, the fast simulation, ``augv decode`` and
``augv convert`` all run these same objects on the same calls, they publish the same messages:
the rules of what a device publishes are written here once.

A decoder made with ``file=True`` reads a file of bytes whose session is not known (``augv
decode``, ``augv convert``): every telegram is read as if the device streamed, and a refusal
does not end the stream.
"""

from __future__ import annotations

import abc
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

Event = Any
"""What a decoder gives: a published message, or one of the events of this module or of the
decoder's family."""


@dataclass(frozen=True, slots=True)
class DeviceStatus:
    """The device status a telegram carried, for the driver's health (``level`` ``ok``,
    ``warning`` or ``fault``; ``raw`` as the device sent it, for the log)."""

    level: str
    meaning: str
    raw: str


@dataclass(frozen=True, slots=True)
class Withheld:
    """A scan not published: the device said it was at fault when it measured it. It still
    proves the stream alive."""

    scan: Any


class StreamDecoder(abc.ABC):
    """One device's decoding (see the module docstring)."""

    family: ClassVar[str]
    message: ClassVar[type]
    """The type of what it publishes."""

    def __init__(self, *, file: bool = False) -> None:
        self.file = file
        self.in_session = False
        self._rejects: Counter[str] = Counter()

    # --- what it is given ---------------------------------------------------------------------

    @abc.abstractmethod
    def feed(self, data: bytes, t: float) -> list[Event]:
        """A chunk of bytes received at host time ``t``."""

    def session(self, kind: str, value: str = "") -> list[Event]:
        """A session event as the lifecycle's tap hears it (``kind``, ``value``); kinds the
        decoder has no use for (``error``) change nothing."""
        handler = self._SESSION.get(kind)
        return [] if handler is None else handler(self, value)

    def open(self) -> list[Event]:
        self.in_session = True
        return self._open()

    def state(self, state: str) -> list[Event]:
        out: list[Event] = []
        if state == "closed" and self.in_session:
            self.in_session = False
            out = self._closed()
        return out + self._state(state)

    def baud(self, baudrate: int) -> list[Event]:
        """The serial line changed speed: what was pending at the old one is dropped."""
        return self._baud(baudrate)

    def expire(self) -> list[Event]:
        """The driver gave up on the partial telegram it held (the line went quiet)."""
        return self._expire()

    def flush(self) -> list[Event]:
        """The end of a file: what is pending is given, or counted."""
        return []

    def messages(self, data: bytes, t: float) -> list[Any]:
        """:meth:`feed`, keeping the published messages only (the fast simulation's path)."""
        kind = self.message
        return [e for e in self.feed(data, t) if type(e) is kind]

    # --- what it counts ---------------------------------------------------------------------

    def reject(self, reason: str) -> None:
        """Count one input not published, for ``reason`` (a consumer's too: a record that
        could not be made)."""
        self._rejects[reason] += 1

    @property
    def rejects(self) -> dict[str, int]:
        """What was not published, by reason, since the decoder was made (every session)."""
        return dict(self._rejects)

    # --- what a family overrides --------------------------------------------------------------

    def _open(self) -> list[Event]:
        return []

    def _closed(self) -> list[Event]:
        return []

    def _state(self, state: str) -> list[Event]:
        return []

    def _baud(self, baudrate: int) -> list[Event]:
        return []

    def _expire(self) -> list[Event]:
        return []

    def _dialect(self, name: str) -> list[Event]:
        return []

    _SESSION: ClassVar[dict[str, Callable[[StreamDecoder, str], list[Event]]]] = {
        "open": lambda d, v: d.open(),
        "state": lambda d, v: d.state(v),
        "baud": lambda d, v: d.baud(int(v)),
        "expire": lambda d, v: d.expire(),
        "dialect": lambda d, v: d._dialect(v),
    }


def framer_rejects(old: Counter[str], framer: Any, own: Counter[str]) -> dict[str, int]:
    """A decoder's rejects: its framers' (the earlier sessions' kept in ``old``) and its own."""
    return dict(old + framer.rejects + own)
