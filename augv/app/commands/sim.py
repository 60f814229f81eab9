"""``augv sim [--fast] [SCENARIO] [--seeds N] [--seed FIRST] [--json] [--out DIR]``: drive a
scenario in the simulated world.

Without ``--fast`` the run is in real time: the unmodified vehicle process ``augv run`` drives
the simulated vehicle through the simulated devices — pseudo-terminals, TCP on 127.0.0.1 and a CAN
bus on loopback multicast, inside a private network namespace the command enters itself
(:mod:`augv.app.sim.realtime`) — with a progress bar, a summary table, and a run directory
(``--out DIR``, default ``out/sim/SCENARIO-seedN``) holding the process's configuration and log,
the summary and the pictures. One seed per real-time run. A run directory that holds an
earlier run is refused, naming it, unless ``--force`` (which replaces that run's files); nothing
else in it is touched. Exit status 0 when the vehicle met nothing and the process ended cleanly
(exit 0 after a SHUTDOWN stop on the bus), 1 otherwise, 130 on Ctrl-C (the summary of what
happened until then). The process's status socket is the run directory's ``status.sock``
(printed at the start; ``augv status`` finds it from here).

``--fast`` runs the navigation frame in a closed loop with the world on simulated time, every
device speaking its real bytes to the real decoders (``docs/simulation.md``), as fast as the
machine goes. One run per seed, from FIRST (default: the scenario's seed); ``--out DIR`` draws
each run into DIR and records it as ``DIR/run.mcap`` (``DIR/<scenario>-seed<N>.mcap`` for each
of several seeds: every device's bytes as the decoders got them, the bus, every frame;
``docs/recording.md``), which ``augv replay`` replays; files of an earlier run there are refused
without ``--force`` as well. Exit status 0 when no run's vehicle met an
obstacle or a trench it cannot cross, 1 when one did.

SCENARIO is a shipped scenario's name (default ``loop-1km``) or a path to a scenario file. A
summary table (``rich``), or with ``--json`` one JSON object per run. The pictures: the world and
the tracks, and a timeline. Exit status 2 for a bad scenario, configuration or option.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from augv.app import log as log_setup
from augv.app.commands import plain
from augv.app.files import FORCE_HELP, output_dir
from augv.app.sim.setup import configure, recorder_for_run
from augv.core.errors import InputError
from augv.world.fast import FastRun
from augv.world.runlog import summarise
from augv.world.scenario import DEFAULT_SCENARIO, load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="drive a scenario in the simulated world (--fast: on simulated time)",
        description=plain(__doc__).split("\n\n", 1)[0].split(": ", 1)[1],
    )
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, metavar="SCENARIO",
                   help=f"a shipped scenario or a scenario file (default {DEFAULT_SCENARIO})")
    p.add_argument("--fast", action="store_true",
                   help="on simulated time, every device in-process, as fast as it goes "
                   "(default: real time, the vehicle process against simulated devices)")
    p.add_argument("--seeds", type=int, default=1, metavar="N", help="runs, one per seed")
    p.add_argument("--seed", type=int, default=None, metavar="FIRST",
                   help="the first seed (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="one JSON object per run")
    p.add_argument("--out", metavar="DIR",
                   help="the run directory (real time; default out/sim/SCENARIO-seedN), or "
                   "where the pictures go (--fast); made if missing")
    p.add_argument("--config", metavar="FILE",
                   help="the vehicle's configuration (default: the shipped augv.toml; in real "
                   "time augv-sim.toml, and the simulated devices are laid over any file)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--verbose", action="store_true",
                   help="log the navigation's events (JSON lines on stderr)")
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}: allowed is an integer >= 1")
    if args.seeds > 1 and not args.fast:
        raise InputError(f"--seeds {args.seeds}: a real-time run drives one seed; "
                         "allowed with --fast")
    if args.seed is not None and not 0 <= args.seed < 2**32:
        raise InputError(f"--seed {args.seed}: allowed is an integer from 0 to 2**32-1")


def _run_folder(args: argparse.Namespace, folder: Path, names: list[str]) -> Path:
    """The run directory, made if missing; refused if it holds an earlier run's ``names``."""
    label = "--out" if args.out is not None else "run directory"
    return output_dir(folder, label, force=args.force, writes=names)


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    if not args.fast:
        return _run_realtime(args)
    if not args.verbose:  # a run logs every waypoint and every estimator decision
        log_setup.configure(level=logging.WARNING)
    scenario = load_scenario(args.scenario)
    cfg, devices = configure(scenario, args.config)
    first = scenario.spec.seed if args.seed is None else args.seed
    if args.out is not None:
        from augv.app.sim.pictures import picture_names

        names = ["run.mcap"] if args.seeds == 1 else []
        for seed in range(first, first + args.seeds):
            names += [f"{scenario.name}-seed{seed}.mcap"] * (args.seeds > 1)
            names += picture_names(scenario.name, seed)
        _run_folder(args, Path(args.out), names)
    summaries = []
    for seed in range(first, first + args.seeds):
        if not args.json:
            print(f"augv sim: {scenario.name} seed {seed} ...", file=sys.stderr, flush=True)
        fr = FastRun(scenario, cfg.nav, devices, seed)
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
            from augv.app.sim.pictures import draw_run

            for path in draw_run(scenario, log, Path(args.out),
                                 cfg.nav.vehicle.crossable_trench_width_m,
                                 cfg.nav.cspace.lateral_margin_m):
                print(f"augv sim: wrote {path}", file=sys.stderr)
    if not args.json:
        from augv.app.sim.table import print_table

        print_table(summaries)
    return 1 if any(int(s["collisions"]) > 0 for s in summaries) else 0  # type: ignore[call-overload]


def _run_realtime(args: argparse.Namespace) -> int:
    from augv.app.sim import realtime as rt

    # everything a bad option or file can be is found before the namespace is entered
    scenario = load_scenario(args.scenario)
    base = Path(args.config) if args.config else rt.SIM_CONFIG
    cfg, devices = configure(scenario, str(base))
    seed = scenario.spec.seed if args.seed is None else args.seed
    folder = Path(args.out) if args.out else Path("out") / "sim" / f"{scenario.name}-seed{seed}"
    if not rt.inside_namespace():
        from augv.app.sim.pictures import picture_names

        _run_folder(args, folder, [*rt.RUN_FILES, *picture_names(scenario.name, seed)])
        argv = ["sim", str(scenario.path), "--seed", str(seed), "--out", str(folder.resolve()),
                "--config", str(base.resolve())]
        argv += ["--json"] * args.json + ["--verbose"] * args.verbose + ["--force"] * args.force
        return rt.run_in_namespace(argv)
    if not args.verbose:
        log_setup.configure(level=logging.WARNING)
    folder.mkdir(parents=True, exist_ok=True)  # checked outside the namespace
    return rt.drive(scenario, cfg, devices, seed, folder, base, as_json=args.json,
                    force=args.force)
