"""``augv figures --out DIR``: plan every scenario in config/scenarios/ and draw each."""

from __future__ import annotations

import argparse
from pathlib import Path

from augv.app.commands.render import draw
from augv.core.scene import list_scenarios, load_scenario, run_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("figures", help="plan and draw every scenario (the paper's figures)")
    p.add_argument("--out", type=Path, default=Path("out/figures"), help="output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for path in list_scenarios():
        sc = load_scenario(path)
        run_ = run_scenario(sc)
        out = args.out / f"{path.stem}.png"
        draw(run_, out, as_ascii=False)
        res = run_.result
        cost = res.cost / res.scale if res.reachable else None
        print(f"{path.stem}: {sc.name}: path {len(res.cells)} cells, cost {cost} -> {out}")
    return 0
