"""CoLa A, the ASCII dialect: framing, parsing, numbers and writing requests.

``02 <ASCII tokens separated by single spaces> 03``, numbers in hex (or signed decimal with a
leading + or -). It has no checksum: a scan telegram is checked by its field count.
"""

from __future__ import annotations

import re
import struct
from collections import Counter
from collections.abc import Sequence

import numpy as np

from augv.core.protocols.cola.telegram import MAX_PAYLOAD, Arg, BadScan, ColaError, Telegram

STX = 0x02
ETX = 0x03


class FramerA:
    """STX..ETX framer. Bytes outside a frame are garbage; an STX inside a frame means the
    previous frame was cut short (counted truncated) and a new one starts."""

    def __init__(self, max_len: int = MAX_PAYLOAD) -> None:
        self.max_len = max_len
        self._buf = bytearray()
        self._in_frame = False
        self.rejects: Counter[str] = Counter()

    def feed(self, data: bytes | bytearray) -> list[bytes]:
        out: list[bytes] = []
        buf = self._buf
        i = 0
        n = len(data)
        while i < n:
            if not self._in_frame:
                j = data.find(STX, i)
                if j < 0:
                    self.rejects["garbage"] += n - i
                    break
                if j > i:
                    self.rejects["garbage"] += j - i
                self._in_frame = True
                buf.clear()
                i = j + 1
                continue
            j_etx = data.find(ETX, i)
            j_stx = data.find(STX, i)
            if j_stx >= 0 and (j_etx < 0 or j_stx < j_etx):
                self.rejects["truncated"] += 1
                buf.clear()
                i = j_stx + 1
                continue
            end = n if j_etx < 0 else j_etx
            buf += data[i:end]
            if len(buf) > self.max_len:
                self.rejects["length"] += 1
                buf.clear()
                self._in_frame = False
                i = end
                continue
            if j_etx < 0:
                break
            out.append(bytes(buf))
            buf.clear()
            self._in_frame = False
            i = j_etx + 1
        return out

    def flush(self) -> None:
        """End of input: a frame still open is truncated."""
        if self._in_frame:
            self.rejects["truncated"] += 1
        self._in_frame = False
        self._buf.clear()


def encode_a(kind: str, name: str, *args: str | int) -> bytes:
    """``02 kind name args... 03``; ints are written in hex, as the device writes them."""
    parts = [kind, name] + [format(a, "X") if isinstance(a, int) else a for a in args]
    return b"\x02" + " ".join(parts).encode("ascii") + b"\x03"


def request(kind: str, name: str, args: Sequence[Arg] = ()) -> bytes:
    """A telegram with typed arguments: numbers as their ``a_format`` says, a text as its hex
    length and the text (which may hold spaces)."""
    toks: list[str] = []
    for a in args:
        if a.code == "s":
            toks += [format(len(str(a.value).encode("latin-1")), "X"), str(a.value)]
        else:
            toks.append(format(a.value, a.a_format))
    return encode_a(kind, name, *toks)


def error(code: int) -> bytes:
    """A device's ``sFA <code>`` refusal."""
    return b"\x02" + f"sFA {code:X}".encode() + b"\x03"


def parse_a(payload: bytes) -> Telegram | ColaError | None:
    """CoLa A payload (between STX and ETX) -> telegram, or None if it is not CoLa A text."""
    toks = payload.split(b" ")
    if not toks or len(toks[0]) != 3 or not toks[0].isalpha():
        return None
    kind = toks[0].decode("ascii")
    if kind == "sFA":
        if len(toks) != 2:
            return None
        code = parse_number(toks[1])
        return None if code is None else ColaError(code)
    if len(toks) < 2 or not toks[1]:
        return None
    try:
        name = toks[1].decode("ascii")
    except UnicodeDecodeError:
        return None
    return Telegram(kind, name, tuple(toks[2:]), payload)


