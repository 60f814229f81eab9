"""``augv worlds list`` / ``augv worlds generate FAMILY --count N --seed S --out DIR``:
procedural worlds, each certified on the truth (``docs/worlds.md``).

``list`` names the families and their parameters. ``generate`` writes worlds 0 .. N-1 of a
family for a seed as ``<family>-s<seed>-<index:04d>.toml`` (the same arguments give the same
bytes), one line per world (its file, the certificate's verdict and method, the certificate's
time), then a summary: the verdicts, the draws the certificate could not decide (drawn again),
and the certificate's time per world (median and 90th percentile). ``--json``: one JSON object
per world instead. Exit status 2 for a bad family, count, seed or folder.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
from pathlib import Path

from augv.app import log as log_setup
from augv.app.config import load_config
from augv.app.files import FORCE_HELP, output_dir
from augv.core.errors import InputError
from augv.world.generate import FAMILIES, MAX_SEED, family_named, make_world
from augv.world.generate.family import COMMON
from augv.world.generate.make import world_name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("worlds", help="procedural worlds, each certified on the truth",
                       description="procedural worlds nobody tuned on, each certified on the "
                       "truth (docs/worlds.md): 'list' the families, 'generate' worlds of one")
    p.add_argument("action", choices=("list", "generate"), metavar="ACTION",
                   help="list: the families and their parameters; generate: write worlds")
    p.add_argument("family", nargs="?", metavar="FAMILY",
                   help="generate: one of " + ", ".join(FAMILIES))
    p.add_argument("--count", type=int, default=1, metavar="N", help="worlds (default 1)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="the seed (default 0)")
    p.add_argument("--out", metavar="DIR", help="generate: the folder (made if missing)")
    p.add_argument("--config", metavar="FILE",
                   help="the vehicle's configuration (default: the shipped augv.toml)")
    p.add_argument("--json", action="store_true", help="one JSON object per world")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.action == "list":
        if args.family is not None:
            raise InputError(f"FAMILY {args.family!r}: list takes none")
        return run_list(args)
    return run_generate(args)


def run_list(args: argparse.Namespace) -> int:
    for fam in FAMILIES.values():
        print(f"{fam.name}: {fam.description}")
        for par in fam.parameters:
            print(f"  {par.name}: {par.allowed} ({par.doc})")
    print("every family also draws:")
    for par in COMMON:
        print(f"  {par.name}: {par.allowed} ({par.doc})")
    return 0


def _check(args: argparse.Namespace) -> Path:
    if args.family is None:
        raise InputError("generate needs a FAMILY: allowed are " + ", ".join(FAMILIES))
    family_named(args.family)
    if args.out is None:
        raise InputError("generate needs --out DIR, the folder the worlds go to")
    if args.count < 0:
        raise InputError(f"--count {args.count}: allowed is an integer >= 0")
    if not 0 <= args.seed <= MAX_SEED:
        raise InputError(f"--seed {args.seed}: allowed is an integer from 0 to {MAX_SEED}")
    # the same family, seed and index make the same file: one that exists is not overwritten
    names = [f"{world_name(args.family, args.seed, i)}.toml" for i in range(args.count)]
    return output_dir(args.out, "--out", force=args.force, writes=names)


def run_generate(args: argparse.Namespace) -> int:
    out = _check(args)
    log_setup.configure(level=logging.WARNING)  # the tracker's check logs every waypoint
    # the navigation's sections of the vehicle's configuration
    base = load_config(args.config).nav if args.config else None
    fam = family_named(args.family)
    verdicts: dict[str, int] = {}
    seconds: list[float] = []
    redrawn = 0
    for i in range(args.count):
        made = make_world(fam, args.seed, i, out, base)
        c = made.certificate
        verdicts[c.verdict] = verdicts.get(c.verdict, 0) + 1
        seconds.append(c.seconds)
        redrawn += made.attempts - 1
        if args.json:
            print(json.dumps({"path": str(made.path), "family": fam.name, "seed": args.seed,
                              "index": i, "expect": c.verdict, "method": c.method,
                              "resolution": c.resolution, "expansions": c.expansions,
                              "path_length_m": c.path_length_m,
                              "min_clearance_m": c.min_clearance_m,
                              "attempts": made.attempts, "certificate_s": round(c.seconds, 4)}),
                  flush=True)
        else:
            print(f"{made.path}: {c.verdict} ({c.method}), certified in {c.seconds:.2f} s",
                  flush=True)
    if not args.json and seconds:
        q = statistics.quantiles(seconds, n=10, method="inclusive") if len(seconds) > 1 else (
            seconds * 9)
        shares = ", ".join(f"{k} {v}" for k, v in sorted(verdicts.items()))
        print(f"{fam.name} seed {args.seed}: {len(seconds)} worlds: {shares}; {redrawn} draws "
              f"undecided and drawn again; certificate {statistics.median(seconds):.2f} s a "
              f"world (median), {q[8]:.2f} s (90th percentile)")
    return 0
