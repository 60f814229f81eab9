"""The statistics a campaign report states: a share of runs with its 95 % Wilson score interval.

The Wilson score interval (Wilson 1927) for k successes in n trials at the normal quantile z:

    centre    = (p + z²/2n) / (1 + z²/n)
    halfwidth = z / (1 + z²/n) · sqrt(p(1 - p)/n + z²/4n²)        where p = k/n

Unlike the normal ("Wald") interval it stays inside [0, 1] and does not collapse to a point
at k = 0 or k = n, which is where a campaign's rates live: 0 contacts in 200 runs still leaves
an upper bound of 1.9 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Z_95 = 1.959963984540054  # the standard normal's 0.975 quantile


@dataclass(frozen=True)
class Share:
    """``k`` of ``n`` runs, with the Wilson interval ``[low, high]`` (None where n = 0)."""

    k: int
    n: int
    low: float | None
    high: float | None

    @property
    def rate(self) -> float | None:
        return self.k / self.n if self.n else None

    def text(self) -> str:
        """``12/20 = 60.0 % [38.7, 78.1]``, or ``-`` with no runs."""
        if not self.n:
            return "–"
        assert self.low is not None and self.high is not None
        return (f"{self.k}/{self.n} = {100 * self.k / self.n:.1f} % "
                f"[{100 * self.low:.1f}, {100 * self.high:.1f}]")


def wilson(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval for ``k`` successes in ``n`` trials (n >= 1)."""
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"wilson({k}, {n}): needs n >= 1 and 0 <= k <= n")
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n))
    # at k = 0 and k = n the bound is exactly 0 or 1; rounding must not leave it a hair off
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def share(k: int, n: int) -> Share:
    """``k`` of ``n`` with its 95 % Wilson interval."""
    if n == 0:
        return Share(0, 0, None, None)
    low, high = wilson(k, n)
    return Share(k, n, low, high)
