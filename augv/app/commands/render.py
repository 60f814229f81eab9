"""``augv render SCENARIO --out fig.png`` / ``--ascii``: draw a planned scenario."""

from __future__ import annotations

import argparse

from augv.app.args import add_field_option
from augv.app.files import FORCE_HELP
from augv.app.views.render import check_picture_path, draw
from augv.core.config import PlannerConfig
from augv.core.scene import load_scenario, run_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="draw a scenario's cost classes, V field and path")
    p.add_argument("scenario", help="scenario file, or a name in config/scenes/")
    p.add_argument("--out", help="picture to write: .png, or .svg, .pdf and the other formats "
                   "matplotlib writes (the folder must exist)")
    p.add_argument("--ascii", action="store_true", help="print the picture to the terminal")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    add_field_option(p, "--implementation", PlannerConfig, "implementation",
                     help="MDT kernels", default="fast")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.out is None and not args.ascii:
        args.ascii = True
    out = (check_picture_path(args.out, "--out", force=args.force,
                              inputs=[("SCENARIO", args.scenario)])
           if args.out is not None else None)
    run_ = run_scenario(load_scenario(args.scenario), args.implementation)
    draw(run_, out, args.ascii)
    return 0
