"""What either CoLa dialect frames and parses into: a telegram, a refusal, a request's arguments.

A telegram is the command type (``sRN``, ``sRA``, ``sSN``, ``sEA``, ``sAN``, ``sMA``, ...), its
name and its arguments: CoLa A's tokens after the name, or CoLa B's binary bytes after it. An
``sFA <code>`` answer is a :class:`ColaError`. :class:`Arg` is one argument a host or a
simulated device writes, in a form either dialect encodes (:mod:`.dialect`).
"""

from __future__ import annotations

from dataclasses import dataclass

from augv.core.protocols.cola.sopas import SOPAS_ERRORS

# The largest scan, 5 echoes x 1141 points with RSSI, is about 57 KB in CoLa A (<= 5 characters
# a value) and 23 KB in CoLa B: a frame beyond 64 KiB is garbage, not a scan.
MAX_PAYLOAD = 64 * 1024


@dataclass(frozen=True, slots=True)
class Telegram:
    """A framed CoLa telegram: command type (sRA, sSN, sEA, sAN, sFA...), name and arguments:
    CoLa A tokens after the name, or the CoLa B binary bytes after the name."""

    kind: str
    name: str
    args: tuple[bytes, ...] | bytes
    payload: bytes


@dataclass(frozen=True, slots=True)
class ColaError:
    """``sFA code``: the device refused the last request."""

    code: int

    @property
    def meaning(self) -> str:
        return SOPAS_ERRORS.get(self.code, "unknown code")


class BadScan(Exception):
    """The telegram's arguments do not hold what was read for (reason in args[0]: ``syntax``,
    ``field_count``, ``length``, ``angle``, ``scale``)."""


@dataclass(frozen=True, slots=True)
class Arg:
    """One argument of a request or an answer, in a form either dialect writes: a number with
    its CoLa B width (``code``, a :mod:`struct` code: ``B``, ``H``, ``I``) and the way CoLa A
    writes it (``a_format``, a format spec: ``X`` hex, ``02X``, ``+d`` signed decimal), or a
    text (``code`` ``s``: CoLa A a hex length token and the text, CoLa B a u16 length and the
    bytes)."""

    code: str
    value: int | str
    a_format: str = "X"


def u8(value: int, a_format: str = "X") -> Arg:
    return Arg("B", value, a_format)


def u16(value: int, a_format: str = "X") -> Arg:
    return Arg("H", value, a_format)


def u32(value: int, a_format: str = "X") -> Arg:
    return Arg("I", value, a_format)


def text(value: str) -> Arg:
    return Arg("s", value)
