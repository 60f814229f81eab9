"""``augv campaign SCENARIO... --out DIR``: run scenarios × seeds on a Dask cluster; one
Parquet row a run, and a report.

SCENARIO is a scenario file, a folder of them (every ``*.toml`` in it) or a shipped scenario's
name; ``--family NAME --count N --gen-seed S`` adds N worlds of a generated family, written
into ``DIR/worlds/``. Each is run once per seed, from FIRST (default: each scenario's own), with
``augv sim --fast``'s closed loop. The runs go to a local cluster of ``--workers`` processes
(default: one a core), or to the cluster at ``--scheduler tcp://HOST:PORT``.

DIR gets ``runs.parquet`` (one row a run: every summary key, the world, the seed, the version,
the wall time, the worker, the error if any; rewritten as rows come, so it is always whole),
``report.md`` with its pictures, ``campaign.json`` (what was asked), and for each failed run
``runs/<run>/`` (its summary, recording and pictures). ``augv campaign report DIR`` writes the
report again; ``augv campaign rerun DIR ROW`` runs one row again, in this process, and says
whether it gives the same summary. Exit status 0 when every run passed, 1 when one failed or
had an error, 2 for a bad option or file, 130 on Ctrl-C and 143 on SIGTERM (the rows so far are
kept; ``--resume`` goes on). See ``docs/campaigns.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import sys
from pathlib import Path
from typing import Any

from augv.app.commands import plain
from augv.core.errors import InputError

CAMPAIGN_FILE = "campaign.json"
ACTIONS = ("report", "rerun")
# what --force clears from DIR (nothing else there is touched)
OWN_FILES = ("runs.parquet", "report.md", "report-clearance.png", "report-rates.png",
             CAMPAIGN_FILE)
OWN_FOLDERS = ("runs", "worlds")
# the options of a campaign run, which report and rerun do not take
RUN_OPTIONS = ("family", "count", "gen_seed", "seeds", "seed", "config", "time_limit_s",
               "run_timeout_s", "workers", "scheduler", "resume", "force", "no_record")
SCHEDULER = re.compile(r"^(tcp|tls)://[^\s/:]+:\d{1,5}$")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "campaign",
        help="run scenarios x seeds on a Dask cluster; Parquet rows and a report",
        description=plain(__doc__).split("\n\n", 1)[0].split(": ", 1)[1],
        epilog="also: augv campaign report DIR; augv campaign rerun DIR ROW",
    )
    p.add_argument("items", nargs="*", metavar="SCENARIO",
                   help="scenario files, folders of them, shipped names; or 'report DIR', "
                   "'rerun DIR ROW'")
    p.add_argument("--out", metavar="DIR", help="the campaign's folder (required for a run)")
    p.add_argument("--family", action="append", default=[], metavar="NAME",
                   help="a generated family (augv.world.generate); may be repeated")
    p.add_argument("--count", type=int, default=10, metavar="N",
                   help="worlds of each family (default 10)")
    p.add_argument("--gen-seed", type=int, default=1, metavar="S",
                   help="the generator's seed (default 1)")
    p.add_argument("--seeds", type=int, default=1, metavar="N", help="runs of each world")
    p.add_argument("--seed", type=int, default=None, metavar="FIRST",
                   help="the first seed (default: each scenario's)")
    p.add_argument("--config", metavar="FILE",
                   help="the vehicle's configuration (default: the shipped augv.toml)")
    p.add_argument("--time-limit-s", type=float, default=None, metavar="S",
                   help="every world's simulated time limit (default: each scenario's)")
    p.add_argument("--run-timeout-s", type=float, default=None, metavar="S",
                   help="the wall-clock cap of one run (default: 120 s + the simulated limit)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the core count)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on this Dask scheduler's cluster instead of a local one")
    p.add_argument("--resume", action="store_true",
                   help="go on in DIR: rows already done (without an error) are not run again")
    p.add_argument("--force", action="store_true",
                   help="start afresh in a DIR that holds an earlier campaign's files")
    p.add_argument("--no-record", action="store_true",
                   help="keep no run directory for failed runs")
    p.add_argument("--rerun", metavar="ROW", help="the same as: rerun DIR ROW (with --out DIR)")
    p.set_defaults(func=run)


def _defaults() -> dict[str, Any]:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return vars(parser.parse_args(["campaign"]))


def _no_run_options(args: argparse.Namespace, action: str) -> None:
    defaults = _defaults()
    for name in RUN_OPTIONS:
        if getattr(args, name) != defaults[name]:
            raise InputError(f"--{name.replace('_', '-')}: not an option of 'augv campaign "
                             f"{action}'")


def _campaign_dir(text: str) -> Path:
    p = Path(text)
    if not (p / "runs.parquet").is_file():
        raise InputError(f"{text}: not a campaign folder (no runs.parquet in it)")
    return p


def run(args: argparse.Namespace) -> int:
    items = list(args.items)
    if args.rerun is not None:
        if items or args.out is None:
            raise InputError("--rerun ROW: give the campaign as --out DIR and no scenarios")
        items = ["rerun", args.out, args.rerun]
        args.out = None
    if items and items[0] in ACTIONS:
        _no_run_options(args, items[0])
        if args.out is not None:
            raise InputError(f"--out: not an option of 'augv campaign {items[0]}'")
        want = 2 if items[0] == "report" else 3
        if len(items) != want:
            usage = "report DIR" if items[0] == "report" else "rerun DIR ROW"
            raise InputError(f"{items[0]}: usage is 'augv campaign {usage}'")
        folder = _campaign_dir(items[1])
        if items[0] == "report":
            from augv.app.campaign.report import write_report

            print(f"augv campaign: wrote {write_report(folder, items[1])}")
            return 0
        return _rerun(folder, items[2])
    return _run_campaign(args, items)


def _check(args: argparse.Namespace) -> None:
    if args.out is None:
        raise InputError("--out DIR is required: the campaign's folder")
    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}: allowed is an integer >= 1")
    if args.seed is not None and not 0 <= args.seed < 2**32:
        raise InputError(f"--seed {args.seed}: allowed is an integer from 0 to 2**32-1")
    if args.count < 1:
        raise InputError(f"--count {args.count}: allowed is an integer >= 1")
    if not 0 <= args.gen_seed < 2**32:
        raise InputError(f"--gen-seed {args.gen_seed}: allowed is an integer from 0 to 2**32-1")
    if args.time_limit_s is not None and not 1.0 <= args.time_limit_s <= 36_000.0:
        raise InputError(f"--time-limit-s {args.time_limit_s}: allowed is a number of seconds "
                         "from 1 to 36000")
    if args.run_timeout_s is not None and not 0.0 < args.run_timeout_s <= 86_400.0:
        raise InputError(f"--run-timeout-s {args.run_timeout_s}: allowed is a number of seconds "
                         "> 0 and <= 86400")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: allowed is an integer >= 1")
    if args.scheduler is not None:
        if not SCHEDULER.match(args.scheduler):
            raise InputError(f"--scheduler {args.scheduler}: allowed is an address "
                             "tcp://HOST:PORT (or tls://HOST:PORT)")
        if args.workers is not None:
            raise InputError("--workers: the cluster at --scheduler has its own workers")
    if args.resume and args.force:
        raise InputError("--resume, --force: give one of them")
    if args.config is not None:
        from augv.app.config import load_config

        load_config(args.config)  # a bad file is named now, not in every worker


def _earlier(args: argparse.Namespace) -> dict[str, Any] | None:
    """Refuse an --out that cannot serve (before anything is made); the earlier campaign's
    record when resuming in it."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {args.out}: is a file; allowed is a folder")
    if not (out.is_dir() and any(out.iterdir())):
        return None
    if args.resume:
        try:
            return json.loads((out / CAMPAIGN_FILE).read_text())  # type: ignore[no-any-return]
        except (OSError, ValueError):
            raise InputError(f"--resume: {out} holds no campaign ({CAMPAIGN_FILE})") from None
    if not args.force:
        raise InputError(f"--out {args.out}: is not empty: give --resume to go on with the "
                         "campaign in it or --force to start afresh")
    return None


