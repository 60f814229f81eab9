"""``augv check-config FILE``: validate a configuration file."""

from __future__ import annotations

import argparse

from augv.core.config import load_config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-config", help="validate a configuration file (exit 2 if invalid)")
    p.add_argument("file", help="TOML configuration file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.file)
    g = cfg.grid
    print(
        f"{args.file}: ok (grid {g.rows}x{g.cols} at {g.resolution_m} m, "
        f"diagonal {cfg.planner.diagonal}, planner {cfg.planner.implementation})"
    )
    return 0
