"""Outlines the families build worlds from: bars along segments, rotated rectangles, convex
boulders, circles and arcs (counter-clockwise vertex lists, metres)."""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

XY = tuple[float, float]


def bar(a: XY, b: XY, thickness: float) -> list[XY]:
    """The rectangle of ``thickness`` centred on the segment a-b (a wall, a fence)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    n = math.hypot(dx, dy)
    nx, ny = -dy / n * thickness / 2, dx / n * thickness / 2
    return [(a[0] - nx, a[1] - ny), (b[0] - nx, b[1] - ny), (b[0] + nx, b[1] + ny),
            (a[0] + nx, a[1] + ny)]


def box(cx: float, cy: float, length: float, width: float, heading_rad: float) -> list[XY]:
    """A rectangle ``length`` along ``heading_rad`` and ``width`` across, centred on (cx, cy)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    out = []
    for lx, ly in ((-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2),
                   (-length / 2, width / 2)):
        out.append((cx + c * lx - s * ly, cy + s * lx + c * ly))
    return out


def boulder(rng: random.Random, cx: float, cy: float, radius: float) -> list[XY]:
    """A convex boulder about ``radius`` across its centre (cx, cy): the hull of 5 to 9 points
    at random angles and 60-100 % of the radius, turned at random."""
    n = rng.randint(5, 9)
    turn = rng.uniform(0.0, 2 * math.pi)
    angles = sorted(rng.uniform(0.0, 2 * math.pi) for _ in range(n))
    pts = [(cx + radius * rng.uniform(0.6, 1.0) * math.cos(a + turn),
            cy + radius * rng.uniform(0.6, 1.0) * math.sin(a + turn)) for a in angles]
    return convex_hull(pts)


def convex_hull(pts: Sequence[XY]) -> list[XY]:
    """Andrew's monotone chain, counter-clockwise."""
    p = sorted(set(pts))
    if len(p) < 3:
        return list(p)

    def cross(o: XY, a: XY, b: XY) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[XY] = []
    for q in p:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list[XY] = []
    for q in reversed(p):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return lower[:-1] + upper[:-1]


def circle(cx: float, cy: float, radius: float, n: int = 24) -> list[XY]:
    step = 2 * math.pi / n
    return [(cx + radius * math.cos(step * i), cy + radius * math.sin(step * i)) for i in range(n)]


def arc(cx: float, cy: float, radius: float, a0: float, a1: float, step_m: float) -> list[XY]:
    """Points on the circle about (cx, cy) from angle a0 to a1 (radians, either way), about
    ``step_m`` apart, both ends included."""
    n = max(1, math.ceil(abs(a1 - a0) * radius / step_m))
    return [(cx + radius * math.cos(a0 + (a1 - a0) * i / n),
             cy + radius * math.sin(a0 + (a1 - a0) * i / n)) for i in range(n + 1)]


def along(a: XY, heading_rad: float, distance: float) -> XY:
    return a[0] + distance * math.cos(heading_rad), a[1] + distance * math.sin(heading_rad)
