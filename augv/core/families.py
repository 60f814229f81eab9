"""The device families, one registry: what each is called, the stream decoder that reads its
bytes, the records ``augv decode`` prints of them, and what a recording of it holds.

Every place that names the families takes them from here: ``augv decode``, ``augv record`` and
``augv convert`` (their ``FAMILY`` choices), the replay (a recorded device's decoder), the fast
simulation and the run recorder (each device's family), the recording's channels.

- ``nmea``: a GPS receiver (NMEA 0183);
- ``lms2xx``: a SICK LMS2xx on a serial line;
- ``cola-a``, ``cola-b``: a SICK LMS1xx/5xx/TiM speaking CoLa A or CoLa B over TCP (the
  configuration's ``protocol`` is the dialect: :func:`augv.core.protocols.cola.dialect`);
- ``roads``: the road-detection module's datagrams (no byte stream of its own: ``augv decode``
  does not read it).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from augv.core.protocols.cola.dialect import COLA_A, COLA_B, Dialect
from augv.core.protocols.nmea import MAX_SENTENCE
from augv.core.streams.base import StreamDecoder
from augv.core.streams.cola import ColaStream
from augv.core.streams.lms2xx import Lms2xxStream
from augv.core.streams.nmea import NmeaStream

DecodeStream = Callable[..., tuple[list[dict[str, object]], dict[str, int]]]
"""``decode(data: bytes) -> (records, rejects by reason)``: ``augv decode`` of a whole stream."""


@dataclass(frozen=True)
class Family:
    """One family. ``message`` is what its decoder publishes (``fix``, ``scan``, ``roads``: the
    decoded channel of a recording of it); ``records`` is ``module:function`` of its
    :data:`DecodeStream` (imported when asked for; empty: ``augv decode`` does not read it);
    ``device`` is the name a recording of one such device gets by default."""

    name: str
    make: Callable[..., StreamDecoder]
    message: str
    records: str = ""
    device: str = ""

    def stream(self, *, file: bool = False, **options: Any) -> StreamDecoder:
        """A new stream decoder (``file``: a file of bytes with no session known). Options a
        family does not take are ignored: ``max_sentence`` (nmea), ``measuring_mode``
        (lms2xx: a scanner set to its mode rather than configured through its bytes)."""
        return self.make(file=file, **options)

    def decoder(self) -> DecodeStream:
        """``augv decode``'s decoder of a whole stream (ImportError, AttributeError when its
        module or function is not there)."""
        if not self.records:
            raise ImportError(f"the {self.name} family has no augv decode records")
        module_name, func = self.records.split(":")
        return getattr(importlib.import_module(module_name), func)  # type: ignore[no-any-return]


def _nmea(*, file: bool = False, max_sentence: int = MAX_SENTENCE, **_: Any) -> StreamDecoder:
    return NmeaStream(max_sentence, file=file)


def _lms2xx(*, file: bool = False, measuring_mode: int | None = None, **_: Any) -> StreamDecoder:
    return Lms2xxStream(measuring_mode, file=file)


def _cola(d: Dialect) -> Callable[..., StreamDecoder]:
    def make(*, file: bool = False, **_: Any) -> StreamDecoder:
        return ColaStream(d, file=file)

    return make


def _roads(*, file: bool = False, **_: Any) -> StreamDecoder:
    # imported when asked for: augv.core.roads needs numba (1.7 s to import), which augv
    # decode and the other families never do
    from augv.core.streams.roads import RoadStream

    return RoadStream(file=file)


_RECORDS = "augv.core.protocols.records"
FAMILIES: dict[str, Family] = {
    f.name: f for f in (
        Family("nmea", _nmea, "fix", f"{_RECORDS}:decode_nmea", "gps"),
        Family("lms2xx", _lms2xx, "scan", f"{_RECORDS}:decode_lms2xx", "laser"),
        Family(COLA_A.family, _cola(COLA_A), "scan", f"{_RECORDS}:decode_cola_a", "laser"),
        Family(COLA_B.family, _cola(COLA_B), "scan", f"{_RECORDS}:decode_cola_b", "laser"),
        Family("roads", _roads, "roads"),
    )
}
GPS = "nmea"
ROADS = "roads"


def family(name: str) -> Family:
    """The family called ``name``; ValueError naming the families there are."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(
            f"no device family {name!r}: allowed are {', '.join(FAMILIES)}") from None


def byte_families() -> list[str]:
    """The families ``augv decode``, ``augv record`` and ``augv convert`` read: those with a
    byte stream of their own, in the registry's order."""
    return [f.name for f in FAMILIES.values() if f.records]


def stream_decoder(name: str, *, file: bool = False, **options: Any) -> StreamDecoder:
    """A new stream decoder of the family ``name`` (:meth:`Family.stream`)."""
    return family(name).stream(file=file, **options)


def run_devices(lasers: Mapping[str, str], roads: bool) -> dict[str, str]:
    """The devices of a run, each with its family: the GPS, each scanner (``lasers``: name ->
    family), the road datagrams if the run takes them."""
    out = {"gps": GPS, **{f"lasers.{name}": fam for name, fam in sorted(lasers.items())}}
    if roads:
        out["roads"] = ROADS
    return out
