"""``gate``: a fenced paddock round the start; the way out is a gate in its front fence, up to one
GPS CEP off the route line (the route crosses the fence beside the gate, or through it)."""

from __future__ import annotations

import math

from augv.world.generate.family import Draw, Family, Parameter, Setting, Sketch, height
from augv.world.generate.shapes import XY, along, bar, box

PARAMETERS = (
    Parameter("approach_m", "15 to 60 m", "from the start to where the route crosses the fence"),
    Parameter("fence_angle_deg", "45 to 135°", "the fence's angle to the route (90: square)"),
    Parameter("thickness_m", "0.1 to 0.6 m", "the fence's thickness"),
    Parameter("gate_ratio", "1.2 to 2", "the gate's clear width in vehicle widths"),
    Parameter("gate_offset_m", "-CEP to CEP", "the gate's centre along the fence from the route"),
    Parameter("side_m", "15 to 40 m", "the fence's reach either side of the route"),
    Parameter("side_used_m", "derived", "side_m, less where the fence would reach behind the "
              "paddock's back"),
    Parameter("back_m", "8 to 20 m", "the paddock behind the start"),
    Parameter("posts", "true (3 in 5) or false", "posts at the gate and along the fence"),
    Parameter("post_m", "thickness + 0.05 to 0.4 m", "a post's side, with posts"),
    Parameter("post_spacing_m", "2.5 to 6 m", "between the fence's posts, with posts"),
    Parameter("fence_height_m", "0.8 to 4 m", "the fence's height"),
    Parameter("beyond_m", "15 to 60 m", "the route past the fence"),
    Parameter("second_leg", "true (1 in 2) or false", "a second leg after the gate"),
    Parameter("leg_turn_deg", "-60 to 60°", "the second leg's turn, with second_leg"),
    Parameter("second_m", "15 to 50 m", "the second leg's length, with second_leg"),
    Parameter("start_yaw_deg", "-30 to 30°", "the start's yaw off the route"),
    Parameter("gate_m", "derived", "the gate's clear width"),
)


def sketch(d: Draw, s: Setting) -> Sketch:
    cep = float(d.params["cep_m"])  # type: ignore[arg-type]
    approach = d.uniform("approach_m", 15.0, 60.0, 2)
    angle = math.radians(d.uniform("fence_angle_deg", 45.0, 135.0, 2))
    t = d.uniform("thickness_m", 0.1, 0.6)
    gate = round(d.uniform("gate_ratio", 1.2, 2.0) * s.width_m, 3)
    d.note("gate_m", gate)
    offset = d.uniform("gate_offset_m", -cep, cep)
    side = d.uniform("side_m", 15.0, 40.0, 2)
    back = d.uniform("back_m", 8.0, 20.0, 2)
    side = round(min(side, 0.9 * (approach + back) / max(abs(math.cos(angle)), 1e-6)), 3)
    d.note("side_used_m", side)
    posts = d.chance("posts", 0.6)
    h = height(d, "fence_height_m")
    u = (math.cos(angle), math.sin(angle))  # along the fence
    c = (approach, 0.0)

    def on_fence(a: float) -> XY:
        return c[0] + a * u[0], c[1] + a * u[1]

    obstacles: list[tuple[str, list[XY], float]] = []
    left_end, right_end = on_fence(side), on_fence(-side)
    g0, g1 = offset - gate / 2, offset + gate / 2
    if g0 > -side:
        obstacles.append(("fence (gate, one side)", bar(right_end, on_fence(g0), t), h))
    if g1 < side:
        obstacles.append(("fence (gate, other side)", bar(on_fence(g1), left_end, t), h))
    # the paddock's sides and back close it: the gate is the way out
    for end, label in ((left_end, "paddock side"), (right_end, "paddock side (other)")):
        corner = (-back, end[1])
        obstacles.append((label, bar(end, corner, t), h))
    obstacles.append(("paddock back", bar((-back, left_end[1]), (-back, right_end[1]), t), h))
    if posts:
        p = d.uniform("post_m", t + 0.05, max(t + 0.06, 0.4))
        spacing = d.uniform("post_spacing_m", 2.5, 6.0, 2)
        fence_angle = math.atan2(u[1], u[0])
        for a, label in ((g0 - p / 2, "gate post"), (g1 + p / 2, "gate post (other)")):
            if -side < a < side:
                obstacles.append((label, box(*on_fence(a), p, p, fence_angle), h))
        a = -side + spacing
        i = 0
        while a < side:
            if a < g0 - p - spacing / 2 or a > g1 + p + spacing / 2:
                i += 1
                obstacles.append((f"fence post {i}", box(*on_fence(a), p, p, fence_angle), h))
            a += spacing
    beyond = d.uniform("beyond_m", 15.0, 60.0, 2)
    route = [(0.0, 0.0), (approach + beyond, 0.0)]
    if d.chance("second_leg", 0.5):
        turn = math.radians(d.uniform("leg_turn_deg", -60.0, 60.0, 2))
        route.append(along(route[-1], turn, d.uniform("second_m", 15.0, 50.0, 2)))
    yaw = d.uniform("start_yaw_deg", -30.0, 30.0, 2)
    summary = (f"a {gate:.2f} m gate ({gate / s.width_m:.2f} vehicle widths) in a {t:.2f} m "
               f"fence at {math.degrees(angle):.0f}° to the route, {abs(offset):.1f} m "
               f"{'left' if offset * u[1] >= 0 else 'right'} of it, {approach:.0f} m ahead")
    return Sketch(route=route, summary=summary, start_yaw_deg=yaw, obstacles=obstacles)


FAMILY = Family(
    name="gate",
    description="a paddock round the start whose way out is a gate 1.2-2 vehicle widths wide, "
                "up to one GPS CEP off the route line, in a fence at an angle",
    parameters=PARAMETERS,
    sketch=sketch,
)
