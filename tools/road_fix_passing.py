"""Passing distances at the route's waypoints, with and without the road fix, by the truth.

    python -m tools.road_fix_passing loop-1km --seeds 5 --seed 1 --jobs 2
    python -m tools.road_fix_passing my-scenario.toml --config my-augv.toml --json out/wp.jsonl

Each seed is run twice in fast mode (:class:`augv.world.fast.FastRun`, the real frame step with
the simulated camera and receiver), once as configured and once with ``[road_fix] enabled =
false``, and for each run the true track's approach to every waypoint is taken from the run's
verdict (:mod:`augv.world.passing`). Waypoints on a road (inside the world's road area) and off
one are summarised apart (median, 95th percentile, largest); the start waypoint, where the
vehicle is put, is left out. One line per seed and run, then both runs over all seeds; ``--json``
writes every waypoint of every run as JSON lines.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from augv.app import log as log_setup
from augv.app.sim.setup import configure
from augv.world.fast import FastRun
from augv.world.passing import passing_distances, spread
from augv.world.runlog import summarise
from augv.world.scenario import load_scenario

RUNS = ("without", "with")  # the road fix off, as configured


def run_one(scenario_name: str, config: str | None, seed: int, road_fix: bool) -> dict:
    """One fast run: its summary and every waypoint's passing distance."""
    log_setup.configure(level=logging.WARNING)
    scenario = load_scenario(scenario_name)
    cfg, devices = configure(scenario, config)
    nav = cfg.nav
    if not road_fix:
        nav = dataclasses.replace(nav, road_fix=dataclasses.replace(nav.road_fix, enabled=False))
    fr = FastRun(scenario, nav, devices, seed)
    log = fr.run()
    summary = summarise(log)
    stats = fr.state.estimator.stats if fr.state.estimator is not None else {}
    return {
        "scenario": scenario.name, "seed": seed, "run": RUNS[road_fix],
        "arrived": summary["arrived"], "collisions": summary["collisions"],
        "waypoints_reached": summary["waypoints_reached"],
        "waypoints_total": summary["waypoints_total"],
        "road_used": stats.get("road_used", 0),
        "road_refused": {k[len("road_refused_"):]: v for k, v in sorted(stats.items())
                         if k.startswith("road_refused_")},
        "waypoints": [dataclasses.asdict(p) for p in passing_distances(log, fr.world)],
    }


def _split(result: dict) -> tuple[list[float], list[float]]:
    wps = [w for w in result["waypoints"] if w["index"] > 0]
    return ([w["distance_m"] for w in wps if w["on_road"]],
            [w["distance_m"] for w in wps if not w["on_road"]])


def _fmt(s: dict) -> str:
    if not s["count"]:
        return "-"
    return f"{s['median_m']:.2f} / {s['p95_m']:.2f} / {s['max_m']:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", help="a shipped scenario's name or a scenario file")
    ap.add_argument("--seeds", type=int, default=1, help="how many seeds (default 1)")
    ap.add_argument("--seed", type=int, default=1, help="the first seed (default 1)")
    ap.add_argument("--config", default=None, help="the vehicle's configuration file")
    ap.add_argument("--jobs", type=int, default=1, help="runs at once (default 1)")
    ap.add_argument("--json", type=Path, default=None, help="write every waypoint here")
    args = ap.parse_args(argv)
    jobs = [(args.scenario, args.config, s, fix)
            for s in range(args.seed, args.seed + args.seeds) for fix in (False, True)]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(run_one, *zip(*jobs, strict=True)))
    out = sys.stdout
    out.write("| seed | road fix | arrived | on road: median / p95 / max (m) | "
              "off road: median / p95 / max (m) | road measurements used |\n")
    out.write("|---|---|---|---|---|---|\n")
    pooled: dict[str, tuple[list[float], list[float]]] = {r: ([], []) for r in RUNS}
    for r in results:
        on, off = _split(r)
        pooled[r["run"]][0].extend(on)
        pooled[r["run"]][1].extend(off)
        arrived = f"{r['waypoints_reached']}/{r['waypoints_total']}" + (
            "" if r["arrived"] else " (not arrived)") + (
            f", {r['collisions']} contacts" if r["collisions"] else "")
        out.write(f"| {r['seed']} | {r['run']} | {arrived} | {_fmt(spread(on))} | "
                  f"{_fmt(spread(off))} | {r['road_used']} |\n")
    for run in RUNS:
        on, off = pooled[run]
        out.write(f"| all | {run} | | {_fmt(spread(on))} ({len(on)}) | "
                  f"{_fmt(spread(off))} ({len(off)}) | |\n")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        with args.json.open("w") as f:
            for r in results:
                f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
