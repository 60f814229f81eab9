"""A loaded scenario as the certificate takes it: the true outlines the body must keep the
margin from, the start, the route as the tracker reads it, the vehicle and the waypoint rule
from the vehicle's configuration with the scenario's overrides."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from augv.core.config import load_section, read_toml
from augv.core.frame import FrameConfig
from augv.core.resources import shipped_path
from augv.world.generate.certificate import Certificate, Problem, Rule, Vehicle, certify
from augv.world.scenario import Scenario
from augv.world.world import min_width


def shipped_nav_config() -> FrameConfig:
    """The navigation sections of the shipped vehicle configuration (``config/augv.toml``)."""
    path = shipped_path("augv.toml")
    table = read_toml(path)
    names = {f.name for f in dataclasses.fields(FrameConfig)} - {"scanners"}
    return load_section(FrameConfig, {k: v for k, v in table.items() if k in names}, str(path))


def problem_of(scenario: Scenario, base: FrameConfig | None = None) -> Problem:
    """The certificate's problem for ``scenario`` with the vehicle of ``base`` (default: the
    shipped configuration) and the scenario's overrides of it."""
    cfg = scenario.frame_config(base if base is not None else shipped_nav_config())
    s = scenario.spec
    veh = cfg.vehicle
    blocking = [np.asarray(o.outline(), np.float64) for o in s.obstacles]
    for t in s.trenches:
        outline = np.asarray(t.outline(), np.float64)
        if min_width(outline) > veh.crossable_trench_width_m + 1e-9:
            blocking.append(outline)
    # the route as the tracker gets it (close points merged), back in the world frame
    local = scenario.local_route(cfg)
    lat, lon, _ = local.frame.to_geodetic(local.east_m, local.north_m)
    e, n, _ = scenario.frame.to_enu(lat, lon)
    route = np.stack([np.asarray(e, np.float64), np.asarray(n, np.float64)], axis=1)
    w = cfg.waypoints
    return Problem(
        blocking=tuple(blocking),
        start=(s.start.x_m, s.start.y_m, math.radians(s.start.yaw_deg)),
        route=route,
        vehicle=Vehicle(width_m=veh.width_m, length_m=veh.length_m,
                        wheelbase_m=s.sim_vcu.wheelbase_m, max_steer_deg=s.sim_vcu.max_steer_deg,
                        margin_m=cfg.cspace.lateral_margin_m,
                        crossable_trench_width_m=veh.crossable_trench_width_m),
        rule=Rule(acceptance_radius_m=w.acceptance_radius_m, arrival_radius_m=w.arrival_radius_m,
                  start_radius_m=w.start_radius_m, corner_zone_m=w.corner_zone_m),
    )


def certify_scenario(scenario: Scenario, base: FrameConfig | None = None) -> Certificate:
    """:func:`augv.world.generate.certificate.certify` on a loaded scenario."""
    return certify(problem_of(scenario, base))
