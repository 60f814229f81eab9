"""Reading and writing the files a command is given, with errors an operator can act on.

One rule for every command: a path the user gave that cannot serve (missing, a directory where
a file is expected, a folder that does not exist, no permission, a read-only file system) is a
usage error, :class:`~augv.core.errors.InputError`, exit status 2, naming the option and the
path; a machine that fails an otherwise good request (disk full, I/O error) is an
:class:`~augv.core.errors.AugvError`, exit status 1. Outputs are checked before the work that
produces them, so a long computation is not lost to a typo in ``--out``.
"""

from __future__ import annotations

import errno
import os
import sys
from pathlib import Path

from augv.core.errors import AugvError, InputError

# errno values that mean "this path cannot be used", as opposed to "the machine failed".
_USAGE = {
    errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EACCES, errno.EPERM, errno.EROFS,
    errno.EEXIST, errno.ENAMETOOLONG, errno.ELOOP, errno.EINVAL,
}


def _label(path: str | Path, option: str | None) -> str:
    return f"{option} {path}" if option else str(path)


def os_error(exc: OSError, path: str | Path, option: str | None, doing: str) -> AugvError:
    """The error to raise for ``exc``, met while ``doing`` ("read", "written") ``path``."""
    reason = exc.strerror or str(exc)
    if isinstance(exc, FileNotFoundError) and doing == "read":
        reason = "no such file"
    elif isinstance(exc, IsADirectoryError):
        reason = "is a directory, not a file"
    cls = InputError if exc.errno in _USAGE else AugvError
    return cls(f"{_label(path, option)}: cannot be {doing}: {reason}")


def read_input(path: str | Path, what: str = "file", option: str | None = None) -> bytes:
    """The bytes of ``path`` (``-``: standard input)."""
    if str(path) == "-":
        return sys.stdin.buffer.read()
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{_label(path, option)}: is a directory, not a {what}")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise os_error(exc, path, option, "read") from None


def check_output(path: str | Path, option: str) -> Path:
    """Refuse, before any work, an output path that cannot be written: a directory, a missing
    or unwritable folder. The file itself is not created here."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option} {p}: is a directory; give a file name")
    parent = p.parent
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise InputError(f"{option} {p}: cannot be written: the folder {parent} {what}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{option} {p}: cannot be written: no permission to write in {parent}")
    return p


def write_output(path: str | Path, data: bytes, option: str) -> None:
    """Write ``data`` to ``path`` (exactly that name: nothing appended)."""
    p = check_output(path, option)
    try:
        with p.open("wb") as fh:
            fh.write(data)
    except OSError as exc:
        raise os_error(exc, p, option, "written") from None


def output_dir(path: str | Path, option: str) -> Path:
    """Create the folder ``path`` if needed (with its parents) and check it can be written."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option} {p}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise os_error(exc, p, option, "created") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{option} {p}: cannot be written: no permission")
    return p
