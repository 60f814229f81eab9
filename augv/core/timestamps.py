"""Host times as whole nanoseconds, so that a recording gives back the very float a decoder saw.

A recording (MCAP) stores a message's time as an integer count of nanoseconds, while the
process and the frame step work in float seconds. Any float does not survive ``s -> ns -> s``;
a float that is itself ``n / 1e9`` does, because ``round(n / 1e9 * 1e9) == n`` for every ``n``
a host clock can reach (the product is within a few hundredths of ``n`` below 2**53 ns, about
104 days of uptime, and within half a nanosecond far beyond). So receive times are taken in
whole nanoseconds (:func:`whole_ns`) where they are stamped, and a replay that reads
``from_ns(log_time)`` feeds its decoders bit for bit the times the run fed its own.

>>> t = whole_ns(12345.678901234567)
>>> from_ns(to_ns(t)) == t
True
"""

from __future__ import annotations


def to_ns(t_s: float) -> int:
    """Seconds -> the nearest whole nanosecond."""
    return round(t_s * 1e9)


def from_ns(ns: int) -> float:
    """Whole nanoseconds -> seconds (the float :func:`whole_ns` would have given)."""
    return ns / 1e9


def whole_ns(t_s: float) -> float:
    """``t_s`` rounded to a whole nanosecond, as a float that survives :func:`to_ns` and back."""
    return from_ns(to_ns(t_s))
