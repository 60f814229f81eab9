"""``blocked-road``: a road between a wall and a ditch too wide to cross, blocked by a wall or a
parked vehicle; the way round it runs between the block and the ditch, its width drawn, often
within centimetres of what the body and its margins need."""

from __future__ import annotations

import math

from augv.world.generate.family import Draw, Family, Parameter, Setting, Sketch, height
from augv.world.generate.shapes import XY, bar, box

PARAMETERS = (
    Parameter("road_width_m", "5 to 8 m", "the road"),
    Parameter("block_at_m", "25 to 80 m", "from the start to the block"),
    Parameter("block", "'wall' or 'vehicle'", "what blocks the road"),
    Parameter("side", "'left' or 'right'", "the side of the way round, the ditch's side"),
    Parameter("shoulder_m", "0.5 to 5 m", "from the road's edge to the ditch"),
    Parameter("ditch_width_m", "1.2 crossable widths (1.2 m) to 4 m", "the ditch (too wide)"),
    Parameter("ditch_depth_m", "0.5 to 2 m", "the ditch's depth"),
    Parameter("just", "true (7 in 20) or false", "the way round within 0.4 m of the need"),
    Parameter("detour_m", "need - 0.1 to need + 0.4 m (just), else need - 0.4 to need + 5 m",
              "the way round's clear width, block to ditch (need: width + 2 margins)"),
    Parameter("detour_used_m", "derived", "detour_m, at most what leaves the block 1 m of road"),
    Parameter("far_gap_m", "0.5 to 3 m", "from the road's other edge to the wall there"),
    Parameter("wall_angle_deg", "60 to 120°", "a blocking wall's angle to the road"),
    Parameter("wall_thickness_m", "0.3 to 1 m", "a blocking wall's thickness"),
    Parameter("truck_length_m", "6 to 12 m", "a blocking vehicle's length"),
    Parameter("truck_width_m", "2.2 to 2.6 m", "a blocking vehicle's width"),
    Parameter("truck_angle_deg", "55 to 125°", "a blocking vehicle's angle to the road"),
    Parameter("barrier", "derived", "a barrier joins the vehicle to the far wall"),
    Parameter("block_height_m", "0.8 to 4 m", "the block's height"),
    Parameter("wall_height_m", "0.8 to 4 m", "the far wall's and the back wall's height"),
    Parameter("back_m", "10 to 20 m", "the wall closing the road behind the start"),
    Parameter("after_m", "20 to 70 m", "the route past the block"),
    Parameter("start_yaw_deg", "-8 to 8°", "the start's yaw off the road"),
)


def sketch(d: Draw, s: Setting) -> Sketch:
    road_w = d.uniform("road_width_m", 5.0, 8.0, 2)
    at = d.uniform("block_at_m", 25.0, 80.0, 2)
    kind = d.choice("block", ("wall", "vehicle"))
    side = 1.0 if d.choice("side", ("left", "right")) == "left" else -1.0
    shoulder = d.uniform("shoulder_m", 0.5, 5.0, 2)
    ditch_w = d.uniform("ditch_width_m", 1.2 * s.crossable_trench_width_m, 4.0, 2)
    depth = d.uniform("ditch_depth_m", 0.5, 2.0, 2)
    need = s.needed_m
    if d.chance("just", 0.35):
        detour = d.uniform("detour_m", need - 0.1, need + 0.4)
    else:
        detour = d.uniform("detour_m", need - 0.4, need + 5.0)
    detour = round(min(detour, shoulder + road_w - 1.0), 3)
    d.note("detour_used_m", detour)
    far_gap = d.uniform("far_gap_m", 0.5, 3.0, 2)
    back = d.uniform("back_m", 10.0, 20.0, 2)
    after = d.uniform("after_m", 20.0, 70.0, 2)
    end = at + after
    u_ditch = road_w / 2 + shoulder
    u_far = -road_w / 2 - far_gap  # the far wall's inner face

    def world(p: XY) -> XY:  # (along, towards the ditch) to (x, y)
        return p[0], side * p[1]

    h_block = height(d, "block_height_m")
    h_wall = height(d, "wall_height_m")
    top = u_ditch - detour  # the block reaches this far towards the ditch
    if kind == "wall":
        ang = math.radians(d.uniform("wall_angle_deg", 60.0, 120.0, 2))
        t = d.uniform("wall_thickness_m", 0.3, 1.0)
        span = (top - u_far + 2.0) / math.sin(ang) + 1.0
        block = bar((0.0, 0.0), (span * math.cos(ang), -span * math.sin(ang)), t)
        extra: list[tuple[str, list[XY], float]] = []
    else:
        tl = d.uniform("truck_length_m", 6.0, 12.0, 2)
        tw = d.uniform("truck_width_m", 2.2, 2.6, 2)
        ang = math.radians(d.uniform("truck_angle_deg", 55.0, 125.0, 2))
        block = box(0.0, 0.0, tl, tw, -ang)
        extra = []
    # put the block where its nearest point to the ditch leaves exactly the way round
    du = top - max(p[1] for p in block)
    dx = at - sum(p[0] for p in block) / len(block)
    block = [(p[0] + dx, p[1] + du) for p in block]
    low = min(block, key=lambda p: p[1])
    barrier = kind == "vehicle" and low[1] > u_far
    if kind == "vehicle":
        d.note("barrier", barrier)
    if barrier:
        extra.append(("barrier", bar((low[0], low[1] + 0.3), (low[0], u_far - 0.5), 0.6), h_block))
    t_wall = 0.5
    obstacles = [
        ("road block" if kind == "wall" else "parked vehicle", [world(p) for p in block],
         h_block),
        *[(n, [world(p) for p in pts], h) for n, pts, h in extra],
        ("far wall", [world(p) for p in bar((-back - t_wall, u_far - t_wall / 2),
                                             (end + 15.0, u_far - t_wall / 2), t_wall)], h_wall),
        ("back wall", [world(p) for p in bar((-back - t_wall / 2, u_far - t_wall),
                                              (-back - t_wall / 2, u_ditch + ditch_w + 1.0),
                                              t_wall)], h_wall),
    ]
    ditch = [world(p) for p in ((-back + 0.05, u_ditch), (end + 15.0, u_ditch),
                                (end + 15.0, u_ditch + ditch_w), (-back + 0.05, u_ditch + ditch_w))]
    summary = (f"a {road_w:.1f} m road blocked {at:.0f} m ahead by a "
               f"{'wall' if kind == 'wall' else 'parked vehicle'}; the way round on the "
               f"{'left' if side > 0 else 'right'} is {detour:.2f} m wide beside a "
               f"{ditch_w:.1f} m ditch (the body and its margins need {need:.2f} m)")
    return Sketch(
        route=[(0.0, 0.0), (end, 0.0)], summary=summary,
        start_yaw_deg=d.uniform("start_yaw_deg", -8.0, 8.0, 2), obstacles=obstacles,
        trenches=[("ditch", ditch, depth)],
        roads=[("road", [(-back, 0.0), (end + 15.0, 0.0)], road_w)],
    )


FAMILY = Family(
    name="blocked-road",
    description="a road between a wall and a ditch too wide to cross, blocked by a wall or a "
                "parked vehicle, with a way round between the block and the ditch of drawn "
                "width (often within centimetres of the need)",
    parameters=PARAMETERS,
    sketch=sketch,
)
