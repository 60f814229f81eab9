"""What every family shares: the recorded draws, the sketch a family makes of its world, and
the draws every world gets (where on Earth, how the world is turned, the GPS receiver's noise).

A family draws its world in a **canonical frame**: the start's front axle at the origin, the
route leaving along +x. :func:`finish` turns and moves the sketch to where the world is drawn to
be, rounds it to the millimetre and writes the scenario's tables.
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from augv.world.generate.shapes import XY

MIN_HEIGHT_M = 0.8  # obstacles stand above the front scanner's plane (0.5 m) with room


@dataclass(frozen=True)
class Parameter:
    """One drawn parameter of a family: its name in ``[generator.params]``, what it may be."""

    name: str
    allowed: str
    doc: str


@dataclass(frozen=True)
class Setting:
    """The vehicle a family sizes its world by (the shipped configuration's)."""

    width_m: float = 3.0
    length_m: float = 5.0
    margin_m: float = 0.3
    crossable_trench_width_m: float = 1.0
    min_radius_m: float = 6.06

    @property
    def needed_m(self) -> float:
        """The narrowest gap the body passes square-on: its width and the margin each side."""
        return self.width_m + 2 * self.margin_m


class Draw:
    """The random draws of one world, each recorded by name (``[generator.params]``): the same
    family, seed, index and attempt give the same draws (Python's ``random`` seeded from a
    string is the same on every platform)."""

    def __init__(self, family: str, seed: int, index: int, attempt: int) -> None:
        self.rng = random.Random(f"augv-worlds/{family}/{seed}/{index}/{attempt}")
        self.params: dict[str, object] = {}

    def _keep(self, name: str, value: object) -> None:
        if name in self.params:
            raise KeyError(f"parameter {name!r} drawn twice")
        self.params[name] = value

    def uniform(self, name: str, lo: float, hi: float, digits: int = 3) -> float:
        v = round(self.rng.uniform(lo, hi), digits)
        self._keep(name, v)
        return v

    def integer(self, name: str, lo: int, hi: int) -> int:
        v = self.rng.randint(lo, hi)
        self._keep(name, v)
        return v

    def choice(self, name: str, options: Sequence[str]) -> str:
        v = options[self.rng.randrange(len(options))]
        self._keep(name, v)
        return v

    def chance(self, name: str, p: float) -> bool:
        v = self.rng.random() < p
        self._keep(name, v)
        return v

    def note(self, name: str, value: object) -> None:
        """A value derived from the draws, or the list of items drawn (boulders, vehicles)."""
        self._keep(name, value)


@dataclass
class Sketch:
    """A world in the canonical frame: the route (starting at the origin), the start's yaw off
    +x, obstacles (name, outline, height), trenches (name, outline, depth), roads (name, centre
    line, width) and one sentence saying what the world is."""

    route: list[XY]
    summary: str
    start_yaw_deg: float = 0.0
    obstacles: list[tuple[str, list[XY], float]] = field(default_factory=list)
    trenches: list[tuple[str, list[XY], float]] = field(default_factory=list)
    roads: list[tuple[str, list[XY], float]] = field(default_factory=list)


@dataclass(frozen=True)
class Family:
    """A procedural family of worlds: its name, what it draws, its parameters and the function
    that sketches one world from the draws."""

    name: str
    description: str
    parameters: tuple[Parameter, ...]
    sketch: Callable[[Draw, Setting], Sketch]


COMMON = (
    Parameter("lat_deg", "-60 to 60", "the world's origin"),
    Parameter("lon_deg", "-179 to 179", "the world's origin"),
    Parameter("turn_deg", "0 to 360", "the canonical frame turned by this (counter-clockwise)"),
    Parameter("east_m", "-100 to 100", "the start's position in the world frame"),
    Parameter("north_m", "-100 to 100", "the start's position in the world frame"),
    Parameter("gps_seed", "0 to 2**31 - 1", "the receiver's noise (the scenario's seed)"),
    Parameter("cep_m", "2 to 10 m", "[gps.noise] cep_m: the wander's circular error"),
    Parameter("correlation_s", "30 to 300 s", "[gps.noise] correlation_s"),
    Parameter("jumps", "true (1 in 2) or false", "multipath jumps on (else jump_rate_hz = 0)"),
    Parameter("jump_m", "1.5 to 6 m", "[gps.noise] jump_m, with jumps"),
    Parameter("jump_rate_hz", "0.01 to 0.08 Hz", "[gps.noise] jump_rate_hz, with jumps"),
    Parameter("jump_duration_s", "1 to 8 s", "[gps.noise] jump_duration_s, with jumps"),
    Parameter("outages", "true (2 in 5) or false", "outages on (else outage_rate_hz = 0)"),
    Parameter("outage_rate_hz", "0.003 to 0.02 Hz", "[gps.noise] outage_rate_hz, with outages"),
    Parameter("outage_duration_s", "1 to 5 s", "[gps.noise] outage_duration_s, with outages"),
)


def draw_gps(d: Draw) -> dict[str, object]:
    """The ``[gps]`` table: the receiver's noise (every key of ``[gps.noise]`` the simulator
    takes that a world varies)."""
    noise: dict[str, object] = {"cep_m": d.uniform("cep_m", 2.0, 10.0),
                                "correlation_s": d.uniform("correlation_s", 30.0, 300.0, 1)}
    if d.chance("jumps", 0.5):
        noise["jump_m"] = d.uniform("jump_m", 1.5, 6.0, 2)
        noise["jump_rate_hz"] = d.uniform("jump_rate_hz", 0.01, 0.08, 4)
        noise["jump_duration_s"] = d.uniform("jump_duration_s", 1.0, 8.0, 2)
    else:
        noise["jump_rate_hz"] = 0.0
    if d.chance("outages", 0.4):
        noise["outage_rate_hz"] = d.uniform("outage_rate_hz", 0.003, 0.02, 4)
        noise["outage_duration_s"] = d.uniform("outage_duration_s", 1.0, 5.0, 2)
    else:
        noise["outage_rate_hz"] = 0.0
    return {"noise": noise}


def gps_summary(noise: dict[str, object]) -> str:
    jumps = (f"{noise['jump_m']} m jumps at {noise['jump_rate_hz']} Hz"
             if noise["jump_rate_hz"] else "no jumps")
    outages = (f"outages at {noise['outage_rate_hz']} Hz" if noise["outage_rate_hz"]
               else "no outages")
    return f"GPS {noise['cep_m']} m CEP, {jumps}, {outages}"


def route_length(route: Sequence[XY]) -> float:
    return sum(math.dist(a, b) for a, b in itertools.pairwise(route))


def finish(d: Draw, sketch: Sketch) -> dict[str, object]:
    """The scenario's tables (without name, description, time limit, expectation and
    generator): the sketch turned by ``turn_deg`` about the start, moved to (``east_m``,
    ``north_m``), at a drawn place on Earth, with the drawn GPS receiver; coordinates to the
    millimetre."""
    turn = d.uniform("turn_deg", 0.0, 360.0, 2)
    east = d.uniform("east_m", -100.0, 100.0, 2)
    north = d.uniform("north_m", -100.0, 100.0, 2)
    c, s = math.cos(math.radians(turn)), math.sin(math.radians(turn))

    def place(p: XY) -> list[float]:
        return [round(east + c * p[0] - s * p[1], 3), round(north + s * p[0] + c * p[1], 3)]

    def outline(points: Sequence[XY]) -> list[list[float]]:
        out: list[list[float]] = []
        for p in points:
            q = place(p)
            if not out or q != out[-1]:
                out.append(q)
        return out[:-1] if len(out) > 1 and out[0] == out[-1] else out

    yaw = (turn + sketch.start_yaw_deg + 180.0) % 360.0 - 180.0
    table: dict[str, object] = {
        "seed": d.integer("gps_seed", 0, 2**31 - 1),
        "origin": {"lat_deg": d.uniform("lat_deg", -60.0, 60.0, 6),
                   "lon_deg": d.uniform("lon_deg", -179.0, 179.0, 6)},
        "start": {"x_m": round(east, 3), "y_m": round(north, 3), "yaw_deg": round(yaw, 2)},
        "route": {"points_m": [place(p) for p in sketch.route]},
    }
    if sketch.roads:
        table["roads"] = [{"name": n, "points_m": [place(p) for p in pts], "width_m": w}
                          for n, pts, w in sketch.roads]
    if sketch.obstacles:
        table["obstacles"] = [{"name": n, "polygon_m": outline(pts), "height_m": h}
                              for n, pts, h in sketch.obstacles]
    if sketch.trenches:
        table["trenches"] = [{"name": n, "polygon_m": outline(pts), "depth_m": h}
                             for n, pts, h in sketch.trenches]
    return table


def height(d: Draw, name: str, lo: float = MIN_HEIGHT_M, hi: float = 4.0) -> float:
    """An obstacle's height: above what the scanners see over (the front scanner's plane)."""
    return d.uniform(name, lo, hi, 2)
