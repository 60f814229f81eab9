"""The CoLa dialect of a scanner, chosen once: CoLa A or CoLa B as one object.

A configuration names its scanner's ``protocol`` (``"a"`` or ``"b"``); :func:`dialect` turns that
into a :class:`Dialect`, as cantools picks a format module by name, and everything that depends
on the dialect takes that object instead of asking which one it is: its framer, its parser, how
a request or answer is written (:class:`~.telegram.Arg` for each argument), how a device
refuses (``sFA``), how a scan is written (the simulator, the benchmarks), the value of
``sWN EIHstCola`` that selects it on a device, and the other one (a device found speaking it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from augv.core.protocols.cola import a, b
from augv.core.protocols.cola.encoder import (
    ScanContent,
    ScanLayout,
    TimeBlock,
    encode_scandata_a,
    encode_scandata_b,
)
from augv.core.protocols.cola.telegram import Arg, ColaError, Telegram

Framer = a.FramerA | b.FramerB


@dataclass(frozen=True, eq=False)
class Dialect:
    """One CoLa dialect (see the module docstring). ``name`` is the configuration's value."""

    name: str
    eihstcola: int
    """``sWN EIHstCola`` values: 0 CoLa A, 1 CoLa B (the real LMS111 session writes 1 while
    it speaks CoLa B)."""
    framer: Callable[[], Framer]
    parse: Callable[[bytes], Telegram | ColaError | None]
    _request: Callable[[str, str, Sequence[Arg]], bytes]
    error: Callable[[int], bytes]
    """A device's ``sFA <code>``, framed."""
    _scandata: Callable[[ScanContent], bytes]

    @property
    def family(self) -> str:
        """The protocol family of its bytes (``augv decode``, recordings): ``cola-a``/``cola-b``."""
        return f"cola-{self.name}"

    @property
    def label(self) -> str:
        """``CoLa A`` / ``CoLa B``, for messages."""
        return f"CoLa {self.name.upper()}"

    @property
    def other(self) -> Dialect:
        """The other dialect (a device found speaking it on the configured port)."""
        return COLA_B if self is COLA_A else COLA_A

    def request(self, kind: str, name: str, *args: Arg) -> bytes:
        """A telegram ``kind name args...``, framed: a host's request or a device's answer."""
        return self._request(kind, name, args)

    def scandata(
        self,
        layout: ScanLayout,
        ranges_m: np.ndarray,
        telegram_counter: int,
        scan_counter: int,
        t_start_us: int,
        t_tx_us: int,
        rssi: np.ndarray | None = None,
        time_block: TimeBlock | None = None,
        name: str | None = None,
        kind: str = "sSN",
        *,
        status: tuple[int, int] = (0, 0),
        comment: str | None = None,
    ) -> bytes:
        """An LMDscandata telegram, framed (:class:`.encoder.ScanContent` says what each
        argument is)."""
        return self._scandata(ScanContent(
            layout, ranges_m, telegram_counter, scan_counter, t_start_us, t_tx_us, rssi,
            time_block, name, kind, status, comment))


COLA_A = Dialect("a", 0, a.FramerA, a.parse_a, a.request, a.error, encode_scandata_a)
COLA_B = Dialect("b", 1, b.FramerB, b.parse_b, b.request, b.error, encode_scandata_b)
DIALECTS: dict[str, Dialect] = {d.name: d for d in (COLA_A, COLA_B)}


def dialect(protocol: str) -> Dialect:
    """The dialect a configuration's ``protocol`` names (``"a"`` or ``"b"``)."""
    try:
        return DIALECTS[protocol]
    except KeyError:
        raise ValueError(
            f"CoLa protocol {protocol!r} is not one: allowed are {', '.join(DIALECTS)}"
        ) from None


def by_eihstcola(value: int) -> Dialect | None:
    """The dialect an ``sWN EIHstCola`` value selects, or None for a value none does."""
    return next((d for d in DIALECTS.values() if d.eihstcola == value), None)
