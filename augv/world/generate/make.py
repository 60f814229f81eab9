"""One generated world from draw to file: the family's sketch and the common draws, the scenario
text, loaded back by :func:`augv.world.scenario.load_scenario`, certified on the truth, and the
file written with the certificate's verdict as its ``expect``.

A draw the certificate cannot decide within its budget (``unknown``) is drawn again (the next
attempt's seed); every other draw is kept with the verdict the certificate gave, whatever the
family aimed at. The file is written whole or not at all (a temporary file, renamed).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path

from augv.core.errors import AugvError
from augv.core.frame import FrameConfig
from augv.world.generate.certificate import Certificate, Problem, certify
from augv.world.generate.family import (
    Draw,
    Family,
    Setting,
    draw_gps,
    finish,
    gps_summary,
    route_length,
)
from augv.world.generate.problem import problem_of, shipped_nav_config
from augv.world.generate.toml_text import dumps
from augv.world.scenario import load_scenario
from augv.world.vcu import VcuConfig

GENERATOR_VERSION = 1
MAX_ATTEMPTS = 6
SLOW_MPS = 1.0  # the time limit lets a vehicle this slow on average reach the end
TIME_MARGIN_S = 30.0


@dataclass(frozen=True)
class Made:
    """A world written: its file, the certificate, the attempts it took."""

    path: Path
    certificate: Certificate
    attempts: int


def world_name(family: str, seed: int, index: int) -> str:
    return f"{family}-s{seed}-{index:04d}"


@functools.cache
def _base() -> FrameConfig:
    return shipped_nav_config()


def setting_of(base: FrameConfig) -> Setting:
    vcu = VcuConfig()
    return Setting(width_m=base.vehicle.width_m, length_m=base.vehicle.length_m,
                   margin_m=base.cspace.lateral_margin_m,
                   crossable_trench_width_m=base.vehicle.crossable_trench_width_m,
                   min_radius_m=vcu.wheelbase_m / math.tan(math.radians(vcu.max_steer_deg)))


def make_world(family: Family, seed: int, index: int, out_dir: Path,
               base: FrameConfig | None = None) -> Made:
    """Draw, certify and write world ``index`` of ``family`` for ``seed`` into ``out_dir``."""
    base = base if base is not None else _base()
    name = world_name(family.name, seed, index)
    path = out_dir / f"{name}.toml"
    part = out_dir / f".{name}.toml.part"
    setting = setting_of(base)
    try:
        for attempt in range(MAX_ATTEMPTS):
            d = Draw(family.name, seed, index, attempt)
            gps = draw_gps(d)
            sk = family.sketch(d, setting)
            tables = finish(d, sk)
            route_m = route_length(sk.route)
            head: dict[str, object] = {"name": name, "description": "",
                                       "time_limit_s": _limit(route_m)}
            part.write_text(dumps({**head, **tables, "gps": gps}))
            problem = problem_of(load_scenario(part), base)
            cert = certify(problem)
            if cert.verdict == "unknown":
                continue
            text = dumps(_final(family, seed, index, attempt, d, sk.summary, gps, head, tables,
                                route_m, cert, problem))
            part.write_text(text)
            os.replace(part, path)
            return Made(path, cert, attempt + 1)
    finally:
        part.unlink(missing_ok=True)
    raise AugvError(f"{name}: the certificate decided none of {MAX_ATTEMPTS} draws within its "
                    "budget")


def _limit(length_m: float) -> float:
    return float(math.ceil(TIME_MARGIN_S + length_m / SLOW_MPS))


def _final(family: Family, seed: int, index: int, attempt: int, d: Draw, summary: str,
           gps: dict[str, object], head: dict[str, object], tables: dict[str, object],
           route_m: float, cert: Certificate, problem: Problem) -> dict[str, object]:
    v = problem.vehicle
    verdict = ("a way exists" if cert.verdict == "arrive" else "no way exists") + (
        f" (a {cert.path_length_m:.1f} m path, narrowest clearance {cert.min_clearance_m:.2f} m)"
        if cert.verdict == "arrive" and cert.min_clearance_m is not None else
        f" (a {cert.path_length_m:.1f} m path)" if cert.verdict == "arrive" else
        f" ({_why(cert)})")
    description = (f"{family.name}: {summary}; {gps_summary(gps['noise'])}. "  # type: ignore[arg-type]
                   f"Certified on the truth: {verdict}.")
    figures: dict[str, object] = {"verdict": cert.verdict, "method": cert.method,
                                  "resolution": cert.resolution, "expansions": cert.expansions}
    if cert.verdict == "arrive":
        figures["path_length_m"] = round(float(cert.path_length_m or 0.0), 3)
        if cert.min_clearance_m is not None:
            figures["min_clearance_m"] = round(cert.min_clearance_m, 4)
    if cert.waypoint is not None:
        figures["waypoint"] = cert.waypoint
    figures["vehicle"] = {"width_m": v.width_m, "length_m": v.length_m,
                          "wheelbase_m": v.wheelbase_m, "max_steer_deg": v.max_steer_deg,
                          "min_radius_m": round(v.min_radius_m, 4), "margin_m": v.margin_m,
                          "crossable_trench_width_m": v.crossable_trench_width_m}
    if cert.verdict == "arrive":
        figures["path_m"] = cert.evidence()
    longest = max(route_m, cert.path_length_m or 0.0)
    out: dict[str, object] = {
        "name": head["name"], "description": description, "expect": cert.verdict,
        "time_limit_s": _limit(longest), **tables, "gps": gps,
        "generator": {"family": family.name, "version": GENERATOR_VERSION, "seed": seed,
                      "index": index, "attempt": attempt, "route_length_m": round(route_m, 3),
                      "params": d.params, "certificate": figures},
    }
    return out


def _why(cert: Certificate) -> str:
    if cert.method == "enclosed":
        return (f"the disc inscribed in the body cannot reach waypoint {cert.waypoint}'s "
                "region")
    if cert.method == "start":
        return "the body at the start does not keep the margin"
    return f"the search exhausted the lattice at {cert.resolution}"
