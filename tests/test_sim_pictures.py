"""The world picture draws a polygon with its holes: a ring road is a ring, not a disc."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from augv.app.sim.pictures import world_figure
from augv.world.runlog import RunLog
from augv.world.scenario import load_scenario

ROAD_GREY = (200, 200, 200)  # the picture's road colour, #c8c8c8

RING = """
name = "ring"
[route]
points_m = [[-30.0, 0.0], [0.0, -30.0], [30.0, 0.0]]
[[roads]]
name = "ring road"
points_m = [{ring}]
width_m = 7.0
"""


def _colour(fig: object, ax: object, x: float, y: float) -> tuple[int, int, int]:
    fig.canvas.draw()  # type: ignore[attr-defined]
    rgba = np.asarray(fig.canvas.buffer_rgba())  # type: ignore[attr-defined]
    px, py = ax.transData.transform((x, y))  # type: ignore[attr-defined]
    r, g, b, _ = rgba[rgba.shape[0] - 1 - round(py), round(px)]
    return int(r), int(g), int(b)


def test_a_pixel_inside_a_ring_roads_hole_is_not_road(tmp_path: Path) -> None:
    ring = ", ".join(f"[{30 * math.cos(a):.3f}, {30 * math.sin(a):.3f}]"
                     for a in np.linspace(0.0, 2 * math.pi, 73))
    path = tmp_path / "ring.toml"
    path.write_text(RING.format(ring=ring))
    scenario = load_scenario(path)
    log = RunLog(scenario.name, 1, scenario.route_xy(), 0.0, 3)
    fig, ax = world_figure(scenario, log)
    # within the picture (the route's box, grown by 12 m)
    assert _colour(fig, ax, 0.0, -8.0) != ROAD_GREY  # the hole, off the route's line
    assert _colour(fig, ax, 0.0, -32.0) == ROAD_GREY  # the ring itself, off its centre line
    assert _colour(fig, ax, -22.5, -22.5) == ROAD_GREY
