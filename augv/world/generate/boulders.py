"""``boulders``: a zigzag route with acute turns (down to 30° between the legs) through a field
of convex boulders of varied size and rotation, some kept off the route, some on it, some
where a turn would swing wide."""

from __future__ import annotations

import math

from shapely.geometry import LineString, Point

from augv.world.generate.family import Draw, Family, Parameter, Setting, Sketch
from augv.world.generate.shapes import XY, along, boulder

PARAMETERS = (
    Parameter("legs", "2 to 4", "the route's legs"),
    Parameter("legs_m", "20 to 50 m (the first), 15 to 45 m", "each leg's length"),
    Parameter("corners_deg", "30 to 60° (1 in 2), else 60 to 150°",
              "the angle between the legs at each corner"),
    Parameter("turns", "+1 or -1 each", "left or right at each corner"),
    Parameter("zigzag", "true (7 in 10) or false", "the turns alternate"),
    Parameter("count", "10 to 60", "boulders in the field"),
    Parameter("radius_max_m", "1 to 3.5 m", "the largest boulder's radius (the least is 0.3 m)"),
    Parameter("spread_m", "5 to 20 m", "the field beyond the route's box"),
    Parameter("keep_off_m", "0 (1 in 3) or 0.5 to 5 m", "boulders kept this far off the route"),
    Parameter("corner_rocks", "0 to 3", "boulders outside each acute corner"),
    Parameter("boulders", "derived", "each boulder: [x, y, radius, height] (canonical frame)"),
    Parameter("start_yaw_deg", "-45 to 45°", "the start's yaw off the first leg"),
)


def sketch(d: Draw, s: Setting) -> Sketch:
    rng = d.rng
    legs = d.integer("legs", 2, 4)
    lengths = [round(rng.uniform(20.0, 50.0), 2)] + [round(rng.uniform(15.0, 45.0), 2)
                                                    for _ in range(legs - 1)]
    corners = [round(rng.uniform(30.0, 60.0) if rng.random() < 0.5 else rng.uniform(60.0, 150.0),
                     2) for _ in range(legs - 1)]
    zigzag = d.chance("zigzag", 0.7)
    first = 1 if rng.random() < 0.5 else -1
    turns = [first * (-1) ** i if zigzag else (1 if rng.random() < 0.5 else -1)
             for i in range(legs - 1)]
    d.note("legs_m", lengths)
    d.note("corners_deg", corners)
    d.note("turns", turns)
    route: list[XY] = [(0.0, 0.0)]
    heading = 0.0
    headings = [heading]
    route.append(along(route[-1], heading, lengths[0]))
    for length, corner, turn in zip(lengths[1:], corners, turns, strict=True):
        heading += turn * math.radians(180.0 - corner)
        headings.append(heading)
        route.append(along(route[-1], heading, length))
    line = LineString(route)
    count = d.integer("count", 10, 60)
    r_max = d.uniform("radius_max_m", 1.0, 3.5, 2)
    spread = d.uniform("spread_m", 5.0, 20.0, 2)
    keep_off = 0.0 if rng.random() < 1 / 3 else round(rng.uniform(0.5, 5.0), 2)
    d.note("keep_off_m", keep_off)
    x0, y0, x1, y1 = line.bounds
    # the body at the start, at any yaw, lies within this of the front axle
    body_reach = math.hypot(s.length_m, s.width_m / 2) + s.margin_m + 0.5
    placed: list[list[float]] = []
    obstacles: list[tuple[str, list[XY], float]] = []

    def put(cx: float, cy: float, r: float, off_route: float) -> None:
        c = Point(cx, cy)
        if math.hypot(cx, cy) < body_reach + r or c.distance(line) < off_route + r:
            return
        h = round(rng.uniform(0.8, 3.0), 2)
        placed.append([round(cx, 3), round(cy, 3), round(r, 3), h])
        obstacles.append((f"boulder {len(placed)}", boulder(rng, cx, cy, r), h))

    for _ in range(count):
        put(rng.uniform(x0 - spread, x1 + spread), rng.uniform(y0 - spread, y1 + spread),
            rng.uniform(0.3, r_max), keep_off)
    rocks = d.integer("corner_rocks", 0, 3)
    for i, corner in enumerate(corners):
        if corner > 60.0:
            continue
        apex = route[i + 1]
        # outside the corner: away from the bisector of the two legs' directions back
        back_in = headings[i] + math.pi
        out_dir = headings[i + 1]
        bis = math.atan2(math.sin(back_in) + math.sin(out_dir), math.cos(back_in)
                         + math.cos(out_dir)) + math.pi
        for _ in range(rocks):
            dist = rng.uniform(4.0, 14.0)
            spread_a = rng.uniform(-0.6, 0.6)
            cx, cy = along(apex, bis + spread_a, dist)
            put(cx, cy, rng.uniform(0.5, r_max), 0.0)
    d.note("boulders", placed)
    yaw = d.uniform("start_yaw_deg", -45.0, 45.0, 2)
    summary = (f"{legs} legs with corners of {', '.join(f'{c:.0f}°' for c in corners)} through "
               f"{len(placed)} boulders up to {r_max:.1f} m in radius"
               + (f", kept {keep_off:.1f} m off the route" if keep_off else ", some on the route"))
    return Sketch(route=route, summary=summary, start_yaw_deg=yaw, obstacles=obstacles)


FAMILY = Family(
    name="boulders",
    description="a zigzag route with acute turns (down to 30° between the legs) through a field "
                "of convex boulders of varied size and rotation",
    parameters=PARAMETERS,
    sketch=sketch,
)