def _make_out(args: argparse.Namespace) -> Path:
    """The campaign's folder, made; with --force the earlier campaign's files cleared."""
    out = Path(args.out)
    if args.force and out.is_dir():
        for name in OWN_FILES:
            (out / name).unlink(missing_ok=True)
        for name in OWN_FOLDERS:
            shutil.rmtree(out / name, ignore_errors=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {args.out}: cannot be made: {exc.strerror}") from None
    return out


REQUEST_KEYS = ("items", "family", "count", "gen_seed", "seeds", "seed", "config",
                "time_limit_s", "run_timeout_s")


def _request(args: argparse.Namespace, items: list[str]) -> dict[str, Any]:
    req = {k: getattr(args, k) for k in REQUEST_KEYS if k != "items"}
    req["items"] = [str(Path(i).resolve()) if Path(i).exists() else i for i in items]
    if req["config"] is not None:
        req["config"] = str(Path(req["config"]).resolve())
    return req


def _resume_request(req: dict[str, Any], earlier: dict[str, Any], given: bool) -> dict[str, Any]:
    """On --resume the earlier campaign's request, where this one gives nothing else."""
    old = earlier.get("request", {})
    if not given:
        req = {**req, **{k: old.get(k) for k in ("items", "family", "count", "gen_seed",
                                                   "seeds", "seed")}}
    for key in ("config", "time_limit_s"):
        if old.get(key) != req[key] and req[key] is not None:
            raise InputError(f"--resume: the campaign was run with --{key.replace('_', '-')} "
                             f"{old.get(key)}; give the same, or leave it out")
        req[key] = old.get(key)
    return req


def _run_campaign(args: argparse.Namespace, items: list[str]) -> int:
    if not items and not args.family and not args.resume:
        raise InputError("give scenario files, folders of them, shipped scenario names or "
                         "--family NAME (and --out DIR)")
    _check(args)
    from augv.app.campaign import plan

    plan.check_families(args.family)
    earlier = _earlier(args)
    req = _request(args, items)
    if earlier is not None:
        req = _resume_request(req, earlier, bool(items or args.family))
    elif args.resume and not (items or args.family):
        raise InputError(f"--resume: {args.out} holds no campaign to go on with")
    from augv.app.campaign.worlds import describe

    # every file given is read and checked before anything is made
    worlds = {str(w.path): w for w in map(describe, plan.scenario_files(req["items"]))}
    out = _make_out(args)
    if req["family"]:
        generated = plan.generated_files(req["family"], req["count"], req["gen_seed"],
                                         out / plan.WORLDS_FOLDER)
        worlds.update({str(w.path): w for w in map(describe, generated)})
    if not worlds:
        raise InputError("no scenarios to run")
    tasks = plan.tasks(list(worlds.values()), req["seeds"], req["seed"], req["config"],
                       req["time_limit_s"], req["run_timeout_s"])
    (out / CAMPAIGN_FILE).write_text(json.dumps({"request": req, "runs": len(tasks)}, indent=2)
                                     + "\n")
    return _drive(args, out, tasks, worlds)


def _drive(args: argparse.Namespace, out: Path, tasks: list[Any], worlds: dict[str, Any]) -> int:
    from augv.app.campaign.display import Display, summary_line
    from augv.app.campaign.driver import Campaign
    from augv.app.campaign.report import write_report

    workers = args.workers or os.cpu_count() or 1
    where = args.scheduler or _count(workers, "local worker")
    campaign = Campaign(out=out, tasks=tasks, worlds=worlds, workers=workers,
                        scheduler=args.scheduler, record_failed=not args.no_record)
    todo = campaign.to_do()
    print(f"augv campaign: {_count(len(tasks), 'run')} of {_count(len(worlds), 'world')}, "
          f"{_count(len(todo), 'run')} to do, on {where} into {out}", file=sys.stderr,
          flush=True)
    display = Display("augv campaign", len(tasks))
    progress = None

    def request_stop(signum: int, _frame: object) -> None:
        # the loop stops at its next turn; a second signal of the kind ends at once
        campaign.stop_requested = campaign.stop_requested or signal.Signals(signum).name
        signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT
                      else signal.SIG_DFL)

    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        progress = campaign.run_all(display, todo)
    except KeyboardInterrupt:  # the loop's stop, or a second Ctrl-C wherever it came
        campaign.stop_requested = campaign.stop_requested or "SIGINT"
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        display.close(progress)
    if campaign.stop_requested:  # also when the signal came as the last run ended
        print(f"augv campaign: interrupted: {len(campaign.rows)} rows in {campaign.runs_file}; "
              "--resume goes on", file=sys.stderr, flush=True)
        return 143 if campaign.stop_requested == "SIGTERM" else 130
    for note in campaign.notes:
        print(f"augv campaign: note: {note}", file=sys.stderr)
    report = write_report(out)
    print(f"augv campaign: {summary_line(progress)}; wrote {campaign.runs_file}, {report}")
    bad = progress.failed + progress.errors
    return 1 if bad else 0


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _rerun(folder: Path, which: str) -> int:
    from augv.app.campaign.rerun import rerun

    return rerun(folder, which)
