"""Reading and writing the files a command is given, with errors an operator can act on.

One rule for every command: a path the user gave that cannot serve (missing, a directory where
a file is expected, a folder that does not exist, no permission, a read-only file system) is a
usage error, :class:`~augv.core.errors.InputError`, exit status 2, naming the option and the
path; a machine that fails an otherwise good request (disk full, I/O error) is an
:class:`~augv.core.errors.AugvError`, exit status 1. Outputs are checked before the work that
produces them, so a long computation is not lost to a typo in ``--out``.

What a command writes, it writes by these rules, the same for every command:

- **nothing is overwritten or deleted without ``--force``**: an output file that exists, or a
  folder that already holds a file the command would write there (an earlier run's), is refused,
  naming it and ``--force`` (:func:`check_output`, :func:`output_dir`);
- **an output is never an input**: a file given as both is refused, with ``--force`` too, since
  writing it would destroy what is being read (``inputs=`` of :func:`check_output`);
- **an output is opened only once its input is known good**: a command that reads a device
  opens the device first (``augv record``), so a device that never opens leaves no file and an
  existing file untouched (:func:`open_output` opens, after the checks, with ``x`` mode without
  ``--force``: a file that appeared meanwhile is not truncated either);
- **no folder is made for a socket**: the folder of a socket path must exist
  (:func:`check_socket_folder`); only a command's own default place for a socket is made;
- a run's **temporary entries** (pseudo-terminal links, their folder, a socket) are removed when
  it ends; what it was asked to write stays.
"""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import BinaryIO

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


FORCE_HELP = "replace what an earlier run wrote (default: refuse an output that exists)"


def _exists(p: Path) -> bool:
    return p.exists() or p.is_symlink()  # a dangling link is an entry too


def _holds_data(p: Path) -> bool:
    """An entry that writing ``p`` would destroy: a file, or a link (dangling or to a file).
    A device or a pipe (``/dev/null``, ``/dev/stdout``) is written through, not replaced."""
    return p.is_file() or (p.is_symlink() and not p.exists())


def _same_file(a: Path, b: str | Path) -> bool:
    if str(b) == "-":
        return False
    try:
        return os.path.samefile(a, b)
    except OSError:  # either is missing: an output that does not exist is nobody's input
        return False


def check_output(
    path: str | Path,
    option: str,
    *,
    force: bool = False,
    inputs: Sequence[tuple[str, str | Path | None]] = (),
) -> Path:
    """Refuse, before any work, an output path that cannot be written: a directory, a missing
    or unwritable folder, one of ``inputs`` (``(option, path)`` pairs: never, even with
    ``force``), or a file that exists (unless ``force``). The file itself is not created here."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option} {p}: is a directory; give a file name")
    parent = p.parent
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise InputError(f"{option} {p}: cannot be written: the folder {parent} {what}")
    for in_option, in_path in inputs:
        if in_path is not None and _same_file(p, in_path):
            raise InputError(f"{option} {p}: is the input {in_option} {in_path} itself; "
                             "give another file to write")
    if _holds_data(p) and not force:
        raise InputError(f"{option} {p}: exists; give --force to replace it, or another file")
    if _exists(p) and not _holds_data(p):  # a device or a pipe: written through
        if not os.access(p, os.W_OK):
            raise InputError(f"{option} {p}: cannot be written: no permission")
    elif not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{option} {p}: cannot be written: no permission to write in {parent}")
    return p


def open_output(path: str | Path, option: str, *, force: bool = False) -> BinaryIO:
    """``path`` opened for writing after :func:`check_output`'s checks: created, or (``force``)
    truncated. Without ``force`` a file that appeared since the check is refused, not emptied."""
    p = check_output(path, option, force=force)
    try:
        through = _exists(p) and not _holds_data(p)  # a device: nothing to refuse
        return p.open("wb" if force or through else "xb")
    except FileExistsError:
        raise InputError(f"{option} {p}: exists; give --force to replace it, or another file") \
            from None
    except OSError as exc:
        raise os_error(exc, p, option, "written") from None


def write_output(path: str | Path, data: bytes, option: str, *, force: bool = False) -> None:
    """Write ``data`` to ``path`` (exactly that name: nothing appended)."""
    fh = open_output(path, option, force=force)
    try:
        with fh:  # a full disk may show only when the buffer is flushed at the close
            fh.write(data)
    except OSError as exc:
        raise os_error(exc, path, option, "written") from None


def output_dir(
    path: str | Path, option: str, *, force: bool = False, writes: Iterable[str] = ()
) -> Path:
    """The folder ``path``, made if needed (with its parents) and checked writable. ``writes``
    names the entries the command will put in it: if the folder already holds any of them (an
    earlier run's), it is refused, naming them, unless ``force``."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option} {p}: exists and is not a directory")
    if p.is_dir() and not force:
        held = [name for name in writes if _exists(p / name)]
        if held:
            shown = ", ".join(held[:4]) + (f" and {len(held) - 4} more" if len(held) > 4 else "")
            raise InputError(f"{option} {p}: holds {shown} of an earlier run; give --force to "
                             "replace them, or another folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise os_error(exc, p, option, "created") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{option} {p}: cannot be written: no permission")
    return p


def check_socket_folder(path: str | Path, option: str) -> Path:
    """A socket path whose folder exists (no folder is made for a socket the user names)."""
    p = Path(path)
    parent = p.parent
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise InputError(f"{option} {p}: the folder {parent} {what}; make it first, or give a "
                         "path in a folder that exists (no folder is made for a socket)")
    return p
