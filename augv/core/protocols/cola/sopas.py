"""The SOPAS error codes a CoLa device answers with ``sFA <code>``: the device's words for why it
refused the last request."""

from __future__ import annotations

SOPAS_ERRORS: dict[int, str] = {
    0: "no error",
    1: "access denied (log in first)",
    2: "unknown method index",
    3: "unknown variable index",
    4: "local condition failed",
    5: "invalid data",
    6: "unknown error",
    7: "buffer overflow",
    8: "buffer underflow",
    9: "unknown type",
    10: "variable write access denied",
    11: "unknown command for name server",
    12: "unknown CoLa command",
    13: "method server busy",
    14: "flex array out of bounds",
    15: "unknown event index",
    16: "CoLa A value overflow",
    17: "CoLa A invalid character",
    18: "OSAI no message",
    19: "OSAI no answer message",
    20: "internal error",
    21: "hub address corrupted",
    22: "hub address decoding",
    23: "hub address exceeded",
    24: "hub address blank expected",
    25: "asynchronous methods are suppressed",
    32: "complex arrays not supported",
}
