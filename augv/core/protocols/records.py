"""The decoder families of ``augv decode`` and ``augv bench decode``.

Each entry names a function ``decode_stream(data: bytes) -> tuple[list[dict], dict[str, int]]``
that decodes a whole recorded byte stream into JSON-ready records (schema in docs/decoding.md)
and counts of rejects by reason. Such a function never raises on device bytes.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

DecodeStream = Callable[[bytes], tuple[list[dict[str, object]], dict[str, int]]]

FAMILIES: dict[str, str] = {
    "nmea": "augv.core.protocols.nmea:decode_stream",
    "lms2xx": "augv.core.protocols.lms2xx:decode_stream",
    "cola-a": "augv.core.protocols.cola:decode_stream_a",
    "cola-b": "augv.core.protocols.cola:decode_stream_b",
}


def decoder(family: str) -> DecodeStream:
    module_name, func = FAMILIES[family].split(":")
    return getattr(importlib.import_module(module_name), func)
