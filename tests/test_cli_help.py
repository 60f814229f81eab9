"""The command line's help: every command in the lazy table as its module registers it, help
texts free of reST markup, and ``augv --help`` importing none of the heavy modules (the cause
of a 3 s help; the time itself is measured, not asserted)."""

from __future__ import annotations

import argparse
import pkgutil
import re
import subprocess
import sys

import pytest

from augv.app import cli, commands

MARKUP = re.compile(r"``|:(mod|func|class|meth|attr|data|obj|exc):`")


def _choices(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return {c.dest: c.help for c in action._choices_actions}


def test_the_table_is_what_the_modules_register() -> None:
    modules = {m.name for m in pkgutil.iter_modules(commands.__path__)}
    assert modules == {module for module, _ in commands.COMMANDS.values()}
    whole = cli.build_parser()
    assert _helps(whole) == {name: text for name, (_, text) in commands.COMMANDS.items()}


def test_only_the_named_command_is_built() -> None:
    parser = cli.build_parser(only="check-config")
    choices = _choices(parser)
    assert set(choices) == set(commands.COMMANDS)
    args = parser.parse_args(["check-config"])
    assert callable(args.func)
    stub = parser.parse_args(["render"])  # a stub: its name, no handler
    assert not hasattr(stub, "func")


@pytest.mark.parametrize("name", sorted(commands.COMMANDS))
def test_help_text_has_no_markup(name: str) -> None:
    parser = cli.build_parser(only=name)
    text = parser.format_help() + _choices(parser)[name].format_help()
    assert not MARKUP.search(text), MARKUP.search(text)


def test_plain_turns_rest_into_terminal_text() -> None:
    assert commands.plain("run ``augv sim``: :class:`~augv.core.errors.AugvError`, "
                          ":mod:`augv.core`::\n") == "run augv sim: AugvError, augv.core:\n"


def test_top_level_help_imports_no_command() -> None:
    code = ("import sys\nfrom augv.app import cli\n"
            "try:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('numpy', 'numba', 'structlog', 'augv.app.commands.run') "
            "if m in sys.modules]\nprint('HEAVY', heavy, file=sys.stderr)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert "COMMAND" in proc.stdout
    assert "HEAVY []" in proc.stderr, proc.stderr