# CoLa A numbers: up to 8 hex digits (a u32), or a sign and up to 10 decimal digits. Python's
# int() would also take "0x", "_", surrounding whitespace and any length.
_NUMBER = re.compile(rb"[0-9A-Fa-f]{1,8}|[+-][0-9]{1,10}")
_HEX8 = re.compile(rb"[0-9A-Fa-f]{8}")
_HEX_DIGIT = np.full(256, 255, np.uint8)  # character -> hex digit value, 255 for a non-digit
for _i, _c in enumerate(b"0123456789ABCDEF"):
    _HEX_DIGIT[_c] = _i
    _HEX_DIGIT[bytes([_c]).lower()[0]] = _i
_POW16 = 16 ** np.arange(8, dtype=np.int64)


def parse_hex_run(toks: tuple[bytes, ...] | list[bytes]) -> np.ndarray | None:
    """Tokens of 1 to 8 hex digits each -> int64 array, or None if any is not one. Vectorised
    (the channel values are most of a telegram): digits by table look-up, each weighted by its
    power of 16 from the token's end, summed per token."""
    n = len(toks)
    if n == 0:
        return np.zeros(0, np.int64)
    lens = np.fromiter(map(len, toks), np.int64, n)
    if lens.min() < 1 or lens.max() > 8:
        return None
    digits = _HEX_DIGIT[np.frombuffer(b"".join(toks), np.uint8)]
    if digits.max() == 255:
        return None
    ends = np.cumsum(lens)
    starts = ends - lens
    # power of each character: characters left in its token after it
    pos = np.repeat(ends - 1, lens) - np.arange(int(ends[-1]))
    return np.add.reduceat(digits.astype(np.int64) * _POW16[pos], starts)


def parse_number(tok: bytes) -> int | None:
    """A CoLa A number token -> int, or None if it is not one."""
    if _NUMBER.fullmatch(tok) is None:
        return None
    if tok[:1] in (b"+", b"-"):
        return int(tok, 10)
    return int(tok, 16)



class Tokens:
    """A telegram's CoLa A argument tokens, read in order; a token that is not what is read
    for raises BadScan."""

    __slots__ = ("i", "toks")

    def __init__(self, toks: tuple[bytes, ...]) -> None:
        self.toks = toks
        self.i = 0

    def take(self) -> bytes:
        if self.i >= len(self.toks):
            raise BadScan("field_count")
        t = self.toks[self.i]
        self.i += 1
        return t

    def num(self) -> int:
        v = parse_number(self.take())
        if v is None:
            raise BadScan("syntax")
        return v

    def u32(self) -> int:
        v = self.num()
        if not 0 <= v <= 0xFFFFFFFF:
            raise BadScan("syntax")
        return v

    def i32(self) -> int:
        t = self.take()
        v = parse_number(t)
        if v is None:
            raise BadScan("syntax")
        if t[:1] not in (b"+", b"-") and v >= 0x80000000:
            v -= 1 << 32
        if not -0x80000000 <= v <= 0x7FFFFFFF:
            raise BadScan("syntax")
        return v

    def real(self) -> float:
        t = self.take()
        if _HEX8.fullmatch(t) is None:
            raise BadScan("syntax")
        return struct.unpack(">f", bytes.fromhex(t.decode("ascii")))[0]

    def string(self) -> str:
        """A length-prefixed string that may contain spaces: join tokens until the length."""
        n = self.num()
        if n < 0 or n > MAX_PAYLOAD:
            raise BadScan("syntax")
        if n == 0:
            return ""  # an empty string has no token of its own
        parts: list[bytes] = []
        got = -1
        while got < n:
            t = self.take()
            parts.append(t)
            got += len(t) + 1
        if got != n:
            raise BadScan("field_count")
        return b" ".join(parts).decode("latin-1")

    def values(self, n: int) -> np.ndarray:
        end = self.i + n
        if end > len(self.toks):
            raise BadScan("field_count")
        vals = parse_hex_run(self.toks[self.i : end])
        if vals is None:
            raise BadScan("syntax")
        self.i = end
        return vals

