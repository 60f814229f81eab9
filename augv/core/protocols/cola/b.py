"""CoLa B, the binary dialect: framing, parsing and writing requests.

``02 02 02 02 | u32 BE payload length | payload | XOR of the payload``; the payload starts with
the ASCII command type and name, then binary big-endian arguments.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Sequence

import numpy as np

from augv.core.protocols.cola.telegram import MAX_PAYLOAD, Arg, ColaError, Telegram

B_MAGIC = b"\x02\x02\x02\x02"


class FramerB:
    """``02020202 | len | payload | xor`` framer. Frames are taken by their length (payloads
    may contain 02020202); an implausible length or a bad XOR drops one byte and hunts for the
    next magic, so a frame embedded in a corrupted one is still found."""

    def __init__(self, max_len: int = MAX_PAYLOAD) -> None:
        self.max_len = max_len
        self._buf = bytearray()
        self.rejects: Counter[str] = Counter()

    @property
    def pending(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes | bytearray) -> list[bytes]:
        out: list[bytes] = []
        buf = self._buf
        buf += data
        pos = 0
        while True:
            j = buf.find(B_MAGIC, pos)
            if j < 0:
                # keep a tail that may be the start of a magic
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) - pos >= k and buf[len(buf) - k :] == B_MAGIC[:k]:
                        keep = k
                        break
                if len(buf) - pos - keep:
                    self.rejects["garbage"] += len(buf) - pos - keep
                pos = len(buf) - keep
                break
            if j > pos:
                self.rejects["garbage"] += j - pos
                pos = j
            if len(buf) - pos < 8:
                break
            length = int.from_bytes(buf[pos + 4 : pos + 8], "big")
            if length < 3 or length > self.max_len:
                self.rejects["length"] += 1
                self.rejects["garbage"] += 1
                pos += 1
                continue
            total = 8 + length + 1
            if len(buf) - pos < total:
                break
            payload = bytes(buf[pos + 8 : pos + 8 + length])
            if xor(payload) != buf[pos + 8 + length]:
                self.rejects["checksum"] += 1
                self.rejects["garbage"] += 1
                pos += 1
                continue
            out.append(payload)
            pos += total
        del buf[:pos]
        return out

    def flush(self) -> None:
        if self._buf:
            self.rejects["truncated"] += 1
        self._buf.clear()


def xor(data: bytes | bytearray) -> int:
    if len(data) > 64:
        return int(np.bitwise_xor.reduce(np.frombuffer(data, np.uint8)))
    x = 0
    for b in data:
        x ^= b
    return x



def encode_b(kind: str, name: str, args: bytes = b"") -> bytes:
    payload = f"{kind} {name}".encode("ascii") + (b" " + args if args else b"")
    return frame(payload)


def frame(payload: bytes) -> bytes:
    """A payload framed: magic, length, the payload, its XOR."""
    return B_MAGIC + struct.pack(">I", len(payload)) + payload + bytes([xor(payload)])


def request(kind: str, name: str, args: Sequence[Arg] = ()) -> bytes:
    """A telegram with typed arguments: each number big-endian at its width, a text as a u16
    length and its bytes."""
    parts: list[bytes] = []
    for a in args:
        if a.code == "s":
            raw = str(a.value).encode("latin-1")
            parts.append(struct.pack(">H", len(raw)) + raw)
        else:
            parts.append(struct.pack(">" + a.code, a.value))
    return encode_b(kind, name, b"".join(parts))


def error(code: int) -> bytes:
    """A device's ``sFA <code>`` refusal (the code a u16)."""
    return frame(b"sFA " + struct.pack(">H", code))


def parse_b(payload: bytes) -> Telegram | ColaError | None:
    """CoLa B payload -> telegram, or None if it does not start with ``kind name``."""
    if len(payload) < 3 or not payload[:3].isalpha():
        return None
    try:
        kind = payload[:3].decode("ascii")
    except UnicodeDecodeError:
        return None
    if kind == "sFA":
        rest = payload[3:]
        if rest[:1] == b" ":
            rest = rest[1:]
        if not 1 <= len(rest) <= 2:
            return None
        return ColaError(int.from_bytes(rest, "big"))
    if payload[3:4] != b" ":
        return None
    end = payload.find(b" ", 4)
    name_b = payload[4:] if end < 0 else payload[4:end]
    args = b"" if end < 0 else payload[end + 1 :]
    try:
        name = name_b.decode("ascii")
    except UnicodeDecodeError:
        return None
    if not name:
        return None
    return Telegram(kind, name, args, payload)

