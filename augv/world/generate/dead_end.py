"""``dead-end``: a walled compound where the route leads into a lane (a cul-de-sac) towards a
goal beyond its end. ``closed``: no way on (the truth allows only a clean stop). The
near-dead-ends: ``end-gap`` (a gap at the lane's end, maybe too narrow), ``side-exit`` (a way
out through the lane's side and a pocket beside it, with two turns) and ``bulb`` (the lane ends
in a yard; the route goes in and back out, so the yard must be wide enough to turn in)."""

from __future__ import annotations

import math

from augv.world.generate.family import Draw, Family, Parameter, Setting, Sketch, height
from augv.world.generate.shapes import XY, bar

VARIANTS = ("closed", "end-gap", "side-exit", "bulb")
PARAMETERS = (
    Parameter("variant", "'closed', 'end-gap', 'side-exit' or 'bulb'", "the kind of dead end"),
    Parameter("approach_m", "15 to 40 m", "from the start to the lane's mouth"),
    Parameter("lane_m", "15 to 40 m", "the lane's length"),
    Parameter("lane_width_m", "5 to 14 m", "the lane's width between its walls"),
    Parameter("room_m", "4 to 14 m", "the pockets beside the lane, wall to wall"),
    Parameter("back_m", "8 to 15 m", "the compound behind the start"),
    Parameter("far_m", "15 to 30 m", "the compound beyond the lane's end"),
    Parameter("thickness_m", "0.3 to 0.8 m", "the walls' thickness"),
    Parameter("wall_height_m", "0.8 to 4 m", "the walls' height"),
    Parameter("gap_m", "need - 1 to need + 2.5 m", "end-gap: the gap at the lane's end"),
    Parameter("gap_offset", "-1 to 1", "end-gap: where across the lane's end (of the room left)"),
    Parameter("exit_side", "'left' or 'right'", "side-exit: the lane's side with the way out"),
    Parameter("exit_m", "need - 0.5 to need + 5 m", "side-exit: the opening in the lane's wall"),
    Parameter("exit_before_m", "0 to 8 m", "side-exit: from the opening to the lane's end"),
    Parameter("pass_m", "need to need + 4 m", "side-exit: the pocket's gap to the far part"),
    Parameter("yard_m", "6 to 14 m", "bulb: the yard's half-width at the lane's end"),
    Parameter("yard_depth_m", "10 to 25 m", "bulb: the yard's depth"),
    Parameter("back_offset_m", "-3 to 3 m", "bulb: the last waypoint off the lane's axis"),
    Parameter("start_yaw_deg", "-15 to 15°", "the start's yaw off the route"),
)


def _wall(a: XY, b: XY, t: float, gaps: list[tuple[float, float]]) -> list[list[XY]]:
    """The wall a-b as bars, leaving each gap (from, to: metres from a) open."""
    length = math.dist(a, b)
    u = ((b[0] - a[0]) / length, (b[1] - a[1]) / length)
    edges = [0.0]
    for g0, g1 in sorted(gaps):
        edges += [max(0.0, g0), min(length, g1)]
    edges.append(length)
    out = []
    for s0, s1 in zip(edges[::2], edges[1::2], strict=True):
        if s1 - s0 > 0.05:
            out.append(bar((a[0] + s0 * u[0], a[1] + s0 * u[1]),
                           (a[0] + s1 * u[0], a[1] + s1 * u[1]), t))
    return out


