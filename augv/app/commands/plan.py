"""``augv plan --cost FILE.npy --goal=R,C --start=R,C``: plan over a saved cost grid.

Prints one JSON object: ``reachable``; ``cost``, the path's cost in the cost map's own units
(null when there is no path); ``diagonal``; ``path_cells``, the number of cells on the path; and
``values_scale``, the factor between those units and the integers of the value field written by
``--values-out`` (10 with diagonal 1.4, whose steps weigh 10 and 14; 1 with diagonal 1).
``--path-out`` writes the same object with the path itself: ``cells`` as [row, col] pairs from
start to goal, and ``metres`` as [x, y] in the vehicle frame when the grid is the configured one.
"""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

import numpy as np

from augv.app.args import add_field_option
from augv.app.commands import plain
from augv.app.config import load_config
from augv.app.files import FORCE_HELP, check_output, read_input, write_output
from augv.core.config import PlannerConfig
from augv.core.errors import InputError
from augv.core.grid import Grid
from augv.core.planner import plan, validate_costs

_CELL_HELP = (
    "the {} cell as ROW,COL: 0-based, row 0 nearest the vehicle, column 0 leftmost "
    "(write --{}=R,C when a value is negative)"
)
_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK\x03\x04"


def _cell(text: str) -> tuple[int, int]:
    try:
        r, c = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected ROW,COL (two integers, e.g. 74,37), got {text!r}"
        ) from None
    return r, c


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="plan over a saved cost grid (.npy)",
        description="Plan over a saved cost grid with the MDT.",
        epilog=plain(__doc__).split("\n\n", 1)[1],
    )
    p.add_argument(
        "--cost", required=True, metavar="FILE.npy",
        help="2-D cost array saved with numpy.save: any integer dtype or integral floats, "
        "values >= 1; costs.obstacle (9999) and above are impassable, or the dtype's largest "
        "value where it cannot hold that (255 in uint8, 127 in int8)",
    )
    p.add_argument("--goal", type=_cell, required=True, metavar="R,C",
                   help=_CELL_HELP.format("goal", "goal"))
    p.add_argument("--start", type=_cell, required=True, metavar="R,C",
                   help=_CELL_HELP.format("start", "start"))
    add_field_option(p, "--diagonal", PlannerConfig, "diagonal",
                     help="weight of a diagonal step; default: the configuration's")
    add_field_option(p, "--implementation", PlannerConfig, "implementation",
                     help="MDT kernels; default: the configuration's")
    p.add_argument("--config", type=Path, help="configuration file (default config/augv.toml)")
    p.add_argument("--values-out", metavar="V.npy",
                   help="write the value field V as .npy (int64, cost x values_scale; k where "
                   "there is no path)")
    p.add_argument("--path-out", metavar="PATH.json", help="write the result with the path")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(func=run)


def load_cost_array(path: str) -> np.ndarray:
    """The array in the ``.npy`` file ``path``, or an InputError saying what the file is."""
    data = read_input(path, "NumPy array file", "--cost")
    where = f"--cost {path}"
    if not data:
        raise InputError(f"{where}: empty file, not a NumPy array file (.npy)")
    if data.startswith(_ZIP_MAGIC):
        raise InputError(f"{where}: a .npz archive; give one array saved with numpy.save (.npy)")
    if not data.startswith(_NPY_MAGIC):
        raise InputError(f"{where}: not a NumPy array file (.npy)")
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc) or "Object arrays" in str(exc):
            raise InputError(f"{where}: holds Python objects, not numbers") from None
        raise InputError(f"{where}: a damaged NumPy array file: {exc}") from None
    except (EOFError, OSError) as exc:
        raise InputError(f"{where}: a damaged NumPy array file: {exc}") from None
    return np.asarray(array)


def run(args: argparse.Namespace) -> int:
    # outputs first: a typo in a path must not cost the work before it; no output is an input
    inputs = [("--cost", args.cost), ("--config", args.config)]
    for option, path in (("--values-out", args.values_out), ("--path-out", args.path_out)):
        if path:
            check_output(path, option, force=args.force, inputs=inputs)
    if args.values_out and args.path_out and Path(args.values_out).resolve() == \
            Path(args.path_out).resolve():
        raise InputError(f"--path-out {args.path_out}: is --values-out too; give two files")
    cfg = load_config(args.config)
    raw = load_cost_array(args.cost)
    try:
        validate_costs(raw, cfg.nav.costs.obstacle)
    except InputError as exc:
        raise InputError(f"--cost {args.cost}: {exc}") from None
    diagonal = args.diagonal or cfg.nav.planner.diagonal
    result = plan(
        raw,  # validated above; given as it is so that a message quotes the user's own values
        args.goal,
        args.start,
        diagonal=diagonal,
        implementation=args.implementation or cfg.nav.planner.implementation,
        impassable=cfg.nav.costs.obstacle,
        unreachable=cfg.nav.costs.unreachable,
    )
    scale = result.scale
    if not result.reachable:
        units: int | float | None = None
    elif result.cost % scale == 0:
        units = result.cost // scale
    else:
        units = result.cost / scale
    summary: dict[str, object] = {
        "reachable": result.reachable,
        "cost": units,
        "diagonal": diagonal,
        "path_cells": len(result.cells),
        "values_scale": scale,
    }
    if args.values_out:
        buf = io.BytesIO()
        np.save(buf, result.values)
        write_output(args.values_out, buf.getvalue(), "--values-out", force=args.force)
    if args.path_out:
        doc = summary | {"cells": result.cells.tolist()}
        grid = Grid.from_config(cfg.nav.grid)
        if grid.shape == result.values.shape:
            doc["metres"] = [[round(x, 4), round(y, 4)] for x, y in result.metres(grid)]
        write_output(args.path_out, (json.dumps(doc) + "\n").encode(), "--path-out",
                     force=args.force)
    # "no path" is a valid answer (reachable: false), not a failure of the command
    print(json.dumps(summary))
    return 0
