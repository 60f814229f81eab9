"""A campaign's rows in Parquet: ``DIR/runs.parquet``, one row a run.

The file is rewritten whole, to a temporary name and then renamed over the old one, every few
rows and at the end (and on Ctrl-C): at any moment the file on disk is a complete, valid
Parquet file with the rows finished by its last write. Rows differ in their keys (a world
family's ``gen_*`` parameters, the stop reasons a run met, summary keys added later): the
table's columns are their union, a row without a key has null there. A column whose values do
not share one Parquet type (a number in one row, text in another) is kept as JSON text.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from augv.app.files import os_error
from augv.core.errors import InputError

RUNS_FILE = "runs.parquet"


def _column(values: list[object]) -> object:
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array([None if v is None else json.dumps(v) for v in values], type=pa.string())


def table(rows: Iterable[Mapping[str, object]]) -> object:
    """A pyarrow Table of ``rows``, the union of their keys in order of first appearance."""
    import pyarrow as pa

    rows = list(rows)
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r))
    return pa.table({n: _column([r.get(n) for r in rows]) for n in names})


def write_rows(path: Path, rows: Iterable[Mapping[str, object]]) -> None:
    """Write ``rows`` to ``path`` atomically (a temporary file in the folder, then renamed)."""
    import pyarrow.parquet as pq

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(table(rows), tmp)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise os_error(exc, path, "--out", "written") from None


def read_rows(path: Path) -> list[dict[str, object]]:
    """Every row of a campaign's Parquet file, as dicts (nulls as None)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        raise InputError(f"{path}: no such file: a campaign folder holds {RUNS_FILE}")
    try:
        return pq.read_table(path).to_pylist()  # type: ignore[no-any-return]
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{path}: cannot be read as Parquet: {exc}") from None