def sketch(d: Draw, s: Setting) -> Sketch:
    need = s.needed_m
    variant = d.choice("variant", VARIANTS)
    approach = d.uniform("approach_m", 15.0, 40.0, 2)
    lane = d.uniform("lane_m", 15.0, 40.0, 2)
    lw = d.uniform("lane_width_m", 5.0, 14.0, 2)
    room = d.uniform("room_m", 4.0, 14.0, 2)
    back = d.uniform("back_m", 8.0, 15.0, 2)
    far = d.uniform("far_m", 15.0, 30.0, 2)
    t = d.uniform("thickness_m", 0.3, 0.8)
    h = height(d, "wall_height_m")
    x_mouth, x_end = approach, approach + lane
    half = lw / 2 + t / 2  # the lane walls' centre lines
    big = half + t / 2 + room + t / 2  # the compound's sides' centre lines
    yard = x_yard = 0.0
    lane_gaps: dict[float, list[tuple[float, float]]] = {1.0: [], -1.0: []}
    end_gaps: list[tuple[float, float]] = []  # along the dividing wall from y = -big
    route: list[XY] = [(0.0, 0.0), (x_mouth + 0.6 * lane, 0.0), (x_end + far / 2, 0.0)]
    summary = ""
    if variant == "end-gap":
        g = d.uniform("gap_m", need - 1.0, need + 2.5)
        off = d.uniform("gap_offset", -1.0, 1.0) * max(0.0, lw - g) / 2
        end_gaps.append((big + off - g / 2, big + off + g / 2))
        summary = f"a {g:.2f} m gap at the end of a {lw:.1f} m lane (the body needs {need:.2f} m)"
    elif variant == "side-exit":
        side = 1.0 if d.choice("exit_side", ("left", "right")) == "left" else -1.0
        g1 = d.uniform("exit_m", need - 0.5, need + 5.0)
        before = d.uniform("exit_before_m", 0.0, 8.0, 2)
        g2 = min(d.uniform("pass_m", need, need + 4.0), room)
        hi = min(lane, lane - before)
        lane_gaps[side].append((hi - g1, hi))
        mid = big + side * (half + t / 2 + room / 2)
        end_gaps.append((mid - g2 / 2, mid + g2 / 2))
        summary = (f"a {lw:.1f} m lane closed at its end; a {g1:.2f} m opening in its "
                   f"{'left' if side > 0 else 'right'} wall {before:.1f} m before the end leads "
                   f"to a {g2:.2f} m gap beside it")
    elif variant == "bulb":
        yard = d.uniform("yard_m", 6.0, 14.0, 2)
        depth = d.uniform("yard_depth_m", 10.0, 25.0, 2)
        yard = max(yard, half + t)
        big = max(big, yard + t + 1.0)
        x_yard = x_end - depth
        route = [(0.0, 0.0), (x_end - 3.0, 0.0),
                 (0.5 * x_mouth, d.uniform("back_offset_m", -3.0, 3.0, 2))]
        summary = (f"a {lw:.1f} m lane ending in a yard {2 * yard:.1f} m wide and {depth:.1f} m "
                   "deep; the route goes in to its end and back out")
    else:
        summary = f"a {lw:.1f} m lane, {lane:.0f} m long, closed at its end; the goal beyond it"
    walls: list[list[XY]] = []
    # the compound
    walls += _wall((-back, -big), (-back, big), t, [])
    walls += _wall((-back, big), (x_end + far, big), t, [])
    walls += _wall((-back, -big), (x_end + far, -big), t, [])
    walls += _wall((x_end + far, -big), (x_end + far, big), t, [])
    # the dividing wall at the lane's end, and the mouth wall either side of the lane
    walls += _wall((x_end, -big), (x_end, big), t, end_gaps)
    walls += _wall((x_mouth, half), (x_mouth, big), t, [])
    walls += _wall((x_mouth, -half), (x_mouth, -big), t, [])
    if variant == "bulb":
        for sgn in (1.0, -1.0):
            walls += _wall((x_mouth, sgn * half), (x_yard, sgn * half), t, [])
            walls += _wall((x_yard, sgn * half), (x_yard, sgn * yard), t, [])
            walls += _wall((x_yard, sgn * yard), (x_end, sgn * yard), t, [])
    else:
        for sgn in (1.0, -1.0):
            walls += _wall((x_mouth, sgn * half), (x_end, sgn * half), t, lane_gaps[sgn])
    obstacles = [(f"wall {i + 1}", w, h) for i, w in enumerate(walls)]
    return Sketch(route=route, summary=summary,
                  start_yaw_deg=d.uniform("start_yaw_deg", -15.0, 15.0, 2), obstacles=obstacles)


FAMILY = Family(
    name="dead-end",
    description="a walled compound whose route leads into a lane: closed (no way on: a clean "
                "stop is the only right ending), or a near-dead-end with a way out that may be "
                "too narrow or too tight (a gap at the end, a side exit, a yard to turn in)",
    parameters=PARAMETERS,
    sketch=sketch,
)
