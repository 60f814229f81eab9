"""``augv bench TARGET [--json] [--quick]``: run the benchmarks of one target."""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
from types import ModuleType

from augv.app import benchmarks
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
    p = sub.add_parser("bench", help="measure speed: medians and ratios against peers in one run")
    p.add_argument("target", help="what to measure (see the list printed for an unknown target)")
    p.add_argument("--json", action="store_true", help="print one JSON object per row")
    p.add_argument("--quick", action="store_true", help="fewer repetitions, for a smoke run")
    p.set_defaults(func=run)


def _format_value(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def run(args: argparse.Namespace) -> int:
    modules = _modules()
    if args.target not in modules:
        raise AugvError(
            f"unknown target {args.target!r}: choose from {', '.join(sorted(modules)) or 'none'}"
        )
    for i, module in enumerate(modules[args.target]):
        rows = module.run(quick=args.quick)
        if args.json:
            for row in rows:
                print(json.dumps(row), flush=True)
            continue
        if i:
            print()
        _print_table(rows)
    return 0


def _print_table(rows: list[dict[str, object]]) -> None:
    """One table per module: its rows share their columns."""
    keys: list[str] = []
    for row in rows:
        keys.extend(k for k in row if k not in keys)
    table = [keys] + [[_format_value(row.get(k, "")) for k in keys] for row in rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(keys))]
    for r in table:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip(), flush=True)
