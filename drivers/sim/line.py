"""The line speed of a simulated serial device: what the driver set on its end of the pty.

Linux reports the slave's termios through the master, so a simulator holding the master can
read the speed the unmodified driver chose, and behave as a real UART at its own rate does when
the two differ: what it receives is noise it drops, what it sends arrives as noise.
"""

from __future__ import annotations

import random
import termios

SPEED_OF: dict[int, int] = {}
for _baud in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000):
    _const = getattr(termios, f"B{_baud}", None)
    if _const is not None:
        SPEED_OF[_const] = _baud


def line_baud(master_fd: int) -> int | None:
    """The speed the driver set on the slave of ``master_fd``, or None when it cannot be read
    (closed, or a speed outside :data:`SPEED_OF`)."""
    if master_fd < 0:
        return None
    try:
        speed = termios.tcgetattr(master_fd)[4]
    except (termios.error, OSError):
        return None
    return SPEED_OF.get(speed)


def garble(data: bytes, line: int, own: int, rng: random.Random) -> bytes:
    """What a UART at ``line`` baud makes of ``data`` sent at ``own`` baud: noise of about the
    length the other rate gives it."""
    n = max(1, round(len(data) * line / own))
    return bytes(rng.randrange(256) for _ in range(n))
