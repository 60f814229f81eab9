"""``augv bench TARGET [--json] [--quick]``: run the benchmarks of one target.

Rows go to standard output as each is measured (one JSON object a line with ``--json``, else one
line of ``key=value`` fields); what is being measured goes to standard error before each step,
so a run of half a minute is never silent.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time
from types import ModuleType

from augv.app import benchmarks
from augv.app.commands import plain
from augv.core.errors import AugvError


def _modules() -> dict[str, list[ModuleType]]:
    found: dict[str, list[ModuleType]] = {}
    for info in sorted(pkgutil.iter_modules(benchmarks.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{benchmarks.__name__}.{info.name}")
        target = getattr(module, "TARGET", None)
        if target is not None:
            found.setdefault(target, []).append(module)
    return found


def register(sub: argparse._SubParsersAction) -> None:
    targets = sorted(_modules())
    p = sub.add_parser(
        "bench",
        help="measure speed: medians and ratios against peers in one run",
        description=plain(__doc__).split("\n\n", 1)[1],
    )
    p.add_argument("target", choices=targets, metavar="TARGET",
                   help=f"what to measure: {', '.join(targets)}")
    p.add_argument("--json", action="store_true", help="print one JSON object per row")
    p.add_argument("--quick", action="store_true", help="fewer repetitions, for a smoke run")
    p.set_defaults(func=run)


def _format_value(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    text = str(v)
    return json.dumps(text) if (" " in text or not text) else text


def format_row(row: dict[str, object]) -> str:
    """``name="fast MDT" grid=75x75 median_ms=0.046``: the name first, then the rest in order."""
    keys = ["name", *[k for k in row if k != "name"]] if "name" in row else list(row)
    return " ".join(f"{k}={_format_value(row[k])}" for k in keys)


def run(args: argparse.Namespace) -> int:
    modules = _modules()[args.target]
    t0 = time.monotonic()

    def progress(message: str) -> None:
        print(f"augv bench {args.target} [{time.monotonic() - t0:5.1f} s]: {message}",
              file=sys.stderr, flush=True)

    rows = 0
    for module in modules:
        progress(f"{module.__name__.rsplit('.', 1)[-1]} ...")
        for row in module.run(quick=args.quick, progress=progress):
            print(json.dumps(row) if args.json else format_row(row), flush=True)
            rows += 1
    progress(f"done: {rows} rows")
    if not rows:  # a benchmark that measured nothing has not succeeded
        raise AugvError(f"the {args.target} benchmarks measured nothing")
    return 0
