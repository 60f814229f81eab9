"""TOML text of a generated world: deterministic and readable (``tomli_w`` puts every array
element on a line of its own, which makes a polygon forty lines long).

Tables in insertion order: the top level's values, then each table (``[name]``), array of
tables (``[[name]]``) and nested table (``[a.b]``). Arrays are written inline, wrapped at
:data:`WIDTH` columns. Floats as Python's shortest repr (the very float reads back), strings as
JSON strings (whose escapes are TOML's). :func:`dumps` reads its own text back and refuses
anything that does not come back equal.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping, Sequence

WIDTH = 100


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{v!r}: a generated world holds finite numbers only")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, Sequence):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"{type(v).__name__} {v!r} is not written to a world file")


def _assign(key: str, v: object) -> str:
    line = f"{_key(key)} = {_value(v)}"
    if len(line) <= WIDTH or not isinstance(v, Sequence) or isinstance(v, str):
        return line + "\n"
    out = f"{_key(key)} = [\n"
    row = "  "
    for x in v:
        item = _value(x) + ","
        if len(row) + len(item) + 1 > WIDTH and row.strip():
            out += row.rstrip() + "\n"
            row = "  "
        row += item + " "
    return out + row.rstrip() + "\n]\n"


def _key(k: str) -> str:
    if k and all(c.isalnum() or c in "_-" for c in k) and k.isascii():
        return k
    return json.dumps(k)


def _is_table_array(v: object) -> bool:
    return (isinstance(v, Sequence) and not isinstance(v, str) and len(v) > 0
            and all(isinstance(x, Mapping) for x in v))


def _table(name: str, table: Mapping[str, object], header: str) -> str:
    plain = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)
             and not _is_table_array(v)]
    out = header if (plain or not name) else ""
    out += "".join(_assign(k, v) for k, v in plain)
    for k, v in table.items():
        sub = f"{name}.{_key(k)}" if name else _key(k)
        if isinstance(v, Mapping):
            out += ("\n" if out else "") + _table(sub, v, f"[{sub}]\n")
        elif _is_table_array(v):
            for item in v:  # type: ignore[union-attr]
                out += ("\n" if out else "") + _table(sub, item, f"[[{sub}]]\n")
    return out


def dumps(table: Mapping[str, object]) -> str:
    """The TOML text of ``table`` (nested mappings, arrays of numbers, strings, arrays of
    tables); it reads back equal, tuples as lists."""
    text = _table("", table, "")
    if tomllib.loads(text) != _plain(table):
        raise ValueError("the world's TOML text does not read back as written")
    return text


def _plain(v: object) -> object:
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, Sequence) and not isinstance(v, str):
        return [_plain(x) for x in v]
    return v
