"""``augv check-config FILE``: validate a configuration file."""

from __future__ import annotations

import argparse

from augv.app.config import DEFAULT_CONFIG_PATH, LaserConfig, load_vehicle_config
from augv.core.config import read_toml
from augv.core.errors import ConfigError
from drivers.lms2xx import Lms2xxConfig

# top-level keys of a scenario file that no configuration file has
SCENARIO_KEYS = ("name", "description", "expect", "seed", "time_limit_s", "origin", "start",
                 "obstacles", "trenches", "events", "camera", "sim_vcu", "config", "generator")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-config", help="validate a configuration file (exit 2 if invalid)")
    p.add_argument(
        "file", nargs="?", help="TOML configuration file (default: the shipped config/augv.toml)"
    )
    p.set_defaults(func=run)


def _where(laser: LaserConfig) -> str:
    dev = laser.device
    return dev.port if isinstance(dev, Lms2xxConfig) else f"{dev.host}:{dev.port}"


def _scenario_hint(path: str, exc: ConfigError) -> ConfigError:
    """The error, told that the file looks like a scenario when its keys say so."""
    try:
        table = read_toml(path)
    except ConfigError:
        return exc
    keys = [k for k in SCENARIO_KEYS if k in table]
    if not keys:
        return exc
    return ConfigError(f"{exc}. {path} looks like a scenario file (it has "
                       f"{', '.join(repr(k) for k in keys)}), not a vehicle configuration: "
                       f"check it with augv check-scenario {path}")


def run(args: argparse.Namespace) -> int:
    path = args.file or str(DEFAULT_CONFIG_PATH)
    try:
        cfg = load_vehicle_config(path)
    except ConfigError as exc:
        raise _scenario_hint(path, exc) from None
    g = cfg.nav.grid
    t = cfg.gps.transport
    gps = f"{t.port} {t.baudrate} Bd" if t.kind == "serial" else f"tcp {t.host}:{t.tcp_port}"
    lasers = ", ".join(f"{n} {laser.driver} {_where(laser)}" for n, laser in cfg.lasers.items())
    print(
        f"{path}: ok (grid {g.rows}x{g.cols} at {g.resolution_m} m, "
        f"diagonal {cfg.nav.planner.diagonal}, planner {cfg.nav.planner.implementation}; "
        f"gps {gps}; lasers {lasers or 'none'}; can {cfg.can.interface} {cfg.can.channel})"
    )
    return 0
