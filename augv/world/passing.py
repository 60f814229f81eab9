"""How near the true track passed each route waypoint, on a road or off one, judged by the truth.

The simulation knows where the vehicle really was; the estimate is never asked. A waypoint's
*passing distance* is the judge's approach to it (:class:`augv.world.judge.Judge`: the true
front axle's least distance to it, every tick of the world, from the time the waypoint became
the active one; infinite for one never made active). A waypoint lies *on a road* when it is
inside the world's road area (within half a road's width of its centre line).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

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
    """Every route point's passing distance, from the run's verdict."""
    approach = log.verdict.approach_m
    if len(approach) != len(log.route_xy):
        raise ValueError(
            f"{len(log.route_xy)} route points, the verdict judges {len(approach)}: points "
            "closer than [route] min_point_spacing_m were merged"
        )
    return [
        Passing(i, float(x), float(y), bool(shapely.contains_xy(world.road_area, x, y)), d)
        for i, ((x, y), d) in enumerate(zip(log.route_xy.tolist(), approach, strict=True))
    ]


def spread(values: Sequence[float]) -> dict[str, float | int | None]:
    """Count, median, 95th percentile and largest of ``values`` (None for none), in metres."""
    if not values:
        return {"count": 0, "median_m": None, "p95_m": None, "max_m": None}
    v = np.asarray(values, dtype=np.float64)
    return {"count": len(v), "median_m": round(float(np.median(v)), 2),
            "p95_m": round(float(np.percentile(v, 95)), 2), "max_m": round(float(v.max()), 2)}
