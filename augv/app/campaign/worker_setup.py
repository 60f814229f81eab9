"""Run in each local worker process as it starts (a Dask preload): a Ctrl-C at the terminal
reaches the whole process group, and the workers leave it to the campaign, which cancels its
tasks and closes them in order; without this each worker would end with a traceback of its
own."""

from __future__ import annotations

import signal
import threading
from typing import Any


def dask_setup(worker: Any) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
