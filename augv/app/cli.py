"""The ``augv`` entry point: one program, many subcommands.

Subcommands live in :mod:`augv.app.commands`, one module each, every module exposing
``register(subparsers)``; new commands need no edit here. A subcommand's handler returns the exit
status. An :class:`~augv.core.errors.AugvError` becomes its message on stderr and its exit code,
with no traceback: 2 for bad input (as argparse's usage errors), 1 for a failure of the
environment. Every error is one line, ``augv COMMAND: error: ...``.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from augv import __version__
from augv.app import commands
from augv.core.errors import AugvError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="augv", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"augv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    return parser  # pragma: no cover - build_parser always adds the subcommands


def main(argv: Sequence[str] | None = None) -> int:
    from augv.app import log
    log.configure()
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # said by the subcommand's parser, so the message names the command and its usage
        _subparser(parser, args.command).error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(args.func(args) or 0)
    except AugvError as exc:
        # under systemd the journal files it as an error (the line's <3>), not as plain output
        print(f"{log.priority_prefix(sys.stderr, 'error')}augv {args.command}: error: {exc}",
              file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
