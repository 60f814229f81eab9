"""``trenches``: trenches across the route, met head-on and obliquely: narrow ones the tracks
span, ones too wide to cross (the way is round an end), and too-wide ones with a crossable neck
(a narrow stretch, as a trench of its own 1 cm from the wide parts) of drawn length."""

from __future__ import annotations

import itertools
import math

from shapely.geometry import Point, Polygon

from augv.world.generate.family import Draw, Family, Parameter, Setting, Sketch
from augv.world.generate.shapes import XY, along

KINDS = ("narrow", "wide", "neck")
PARAMETERS = (
    Parameter("length_m", "60 to 200 m", "the route's length"),
    Parameter("bend", "true (2 in 5) or false", "the route turns once"),
    Parameter("bend_at", "0.3 to 0.7", "where, as a share of the route, with bend"),
    Parameter("bend_deg", "-60 to 60°", "the turn, with bend"),
    Parameter("count", "1 to 3", "trenches drawn (one that would meet another is left out)"),
    Parameter("trenches", "derived", "each trench: [at_m, kind (narrow, wide, neck), angle_deg "
              "(to the route; 90 head-on), length_m, width_m, offset_m (its centre or its neck "
              "off the route), neck_m, neck_width_m, depth_m]"),
    Parameter("start_yaw_deg", "-30 to 30°", "the start's yaw off the route"),
)


def _rect(c: XY, a: tuple[float, float], s0: float, s1: float, w: float) -> list[XY]:
    """The rectangle from s0 to s1 along unit ``a`` from c and ``w`` wide across it."""
    nx, ny = -a[1], a[0]
    return [(c[0] + s * a[0] + k * w / 2 * nx, c[1] + s * a[1] + k * w / 2 * ny)
            for s, k in ((s0, -1), (s1, -1), (s1, 1), (s0, 1))]


def sketch(d: Draw, s: Setting) -> Sketch:
    rng = d.rng
    cep = float(d.params["cep_m"])  # type: ignore[arg-type]
    total = d.uniform("length_m", 60.0, 200.0, 2)
    route: list[XY] = [(0.0, 0.0)]
    if d.chance("bend", 0.4):
        at = d.uniform("bend_at", 0.3, 0.7)
        turn = math.radians(d.uniform("bend_deg", -60.0, 60.0, 2))
        route.append((total * at, 0.0))
        route.append(along(route[-1], turn, total * (1 - at)))
    else:
        route.append((total, 0.0))

    def point_at(g: float) -> tuple[XY, float]:
        for a, b in itertools.pairwise(route):
            seg = math.dist(a, b)
            if g <= seg:
                h = math.atan2(b[1] - a[1], b[0] - a[0])
                return along(a, h, g), h
            g -= seg
        raise ValueError("beyond the route")

    count = d.integer("count", 1, 3)
    drawn: list[list[object]] = []
    trenches: list[tuple[str, list[XY], float]] = []
    kept: list[Polygon] = []
    for _ in range(count):
        at_m = round(rng.uniform(15.0, total - 10.0), 2)
        kind = KINDS[rng.randrange(3)]
        angle = round(rng.uniform(30.0, 150.0), 2)
        depth = round(rng.uniform(0.5, 2.5), 2)
        crossable = s.crossable_trench_width_m
        p, h = point_at(at_m)
        a = (math.cos(h + math.radians(angle)), math.sin(h + math.radians(angle)))
        neck = neck_w = 0.0
        if kind == "neck":
            length = round(rng.uniform(24.0, 70.0), 2)
            width = round(rng.uniform(1.2 * crossable, 4.0), 2)
            neck = round(rng.uniform(2.5, 10.0), 2)
            neck_w = round(rng.uniform(0.3 * crossable, crossable), 3)
            reach = length / 2 - neck / 2 - 3.0
            offset = round(rng.uniform(-min(cep, reach), min(cep, reach)), 2)
            lo, hi = offset - neck / 2, offset + neck / 2
            pieces = [("", _rect(p, a, -length / 2, lo - 0.01, width)),
                      (" (neck)", _rect(p, a, lo, hi, neck_w)),
                      (" (other part)", _rect(p, a, hi + 0.01, length / 2, width))]
        else:
            length = round(rng.uniform(10.0, 40.0), 2)
            width = round(rng.uniform(0.3 * crossable, crossable) if kind == "narrow"
                          else rng.uniform(1.2 * crossable, 4.0), 3)
            offset = round(rng.uniform(-0.4 * length, 0.4 * length), 2)
            pieces = [("", _rect(p, a, offset - length / 2, offset + length / 2, width))]
        outline = Polygon([q for _, pts in pieces for q in pts]).convex_hull
        if any(outline.distance(k) < 1.0 for k in kept) or outline.distance(
                Point(0.0, 0.0)) < math.hypot(s.length_m, s.width_m / 2) + s.margin_m + 1.0:
            continue  # it would meet another, or come near the body at the start
        kept.append(outline)
        drawn.append([at_m, kind, angle, length, width, offset, neck, neck_w, depth])
        for suffix, pts in pieces:
            trenches.append((f"trench {len(drawn)}{suffix}", pts, depth))
    d.note("trenches", drawn)
    what = "; ".join(
        f"{k} ({w:.2f} m" + (f", a {n:.1f} m neck {nw:.2f} m wide" if k == "neck" else "")
        + f") at {a_:.0f}° {at:.0f} m along"
        for at, k, a_, _, w, _, n, nw, _ in drawn)  # type: ignore[misc]
    return Sketch(route=route, summary=f"trenches across the route: {what}",
                  start_yaw_deg=d.uniform("start_yaw_deg", -30.0, 30.0, 2), trenches=trenches)


FAMILY = Family(
    name="trenches",
    description="trenches across the route met head-on and obliquely: crossable ones, ones too "
                "wide to cross, and too-wide ones with a crossable neck of drawn length",
    parameters=PARAMETERS,
    sketch=sketch,
)
