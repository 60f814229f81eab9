"""``augv sim --fast [SCENARIO] [--seeds N] [--seed FIRST] [--json] [--out DIR]``: drive a
scenario in the simulated world.

``--fast`` runs the navigation frame in a closed loop with the world on simulated time, every
device speaking its real bytes to the real decoders (``docs/simulation.md``), as fast as the
machine goes. SCENARIO is a shipped scenario's name (default ``loop-1km``) or a path to a
scenario file. One run per seed, from FIRST (default: the scenario's seed); a summary table
(``rich``), or with ``--json`` one JSON object per run. ``--out DIR`` draws each run: the world
and the tracks, and a timeline; and records it, ``DIR/run.mcap`` (``DIR/<scenario>-seed<N>.mcap``
for each of several seeds: every device's bytes as the decoders got them, the bus, every frame,
docs/recording.md), which ``augv replay`` replays. Exit status 0 when no run's vehicle met an
obstacle or a trench it cannot cross, 1 when one did, 2 for a bad scenario, configuration or option.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
from pathlib import Path

from augv import __version__
from augv.app import log as log_setup
from augv.app.config import AugvConfig, load_config
from augv.app.run_recorder import Attachment, McapSink, RecorderOptions, RunRecorder, config_text
from augv.core.errors import AugvError, InputError
from augv.core.protocols.can import DEFAULT_DBC_PATH
from augv.world.fast import LMS2XX_MODE, Devices, FastRun
from augv.world.runlog import summarise
from augv.world.scenario import DEFAULT_SCENARIO, Scenario, load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="drive a scenario in the simulated world (--fast: on simulated time)",
        description=__doc__.split("\n\n", 1)[0].split(": ", 1)[1],
    )
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, metavar="SCENARIO",
                   help=f"a shipped scenario or a scenario file (default {DEFAULT_SCENARIO})")
    p.add_argument("--fast", action="store_true",
                   help="on simulated time, every device in-process (the only mode built yet)")
    p.add_argument("--seeds", type=int, default=1, metavar="N", help="runs, one per seed")
    p.add_argument("--seed", type=int, default=None, metavar="FIRST",
                   help="the first seed (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="one JSON object per run")
    p.add_argument("--out", metavar="DIR", help="write pictures of each run into DIR")
    p.add_argument("--config", metavar="FILE",
                   help="the vehicle's configuration (default: the shipped augv.toml)")
    p.add_argument("--verbose", action="store_true",
                   help="log the navigation's events (JSON lines on stderr)")
    p.set_defaults(func=run)


def devices_for(scenario: Scenario, cfg: AugvConfig) -> Devices:
    """The device side of ``cfg`` with the scenario's simulated GPS and VCU."""
    lasers = {name: laser.device for name, laser in cfg.lasers.items()}
    return Devices(lasers=lasers, can=cfg.can, vcu=scenario.spec.sim_vcu, gps=scenario.spec.gps)


def configure(scenario: Scenario, config: str | None = None) -> tuple[AugvConfig, Devices]:
    """The vehicle's configuration with the scenario's overrides, and its devices."""
    base = load_config(config)
    cfg = scenario.frame_config(base)
    assert isinstance(cfg, AugvConfig)
    return cfg, devices_for(scenario, cfg)


def route_text(scenario: Scenario) -> bytes:
    """The scenario's route as a CSV route file whose numbers read back exactly (the shortest
    repr of each float), so a replay drives the very route the run drove."""
    rows = ["lat,lon,name,speed_limit_mps"]
    for p in scenario.route.points:
        limit = "" if p.speed_limit_mps is None else repr(p.speed_limit_mps)
        name = (p.name or "").replace(",", " ")
        rows.append(f"{p.lat_deg!r},{p.lon_deg!r},{name},{limit}")
    return ("\n".join(rows) + "\n").encode()


def recorder_for_run(
    fr: FastRun, scenario: Scenario, cfg: AugvConfig, seed: int, path: Path
) -> RunRecorder:
    """A run recorder writing ``path`` for the fast run ``fr``: its configuration and route
    attached, the scenario and seed in the metadata."""
    devices = fr.recorded_devices()
    meta = {"augv": {
        "version": __version__, "command": shlex.join(sys.argv), "scenario": scenario.name,
        "seed": str(seed), "clock": "log times are the simulation's own seconds, in ns",
        "config": "config/augv.toml", "route": "route/route.csv", "dbc": "config/augv.dbc",
        "mode": "sim --fast",
    }}
    files = [
        Attachment("config/augv.toml", "application/toml", config_text(cfg)),
        Attachment("route/route.csv", "text/csv", route_text(scenario)),
        Attachment("config/augv.dbc", "text/plain",
                   Path(cfg.can.dbc or DEFAULT_DBC_PATH).read_bytes()),
    ]
    # the fast mode's LMS2xx is set to its measuring mode, not configured through its bytes;
    # simulated time never waits for the writer, so nothing may be dropped
    options = {d: {"measuring_mode": str(LMS2XX_MODE)} for d, f in devices.items()
               if f == "lms2xx"}
    try:
        sink = McapSink(path, metadata=meta, attachments=files)
    except OSError as exc:
        raise InputError(f"--out {path.parent}: cannot write {path.name}: {exc.strerror}") \
            from None
    return RunRecorder(cfg, devices, [sink], RecorderOptions(queue_items=1_000_000),
                       channel_metadata=options)


def _check_args(args: argparse.Namespace) -> None:
    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}: allowed is an integer >= 1")
    if args.seed is not None and not 0 <= args.seed < 2**32:
        raise InputError(f"--seed {args.seed}: allowed is an integer from 0 to 2**32-1")
    if args.out is not None:
        out = Path(args.out)
        if not out.is_dir():
            raise InputError(f"--out {args.out}: no such folder (it must exist)")


def run(args: argparse.Namespace) -> int:
    if not args.fast:
        raise AugvError("real-time mode is not built yet; use --fast")
    _check_args(args)
    if not args.verbose:  # a run logs every waypoint and every estimator decision
        log_setup.configure(level=logging.WARNING)
    scenario = load_scenario(args.scenario)
    cfg, devices = configure(scenario, args.config)
    first = scenario.spec.seed if args.seed is None else args.seed
    summaries = []
    for seed in range(first, first + args.seeds):
        if not args.json:
            print(f"augv sim: {scenario.name} seed {seed} ...", file=sys.stderr, flush=True)
        fr = FastRun(scenario, cfg, devices, seed)
        rec = None
        if args.out is not None:
            name = "run.mcap" if args.seeds == 1 else f"{scenario.name}-seed{seed}.mcap"
            rec = recorder_for_run(fr, scenario, cfg, seed, Path(args.out) / name)
            fr.recording = rec
            rec.start()
        try:
            log = fr.run()
        finally:
            if rec is not None:
                rec.close()
                print(f"augv sim: wrote {Path(args.out) / name}", file=sys.stderr)
        summary = summarise(log)
        summaries.append(summary)
        if args.json:
            print(json.dumps(summary), flush=True)
        if args.out is not None:
            from augv.app.sim_pictures import draw_run

            for path in draw_run(scenario, log, Path(args.out),
                                 cfg.vehicle.crossable_trench_width_m,
                                 cfg.cspace.lateral_margin_m):
                print(f"augv sim: wrote {path}", file=sys.stderr)
    if not args.json:
        from augv.app.sim_table import print_table

        print_table(summaries)
    return 1 if any(int(s["collisions"]) > 0 for s in summaries) else 0  # type: ignore[call-overload]
