"""Shell pieces shared by the two laser drivers (LMS2xx on serial, CoLa on TCP)."""

from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import Callable

from augv.core.log import get_logger
from augv.core.protocols.scan import Scan

log = get_logger(__name__)


def honour_cancellation() -> None:
    """Raise CancelledError if this task was asked to stop and an await inside the transport
    lost the request (3.11's ``asyncio.wait_for`` can swallow one): else a driver whose loop
    catches device errors would reconnect for ever."""
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError


def deliver_scan(
    on_scan: Callable[[Scan], None] | None,
    scan: Scan,
    stats: Counter[str],
    event: str,
    device: str,
) -> None:
    """Hand ``scan`` to the consumer; the consumer's bug is logged and counted, and must not
    stop the laser."""
    if on_scan is None:
        return
    try:
        on_scan(scan)
    except Exception as exc:
        stats["on_scan_errors"] += 1
        log.exception(event, device=device, error=repr(exc))
