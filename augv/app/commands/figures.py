"""``augv figures --out DIR``: plan every shipped scenario and draw each into DIR."""

from __future__ import annotations

import argparse

from augv.app.files import FORCE_HELP, output_dir
from augv.app.views.render import cost_units, draw, picture_formats
from augv.core import scene
from augv.core.errors import AugvError
from augv.core.scene import list_scenarios, load_scenario, run_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("figures", help="plan and draw every scenario (the paper's figures)")
    p.add_argument("--out", default="out/figures",
                   help="output directory, created if needed (default out/figures)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    paths = list_scenarios()
    if not paths:
        # nothing to draw is a broken installation, not a success
        raise AugvError(
            f"no scenario files (*.toml) in {scene.SCENARIO_DIR}: the installation is incomplete "
            "(the shipped configuration package augv_config holds them in scenes/)"
        )
    picture_formats()  # matplotlib missing: say so before any work
    out_dir = output_dir(args.out, "--out", force=args.force,
                         writes=[f"{path.stem}.png" for path in paths])
    for path in paths:
        sc = load_scenario(path)
        run_ = run_scenario(sc)
        out = out_dir / f"{path.stem}.png"
        draw(run_, out, as_ascii=False)
        res = run_.result
        what = (f"path {len(res.cells)} cells, cost {cost_units(res.cost, res.scale):g}"
                if res.reachable else "no path")
        print(f"{path.stem}: {sc.name}: {what} -> {out}", flush=True)
    return 0
