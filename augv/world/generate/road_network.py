"""``road-network``: roads with a junction (T, crossroads, a curve or a roundabout round an
island), buildings set back from the corners, vehicles parked on the roads' edges and beside
them; the route runs along the roads through the junction."""

from __future__ import annotations

import math

from shapely.geometry import LineString, Point

from augv.world.generate.family import Draw, Family, Parameter, Setting, Sketch, height
from augv.world.generate.shapes import XY, along, arc, box, circle

LAYOUTS = ("T", "X", "curve", "roundabout")
PARAMETERS = (
    Parameter("layout", "'T', 'X', 'curve' or 'roundabout'", "the junction"),
    Parameter("road_width_m", "5 to 9 m", "every road's width"),
    Parameter("junction_m", "30 to 80 m", "from the start to the junction (the curve's start)"),
    Parameter("after_m", "25 to 70 m", "the route beyond the junction"),
    Parameter("exit", "'straight', 'left' or 'right'", "X: which way through the crossroads"),
    Parameter("turn", "'left' or 'right'", "T: which way at the end of the stem"),
    Parameter("radius_m", "15 to 60 m", "curve: the centre line's radius"),
    Parameter("curve_deg", "30 to 120°", "curve: how far it turns"),
    Parameter("curve_side", "'left' or 'right'", "curve: which way"),
    Parameter("ring_m", "10 to 20 m", "roundabout: the ring's centre-line radius"),
    Parameter("island_gap_m", "0.5 to 2 m", "roundabout: the island's edge inside the ring road"),
    Parameter("island_height_m", "0.8 to 1.5 m", "roundabout: the island's height"),
    Parameter("exit_deg", "90, 180 or 270°", "roundabout: the exit arm from the entry"),
    Parameter("clockwise", "true or false", "roundabout: the way round"),
    Parameter("buildings", "true (3 in 5) or false", "T, X: buildings at the corners"),
    Parameter("setback_m", "1.5 to 8 m", "buildings: from the road's edge"),
    Parameter("building_height_m", "2 to 8 m", "buildings' height"),
    Parameter("parked", "0 to 6", "parked vehicles drawn (none within 15 m of the start)"),
    Parameter("vehicles", "derived", "each parked vehicle: [x, y, length, width, heading_deg, "
              "'on' or 'beside' the road] (canonical frame)"),
    Parameter("start_yaw_deg", "-10 to 10°", "the start's yaw off the road"),
)


