"""How near the true track passed each route waypoint, judged by the truth.

The simulation knows where the vehicle really was; the estimate is never asked. A waypoint's
*passing distance* is the least distance from it to the front axle's true track, the polyline
through the run log's frames (one a frame: at 6 m/s a point every 0.6 m, so the distance to the
polyline, not to the nearest frame). A waypoint lies *on a road* when it is inside the world's
road area (within half a road's width of its centre line).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from augv.world.runlog import RunLog
from augv.world.world import World


@dataclass(frozen=True)
class Passing:
    index: int  # of the route's points, as written
    x_m: float
    y_m: float
    on_road: bool
    distance_m: float  # the true track's closest approach


def passing_distances(log: RunLog, world: World) -> list[Passing]:
    """Every route point's passing distance (inf before any frame)."""
    track = log.track()
    line = LineString(track) if len(track) > 1 else (Point(track[0]) if len(track) else None)
    out = []
    for i, (x, y) in enumerate(log.route_xy):
        d = math.inf if line is None else float(line.distance(Point(float(x), float(y))))
        on = bool(shapely.contains_xy(world.road_area, float(x), float(y)))
        out.append(Passing(i, float(x), float(y), on, d))
    return out


def spread(values: Sequence[float]) -> dict[str, float | int | None]:
    """Count, median, 95th percentile and largest of ``values`` (None for none), in metres."""
    if not values:
        return {"count": 0, "median_m": None, "p95_m": None, "max_m": None}
    v = np.asarray(values, dtype=np.float64)
    return {"count": len(v), "median_m": round(float(np.median(v)), 2),
            "p95_m": round(float(np.percentile(v, 95)), 2), "max_m": round(float(v.max()), 2)}
