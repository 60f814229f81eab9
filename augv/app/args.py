"""Command-line options checked by the same rules as the configuration file.

An option that sets a configuration value (``sim-vcu --port``, ``plan --diagonal``) or a value
of a command's own (``replay-serial --rate``) is declared from a field of a frozen dataclass whose
metadata carries its constraints (:func:`augv.core.config.spec`). Its argparse ``type=`` is
built from that field and converts with the configuration loader itself, so::

    augv sim-vcu --port 70000
    augv sim-vcu: error: argument --port: 70000 is invalid: allowed is an integer from 1 to 65535

says what a file with ``port = 70000`` makes ``augv check-config`` say, and argparse exits with
status 2, as for any other usage error. NaN and infinities are refused wherever a number is
expected, as in the file.

>>> import argparse
>>> from augv.core.config import PlannerConfig
>>> p = argparse.ArgumentParser()
>>> _ = add_field_option(p, "--diagonal", PlannerConfig, "diagonal")
>>> p.parse_args(["--diagonal", "1"]).diagonal
'1'
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

# The loader's own conversion and wording: one validation for the file and the command line.
from augv.core.config import _convert, _describe
from augv.core.errors import ConfigError

_MARKER = " is invalid: "


def _field(cls: type, name: str) -> tuple[Any, Mapping[str, Any]]:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if name not in fields:  # pragma: no cover - a programming error in a command
        raise TypeError(f"{cls.__name__} has no field {name!r}")
    return typing.get_type_hints(cls)[name], fields[name].metadata


def _scalar(typ: Any) -> Any:
    """``int | None`` -> ``int``: the command line never spells None, it omits the option."""
    if typing.get_origin(typ) in (types.UnionType, typing.Union):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return typ


def _literal(text: str, typ: Any) -> object:
    """The text as the TOML value it stands for; text that is no such value stays a string, for
    the loader to refuse in its own words ("allowed is an integer ...")."""
    try:
        if typ is int:
            return int(text, 0) if text.lower().startswith(("0x", "0o", "0b")) else int(text)
        if typ is float:
            return float(text)  # "nan" and "inf" parse, and are refused as in the file
    except ValueError:
        return text
    if typ is bool:
        return {"true": True, "false": False}.get(text.lower(), text)
    return text


def field_type(cls: type, name: str) -> Callable[[str], Any]:
    """An argparse ``type=`` for the dataclass field ``cls.name``: the value converted and checked
    by the configuration loader, or :class:`argparse.ArgumentTypeError` with its reason."""
    typ, meta = _field(cls, name)
    scalar = _scalar(typ)

    def convert(text: str) -> Any:
        try:
            return _convert("", name, _literal(text, scalar), typ, meta)
        except ConfigError as exc:
            reason = str(exc).partition(_MARKER)[2] or str(exc)
            raise argparse.ArgumentTypeError(f"{text}{_MARKER}{reason}") from None

    convert.__name__ = f"{cls.__name__}.{name}"  # argparse names the type in some messages
    return convert


def allowed(cls: type, name: str) -> str:
    """What the field allows, in the loader's words: "a number from 0.0 to 1000.0"."""
    typ, meta = _field(cls, name)
    scalar = _scalar(typ)
    kind = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
    return _describe(meta, kind.get(scalar, "a value"))


def add_field_option(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    flag: str,
    cls: type,
    name: str,
    *,
    help: str | None = None,
    default: object = None,
    metavar: str | None = None,
    dest: str | None = None,
) -> argparse.Action:
    """Add ``flag`` for the field ``cls.name``: its type, a metavar and a help text that ends
    with what is allowed (and the default, when one is given). ``default`` is None unless given,
    so that an option left out leaves the configuration file's value in force."""
    typ, meta = _field(cls, name)
    choices = meta.get("choices")
    text = help if help is not None else str(meta.get("doc") or name)
    text += f" ({allowed(cls, name)}"
    text += f"; default {default})" if default is not None else ")"
    if metavar is None:
        if choices is not None:
            metavar = "{" + ",".join(str(c) for c in choices) + "}"
        else:
            metavar = {int: "N", float: "X", bool: "BOOL"}.get(_scalar(typ), "TEXT")
    return parser.add_argument(
        flag,
        type=field_type(cls, name),
        default=default,
        metavar=metavar,
        help=text.replace("%", "%%"),
        dest=dest or name,
    )
