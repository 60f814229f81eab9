"""``augv check-config FILE``: validate a configuration file."""

from __future__ import annotations

import argparse

from augv.app.config import DEFAULT_CONFIG_PATH, LaserConfig, load_vehicle_config
from drivers.lms2xx import Lms2xxConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-config", help="validate a configuration file (exit 2 if invalid)")
    p.add_argument(
        "file", nargs="?", help="TOML configuration file (default: the shipped config/augv.toml)"
    )
    p.set_defaults(func=run)


def _where(laser: LaserConfig) -> str:
    dev = laser.device
    return dev.port if isinstance(dev, Lms2xxConfig) else f"{dev.host}:{dev.port}"


def run(args: argparse.Namespace) -> int:
    path = args.file or str(DEFAULT_CONFIG_PATH)
    cfg = load_vehicle_config(path)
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