def sketch(d: Draw, s: Setting) -> Sketch:
    rng = d.rng
    layout = d.choice("layout", LAYOUTS)
    w = d.uniform("road_width_m", 5.0, 9.0, 2)
    xj = d.uniform("junction_m", 30.0, 80.0, 2)
    after = d.uniform("after_m", 25.0, 70.0, 2)
    roads: list[tuple[str, list[XY], float]] = []
    obstacles: list[tuple[str, list[XY], float]] = []
    corners: list[XY] = []  # junction centres, with the quadrants that get buildings
    quadrants: list[tuple[float, float]] = []
    if layout == "X":
        exit_ = d.choice("exit", ("straight", "left", "right"))
        roads += [("main road", [(-20.0, 0.0), (xj + after + 20.0, 0.0)], w),
                  ("cross road", [(xj, -after - 20.0), (xj, after + 20.0)], w)]
        end = {"straight": (xj + after, 0.0), "left": (xj, after), "right": (xj, -after)}[exit_]
        route = [(0.0, 0.0), (xj, 0.0), end]
        corners.append((xj, 0.0))
        quadrants += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
        summary = f"crossroads {xj:.0f} m ahead, route {exit_}"
    elif layout == "T":
        turn = 1.0 if d.choice("turn", ("left", "right")) == "left" else -1.0
        roads += [("stem", [(-20.0, 0.0), (xj, 0.0)], w),
                  ("bar", [(xj, -after - 20.0), (xj, after + 20.0)], w)]
        route = [(0.0, 0.0), (xj, 0.0), (xj, turn * after)]
        corners.append((xj, 0.0))
        quadrants += [(-1, 1), (-1, -1), (1, 1), (1, -1)]
        summary = (f"a T junction at the end of the road {xj:.0f} m ahead, route "
                   f"{'left' if turn > 0 else 'right'}")
    elif layout == "curve":
        r = d.uniform("radius_m", 15.0, 60.0, 2)
        sweep = math.radians(d.uniform("curve_deg", 30.0, 120.0, 2))
        side = 1.0 if d.choice("curve_side", ("left", "right")) == "left" else -1.0
        centre = (xj, side * r)
        a0 = -side * math.pi / 2
        bend = arc(*centre, r, a0, a0 + side * sweep, 8.0)
        heading = side * sweep
        out = along(bend[-1], heading, after)
        roads.append(("curved road", [(-20.0, 0.0), *bend, along(bend[-1], heading,
                                                                 after + 20.0)], w))
        route = [(0.0, 0.0), *bend, out]
        summary = (f"a {math.degrees(sweep):.0f}° curve of {r:.0f} m radius to the "
                   f"{'left' if side > 0 else 'right'}, {xj:.0f} m ahead")
    else:
        ring = d.uniform("ring_m", 10.0, 20.0, 2)
        gap = d.uniform("island_gap_m", 0.5, 2.0, 2)
        exit_deg = [90.0, 180.0, 270.0][rng.randrange(3)]
        d.note("exit_deg", exit_deg)
        cw = d.chance("clockwise", 0.5)
        c = (xj + ring, 0.0)
        entry = math.pi  # the entry arm meets the ring on its west side
        out_a = entry + math.radians(exit_deg) * (-1.0 if cw else 1.0)
        roads.append(("ring", arc(*c, ring, 0.0, 2 * math.pi, 3.0), w))  # closed: a ring
        roads.append(("entry arm", [(-20.0, 0.0), (xj, 0.0)], w))
        for k, label in ((1, "arm 2"), (2, "arm 3"), (3, "arm 4")):
            a = entry + math.radians(90.0 * k)
            roads.append((label, [along(c, a, ring), along(c, a, ring + after + 20.0)], w))
        obstacles.append(("island", circle(*c, ring - w / 2 - gap, 24),
                          d.uniform("island_height_m", 0.8, 1.5, 2)))
        route = [(0.0, 0.0), *arc(*c, ring, entry, out_a, 8.0), along(c, out_a, ring + after)]
        summary = (f"a roundabout {2 * ring:.0f} m across {xj:.0f} m ahead, taken "
                   f"{'clockwise' if cw else 'anticlockwise'} to the arm "
                   f"{exit_deg:.0f}° round")
    if corners and d.chance("buildings", 0.6):
        setback = d.uniform("setback_m", 1.5, 8.0, 2)
        bh = height(d, "building_height_m", 2.0, 8.0)
        for cx, cy in corners:
            for qx, qy in quadrants:
                size_x, size_y = rng.uniform(10.0, 25.0), rng.uniform(10.0, 25.0)
                bx = cx + qx * (w / 2 + setback + size_x / 2)
                by = cy + qy * (w / 2 + setback + size_y / 2)
                if layout == "T" and qx > 0:
                    bx = cx + w / 2 + setback + size_x / 2  # behind the bar
                if math.hypot(bx, by) < 15.0 + max(size_x, size_y):
                    continue
                obstacles.append((f"building {len(obstacles) + 1}",
                                  box(bx, by, size_x, size_y, 0.0), bh))
    lines = [(LineString(pts), width) for _, pts, width in roads]
    parked: list[list[object]] = []
    for _ in range(d.integer("parked", 0, 6)):
        line, width = lines[rng.randrange(len(lines))]
        g = rng.uniform(0.0, line.length)
        p = line.interpolate(g)
        q = line.interpolate(min(line.length, g + 1.0))
        p0 = line.interpolate(max(0.0, g - 1.0))
        heading = math.atan2(q.y - p0.y, q.x - p0.x) + math.radians(rng.uniform(-5.0, 5.0))
        length, vw = rng.uniform(4.5, 12.0), rng.uniform(2.0, 2.6)
        where = "on" if rng.random() < 0.5 else "beside"
        lateral = (width / 2 - vw / 2 - rng.uniform(0.0, 0.5) if where == "on"
                   else width / 2 + vw / 2 + rng.uniform(0.2, 2.0))
        lateral *= 1.0 if rng.random() < 0.5 else -1.0
        cx = p.x - lateral * math.sin(heading)
        cy = p.y + lateral * math.cos(heading)
        if Point(cx, cy).distance(Point(0.0, 0.0)) < 15.0 + length / 2:
            continue
        parked.append([round(cx, 3), round(cy, 3), round(length, 3), round(vw, 3),
                       round(math.degrees(heading), 2), where])
        obstacles.append((f"parked vehicle {len(parked)}", box(cx, cy, length, vw, heading),
                          round(rng.uniform(1.8, 3.5), 2)))
    d.note("vehicles", parked)
    if parked:
        summary += f", {len(parked)} parked vehicles"
    return Sketch(route=route, summary=summary,
                  start_yaw_deg=d.uniform("start_yaw_deg", -10.0, 10.0, 2),
                  obstacles=obstacles, roads=roads)


FAMILY = Family(
    name="road-network",
    description="roads with a junction (T, crossroads, a curve, a roundabout round an island), "
                "buildings at the corners, vehicles parked on and beside the roads; the route "
                "along the roads through the junction",
    parameters=PARAMETERS,
    sketch=sketch,
)
