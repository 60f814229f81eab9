"""CAN log files of any format python-can reads, with errors an operator can act on.

The format follows the suffix (``.log`` candump, ``.asc``, ``.blf``, ``.csv``, ``.db``, ``.trc``,
``.mf4``; text formats also ``.gz``). A file that is not in the format its name promises is bad
input (:class:`~augv.core.errors.InputError`, exit status 2); a format whose optional reader is
not installed (MF4 needs asammdf) is a failure of the installation (exit status 1).
"""

from __future__ import annotations

import re
import sqlite3
import struct
from collections.abc import Iterator
from pathlib import Path

import can

from augv.core.errors import AugvError, InputError

# python-can's readers by suffix, and what to call each format in a message.
FORMATS = {
    ".log": "candump", ".asc": "Vector ASC", ".blf": "Vector BLF", ".csv": "CSV",
    ".db": "SQLite", ".trc": "PCAN TRC", ".mf4": "ASAM MDF4",
}
# What python-can's readers raise on a file that is not in the format its suffix names: their
# own parse errors, and whatever the text, binary, gzip and sqlite layers below them raise.
NOT_THE_FORMAT = (
    ValueError, IndexError, KeyError, struct.error, EOFError, OSError, sqlite3.Error,
    can.io.blf.BLFParseError,
)
_CANDUMP_LINE = re.compile(rb"^\(\d+\.\d+\) \S+ [0-9A-Fa-f]{3,8}#")


def suffix(path: Path) -> str:
    name = path.name[:-3] if path.name.endswith(".gz") else path.name
    return Path(name).suffix.lower()


def kind(path: Path) -> str:
    """The format's name for messages: "candump", "Vector BLF"."""
    return FORMATS.get(suffix(path), "CAN")


def format_hint(path: Path) -> str:
    """What to do with a file that gave no frames: rename a candump log that is not ``.log``."""
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return ""
    first = next((line for line in head.splitlines() if line.strip()), b"")
    if _CANDUMP_LINE.match(first) and suffix(path) != ".log":
        return "; it looks like a candump log: those are read from a file named .log"
    return ""


def open_log(path: Path) -> can.LogReader:
    """python-can's reader for ``path``, or the error to report; stop() it when done."""
    if path.is_dir():
        raise InputError(f"{path}: is a directory, not a CAN log")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if suffix(path) not in FORMATS:
        known = ", ".join(f"{k} ({v})" for k, v in FORMATS.items())
        raise InputError(f"{path}: unknown CAN log format {suffix(path) or '(no suffix)'!r}: "
                         f"known are {known}, the text ones optionally .gz")
    try:
        return can.LogReader(str(path))
    except NotImplementedError as exc:  # a reader whose optional package is not installed
        raise AugvError(f"{path}: cannot be read here: {exc}") from None
    except NOT_THE_FORMAT as exc:
        raise InputError(f"{path}: not a readable {kind(path)} log: {exc}") from None


def frames(path: Path) -> Iterator[can.Message]:
    """Every frame of the log; an InputError when the file turns out not to be in its format,
    or holds no frame at all."""
    reader = open_log(path)
    count = 0
    try:
        for msg in reader:
            count += 1
            yield msg
    except NOT_THE_FORMAT as exc:
        raise InputError(
            f"{path}: not a readable {kind(path)} log after {count} frames: {exc}"
        ) from None
    finally:
        reader.stop()
    if not count:
        raise InputError(
            f"{path}: no CAN frames read as {kind(path)} (the format follows the suffix)"
            + format_hint(path)
        )
