"""A campaign's row: one run, every key of its summary a column, with what ran and where.

The summary (:func:`augv.world.runlog.summarise`) is taken as it comes, so keys added to it
reach the table without an edit here: a scalar is a column under its own name, a table is
flattened (``frame_ms`` → ``frame_ms_median``, ``stops`` → ``stops_NO_PATH``), a list is kept
as its JSON text; the whole summary is also kept as JSON (``summary_json``), from which a rerun
is compared.

The judgement of a row (:func:`verdict`) reads the summary's keys where they exist: ``ended``
(``arrived``, ``time_limit``, ``collision``, ``stuck``), else ``arrived``; ``collisions``;
``final_stop_reason``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

# summary keys that measure the machine (wall time), not the run: left out when a rerun is
# compared with its row
WALL_CLOCK_KEYS = frozenset({"frame_ms"})

EXPECTS = ("arrive", "stop")


def flatten(summary: Mapping[str, object], prefix: str = "") -> dict[str, object]:
    """Scalars as they are, tables flattened with ``_``, lists as JSON text."""
    out: dict[str, object] = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}_"))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(value)
        elif isinstance(value, float) and not math.isfinite(value):
            out[name] = None  # Parquet holds NaN, but a reader's statistics should not see it
        else:
            out[name] = value
    return out


def deterministic(summary: Mapping[str, object]) -> dict[str, object]:
    """The summary without the keys that measure wall time."""
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_KEYS}


def differences(a: Mapping[str, object], b: Mapping[str, object]) -> list[str]:
    """The deterministic keys whose values differ between two summaries, each as
    ``key: a -> b``."""
    da, db = deterministic(a), deterministic(b)
    out = []
    for key in sorted(set(da) | set(db)):
        if da.get(key) != db.get(key):
            out.append(f"{key}: {da.get(key)!r} -> {db.get(key)!r}")
    return out


def _num(row: Mapping[str, object], key: str) -> float:
    value = row.get(key)
    return float(value) if isinstance(value, int | float) else 0.0


def contact(row: Mapping[str, object]) -> bool:
    """Did the footprint meet an obstacle or a too-wide trench?"""
    return _num(row, "collisions") > 0 or row.get("ended") == "collision"


def arrived(row: Mapping[str, object]) -> bool:
    ended = row.get("ended")
    if isinstance(ended, str) and ended:
        return ended == "arrived"
    return bool(row.get("arrived"))


def clean_stop(row: Mapping[str, object]) -> bool:
    """Standing on a STOP at the end, short of the route's end, having met nothing."""
    if contact(row) or arrived(row):
        return False
    if row.get("ended") == "stuck":
        return True
    final = row.get("final_stop_reason")
    return isinstance(final, str) and final not in ("", "NONE")


def verdict(row: Mapping[str, object]) -> tuple[str, str]:
    """``("pass" | "fail" | "error", why)`` for a row against its world's ``expect``."""
    if row.get("error"):
        return "error", str(row["error"]).splitlines()[0]
    if contact(row):
        return "fail", f"contact ({int(_num(row, 'collisions'))} collisions)"
    expect = row.get("expect")
    ended = row.get("ended") or ("arrived" if row.get("arrived") else "?")
    if expect == "arrive" and not arrived(row):
        return "fail", (f"did not arrive: ended {ended}, final stop "
                        f"{row.get('final_stop_reason')}")
    if expect == "stop" and not clean_stop(row):
        return "fail", f"no clean stop: ended {ended}, final stop {row.get('final_stop_reason')}"
    return "pass", ""
