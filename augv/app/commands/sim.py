"""``augv sim [--fast] [SCENARIO] [--seeds N] [--seed FIRST] [--json] [--out DIR]``: drive a
scenario in the simulated world.

Without ``--fast`` the run is in real time: the unmodified vehicle process ``augv run`` drives
the simulated vehicle through the simulated devices — pseudo-terminals, TCP on 127.0.0.1 and a CAN
bus on loopback multicast, inside a private network namespace the command enters itself
(:mod:`augv.app.sim_realtime`) — with a progress bar, a summary table, and a run directory
(``--out DIR``, default ``out/sim/SCENARIO-seedN``) holding the process's configuration and log,
the summary and the pictures. One seed per real-time run. Exit status 0 when the vehicle met
nothing and the process ended cleanly (exit 0 after a SHUTDOWN stop on the bus), 1 otherwise.

``--fast`` runs the navigation frame in a closed loop with the world on simulated time, every
device speaking its real bytes to the real decoders (``docs/simulation.md``), as fast as the
machine goes. One run per seed, from FIRST (default: the scenario's seed); ``--out DIR`` draws
each run into DIR and records it as ``DIR/run.mcap`` (``DIR/<scenario>-seed<N>.mcap`` for each
of several seeds: every device's bytes as the decoders got them, the bus, every frame;
``docs/recording.md``), which ``augv replay`` replays. Exit status 0 when no run's vehicle met an
obstacle or a trench it cannot cross, 1 when one did.

SCENARIO is a shipped scenario's name (default ``loop-1km``) or a path to a scenario file. A
summary table (``rich``), or with ``--json`` one JSON object per run. The pictures: the world and
the tracks, and a timeline. Exit status 2 for a bad scenario, configuration or option.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
from pathlib import Path

from augv.app import log as log_setup
from augv.app.config import AugvConfig, load_config
from augv.app.recording.truth import TruthFeed
from augv.app.run_recorder import (
    SIMULATED_CLOCK,
    Attachment,
    McapSink,
    RecorderOptions,
    RunRecorder,
    run_metadata,
)
from augv.core.errors import InputError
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


def recorder_for_run(
    fr: FastRun, scenario: Scenario, cfg: AugvConfig, seed: int, path: Path
) -> RunRecorder:
    """A run recorder writing ``path`` for the fast run ``fr``: its configuration and route
    attached, the scenario and seed in the metadata, the world's truth beside the estimate."""
    devices = fr.recorded_devices()
    meta, files = run_metadata(
        command=shlex.join(sys.argv), cfg=cfg,
        route=Attachment("route/route.csv", "text/csv", scenario.route_csv().encode()),
        dbc_path=cfg.can.dbc or DEFAULT_DBC_PATH, scenario=scenario.name, seed=str(seed),
        clock=SIMULATED_CLOCK,
    )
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
                       channel_metadata=options, truth=TruthFeed(fr.world, fr.nav_to_world))


def _check_args(args: argparse.Namespace) -> None:
    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}: allowed is an integer >= 1")
    if args.seeds > 1 and not args.fast:
        raise InputError(f"--seeds {args.seeds}: a real-time run drives one seed; "
                         "allowed with --fast")
    if args.seed is not None and not 0 <= args.seed < 2**32:
        raise InputError(f"--seed {args.seed}: allowed is an integer from 0 to 2**32-1")
    if args.out is not None:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {args.out}: is a file; allowed is a folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out {args.out}: cannot be made: {exc.strerror}") from None


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    if not args.fast:
        return _run_realtime(args)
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


def _run_realtime(args: argparse.Namespace) -> int:
    from augv.app import sim_realtime as rt

    # everything a bad option or file can be is found before the namespace is entered
    scenario = load_scenario(args.scenario)
    base = Path(args.config) if args.config else rt.SIM_CONFIG
    cfg, devices = configure(scenario, str(base))
    seed = scenario.spec.seed if args.seed is None else args.seed
    folder = Path(args.out) if args.out else Path("out") / "sim" / f"{scenario.name}-seed{seed}"
    if not rt.inside_namespace():
        argv = ["sim", str(scenario.path), "--seed", str(seed), "--out", str(folder.resolve()),
                "--config", str(base.resolve())]
        argv += ["--json"] * args.json + ["--verbose"] * args.verbose
        return rt.run_in_namespace(argv)
    if not args.verbose:
        log_setup.configure(level=logging.WARNING)
    folder.mkdir(parents=True, exist_ok=True)
    return rt.drive(scenario, cfg, devices, seed, folder, base, as_json=args.json)
