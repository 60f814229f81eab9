"""``augv render SCENARIO --out fig.png`` / ``--ascii``: draw a planned scenario."""

from __future__ import annotations

import argparse
from pathlib import Path

from augv.app.render import ascii_map, ascii_values, render_png
from augv.core.planner import wavefront_values
from augv.core.scene import ScenarioRun, load_scenario, run_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="draw a scenario's cost classes, V field and path")
    p.add_argument("scenario", help="scenario file, or a name in config/scenarios/")
    p.add_argument("--out", type=Path, help="PNG file to write")
    p.add_argument("--ascii", action="store_true", help="print the picture to the terminal")
    p.add_argument("--implementation", choices=("fast", "reference"), default="fast")
    p.set_defaults(func=run)


def draw(run_: ScenarioRun, out: Path | None, as_ascii: bool) -> None:
    sc = run_.scenario
    res = run_.result
    extra = {}
    if sc.spec.diagonal == "1" and sc.grid.rows * sc.grid.cols <= 400:
        # small paper figures: show what the single wavefront gives beside the MDT (Fig. 6 vs 7)
        extra["single FIFO wavefront (no reduce)"] = wavefront_values(
            run_.costmap.cost, sc.goal, diagonal="1",
            impassable=sc.config.costs.obstacle, unreachable=sc.config.costs.unreachable,
        )
    if out is not None:
        render_png(out, sc.grid, run_.costmap, res, sc.start, sc.goal, sc.name, extra,
                   road_cost=sc.config.costs.road)
    if as_ascii:
        print(sc.name)
        print(ascii_map(run_.costmap, res, sc.start, sc.goal, sc.config.costs.road))
        if sc.grid.cols <= 25:
            print("\nV (MDT):")
            print(ascii_values(res.values, res.unreachable))
            for label, values in extra.items():
                print(f"\nV ({label}):")
                print(ascii_values(values, res.unreachable))
        unit = " (tenths)" if res.scale == 10 else ""
        print(f"path: {len(res.cells)} cells, cost {res.cost}{unit}, reachable {res.reachable}")


def run(args: argparse.Namespace) -> int:
    if args.out is None and not args.ascii:
        args.ascii = True
    run_ = run_scenario(load_scenario(args.scenario), args.implementation)
    draw(run_, args.out, args.ascii)
    return 0
