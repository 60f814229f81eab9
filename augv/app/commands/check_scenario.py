"""``augv check-scenario FILE``: validate a scenario file (``docs/simulation.md``).

Loads it as ``augv sim`` does (every table, the route, the start with the whole body and its
margin, the overrides laid over the vehicle's configuration) and prints one line about it; a
bad file is named with its table, key, value and what is allowed, exit status 2.
``--certify`` also runs the certificate on the truth (``docs/worlds.md``) and compares its
verdict with the file's ``expect``: exit status 1 when they differ.
"""

from __future__ import annotations

import argparse
import logging

from augv.app import log as log_setup
from augv.app.config import load_config
from augv.core.errors import AugvError
from augv.world.scenario import load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-scenario", help="validate a scenario file (exit 2 if invalid)",
                       description="validate a scenario file (--certify: and its expect "
                       "against the certificate)")
    p.add_argument("file", metavar="FILE", help="a scenario file, or a shipped scenario's name")
    p.add_argument("--config", metavar="FILE",
                   help="the vehicle's configuration the overrides apply to (default: the "
                   "shipped augv.toml)")
    p.add_argument("--certify", action="store_true",
                   help="run the certificate and compare it with the file's expect")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.file)
    base = load_config(args.config).nav  # the navigation's sections
    cfg = scenario.frame_config(base)
    s = scenario.spec
    route = scenario.local_route(cfg)
    parts = [f"route {route.count} points, {route.length_m():.0f} m",
             f"{len(s.obstacles)} obstacles, {len(s.trenches)} trenches, {len(s.roads)} roads, "
             f"{len(s.events)} events", f"time limit {s.time_limit_s:g} s"]
    if s.expect is not None:
        parts.append(f"expect {s.expect}")
    g = scenario.generator
    if g:
        parts.append(f"generated: {g['family']} v{g['version']} seed {g['seed']} index "
                     f"{g['index']}")
    if args.certify:
        from augv.world.generate.problem import certify_scenario

        log_setup.configure(level=logging.WARNING)
        cert = certify_scenario(scenario, base)
        parts.append(f"certified {cert.verdict} ({cert.method}) in {cert.seconds:.2f} s")
        if s.expect is not None and cert.verdict != s.expect:
            raise AugvError(f"{scenario.path}: expect = {s.expect!r} but the certificate says "
                            f"{cert.verdict!r} ({cert.method})")
    print(f"{scenario.path}: ok (scenario {scenario.name}: {'; '.join(parts)})")
    return 0
