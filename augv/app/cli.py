"""The ``augv`` entry point: one program, many subcommands.

Subcommands live in :mod:`augv.app.commands`, one module each, every module exposing
``register(subparsers)`` and named in ``COMMANDS`` there, so that only the module of the command
that runs is imported. A subcommand's handler returns the exit
status. An :class:`~augv.core.errors.AugvError` becomes its message on stderr and its exit code,
with no traceback: 2 for bad input (as argparse's usage errors), 1 for a failure of the
environment. Every error is one line, ``augv COMMAND: error: ...``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from augv import __version__
from augv.app import commands
from augv.core.errors import AugvError


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line: the first argument that is not an option
    (the top-level parser has only flags, none taking a value)."""
    for arg in argv:
        if not arg.startswith("-"):
            return arg
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line. Every command's module registers its parser, unless ``only``
    names one: then that command's parser is the real one and the others are their names and
    one-line helps, enough for ``augv --help`` and for argparse to name the choices."""
    parser = argparse.ArgumentParser(prog="augv",
                                     description=commands.plain(__doc__.splitlines()[0]))
    parser.add_argument("--version", action="version", version=f"augv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in sorted(commands.COMMANDS.items()):
        if only is None or name == only:
            module = importlib.import_module(f"{commands.__name__}.{module_name}")
            module.register(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    return parser  # pragma: no cover - build_parser always adds the subcommands


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    named = _command_of(argv)
    # only the command that runs is imported: augv --help needs none of them
    parser = build_parser(only=named if named in commands.COMMANDS else "")
    args, extra = parser.parse_known_args(argv)
    from augv.app import log
    log.configure()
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
