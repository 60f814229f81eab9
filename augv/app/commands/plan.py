"""``augv plan --cost FILE.npy --goal R,C --start R,C``: plan over a saved cost grid."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from augv.app.config import load_config
from augv.core.errors import InputError
from augv.core.grid import Grid
from augv.core.planner import plan


def _cell(text: str) -> tuple[int, int]:
    try:
        r, c = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROW,COL, got {text!r}") from None
    return r, c


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan over a saved cost grid (.npy)")
    p.add_argument("--cost", type=Path, required=True, help="2-D integer cost array (.npy)")
    p.add_argument("--goal", type=_cell, required=True, metavar="R,C")
    p.add_argument("--start", type=_cell, required=True, metavar="R,C")
    p.add_argument("--diagonal", choices=("1", "1.4"), help="default: from the configuration")
    p.add_argument("--implementation", choices=("fast", "reference"))
    p.add_argument("--config", type=Path, help="configuration file (default config/augv.toml)")
    p.add_argument("--values-out", type=Path, help="write V as .npy")
    p.add_argument("--path-out", type=Path, help="write the path as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    try:
        cost = np.load(args.cost, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read cost array {args.cost}: {exc}") from None
    result = plan(
        cost,
        args.goal,
        args.start,
        diagonal=args.diagonal or cfg.planner.diagonal,
        implementation=args.implementation or cfg.planner.implementation,
        impassable=cfg.costs.obstacle,
        unreachable=cfg.costs.unreachable,
    )
    if args.values_out:
        np.save(args.values_out, result.values)
    doc: dict[str, object] = {
        "reachable": result.reachable,
        "cost": result.cost,
        "scale": result.scale,
        "cells": result.cells.tolist(),
    }
    grid = Grid.from_config(cfg.grid)
    if grid.shape == result.values.shape:
        doc["metres"] = [[round(x, 4), round(y, 4)] for x, y in result.metres(grid)]
    text = json.dumps(doc)
    if args.path_out:
        args.path_out.write_text(text + "\n")
    summary = {k: doc[k] for k in ("reachable", "cost", "scale")}
    print(json.dumps(summary | {"cells": len(result.cells)}))
    # "no path" is a valid answer (reachable: false), not a failure of the command
    return 0
