"""``augv`` with faults injected: the real command line, the real process, one seam patched.

Run as ``python tests/faults/launch.py ARGS...`` in place of ``python -m augv ARGS...``. The
faults of issue 21 that are the process's own cannot be provoked from outside without a bug to
provoke them, so this wrapper patches the one place each comes from before ``augv`` starts, and
triggers it when the test asks: a file named after the fault appearing in ``$AUGV_FAULT_DIR``
(removed when the fault fires, so each trigger fires once).

- ``step-raise``: the frame step raises (a bug in the frame);
- ``step-slow``: the frame step computes for 0.12 s (over the 0.08 s budget);
- ``publish-raise``, ``status-raise``, ``recorder-raise``: the status socket's publish, the
  ``NAV_Status`` sender, the recorder's frame call raise (a bug after the send);
- ``$AUGV_FAULT_DISK=ENOSPC:BYTES`` (or ``EIO:BYTES``): the recording's file takes ``BYTES``
  bytes, then every write fails with that error; with ``EIO`` truncating it fails too (a disk
  that died), with ``ENOSPC`` truncating works (a full disk). This is the recorder's I/O seam
  (:class:`augv.app.recording.recorder.SinkFile`): a small tmpfs would need root.
"""

from __future__ import annotations

import errno
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def _fired(name: str) -> bool:
    folder = os.environ.get("AUGV_FAULT_DIR")
    if not folder:
        return False
    try:
        os.unlink(os.path.join(folder, name))
    except FileNotFoundError:
        return False
    return True


class InjectedFault(RuntimeError):
    """A bug, on purpose."""


class FailingRaw:
    """A file that takes ``limit`` bytes, then fails every write with ``code`` (the part of a
    write that still fits goes in first, as a real full disk does)."""

    def __init__(self, raw: Any, limit: int, code: int) -> None:
        self.raw, self.limit, self.code = raw, limit, code
        self.taken = 0

    def write(self, data: Any) -> int:
        room = self.limit - self.taken
        if room <= 0:
            raise OSError(self.code, os.strerror(self.code))
        n = int(self.raw.write(memoryview(data)[:room]))
        self.taken += n
        return n

    def truncate(self, size: int) -> int:
        if self.code == errno.EIO:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        self.taken = min(self.taken, size)
        return int(self.raw.truncate(size))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.raw, name)


def install() -> None:
    from augv.app.recording import recorder
    from augv.app.vehicle import process

    real_step = process.step

    def step(*a: Any, **k: Any) -> Any:
        if _fired("step-raise"):
            raise InjectedFault("injected: the frame step raised")
        if _fired("step-slow"):
            time.sleep(0.12)
        return real_step(*a, **k)

    process.step = step  # type: ignore[assignment]

    def raising(name: str, real: Any) -> Any:
        def wrapper(*a: Any, **k: Any) -> Any:
            if _fired(name):
                raise InjectedFault(f"injected: {name}")
            return real(*a, **k)
        return wrapper

    process.Process._publish = raising("publish-raise", process.Process._publish)  # type: ignore[method-assign]
    process.Process.send_status = raising("status-raise", process.Process.send_status)  # type: ignore[method-assign]
    recorder.RunRecorder.frame = raising("recorder-raise", recorder.RunRecorder.frame)  # type: ignore[method-assign]

    disk = os.environ.get("AUGV_FAULT_DISK")
    if disk:
        name, _, size = disk.partition(":")
        code, limit = getattr(errno, name), int(size)
        real_init = recorder.SinkFile.__init__

        def init(self: Any, raw: Any, closer: Any = None) -> None:
            real_init(self, FailingRaw(raw, limit, code), closer)

        recorder.SinkFile.__init__ = init  # type: ignore[method-assign]


if __name__ == "__main__":
    install()
    from augv.app.cli import main

    sys.exit(main(sys.argv[1:]))
