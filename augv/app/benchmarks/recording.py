"""``augv bench recording``: what ``--record`` (and ``--foxglove``) cost the vehicle process.

The process of ``augv bench run`` (:mod:`augv.app.benchmarks.run`: the unmodified ``augv run``
against every simulated device in a private network namespace, SCHED_FIFO and mlockall where
allowed) is run for a minute without a recorder, with ``--record FILE.mcap``, and with
``--record`` and ``--foxglove`` with a viewer subscribed to every channel that never reads; the
runs are interleaved (none, record, both, none, ...) so that a busy neighbour on the machine
weighs on each alike. Rows: per mode the median over the repetitions of the CPU the process
used (seconds per second: the share of one core), the frame loop's wake lateness and compute
time, overruns, and the recording's size per minute; then the cost of each mode over none, in
percent of one core (the difference of the medians).
"""

from __future__ import annotations

import statistics
from collections.abc import Iterator
from typing import Any

from augv.app.benchmarks import Progress, silent
from augv.app.benchmarks.run import measure

TARGET = "recording"
MODES = ("none", "record", "record+foxglove")


def _timing(r: dict[str, Any], key: str, stat: str) -> float | None:
    frame = r.get("frame") or {}
    t = (frame.get("timings") or {}).get(key) or {}
    v = t.get(stat)
    return float(v) if v is not None else None


def _median(values: list[float | None]) -> float | None:
    got = [v for v in values if v is not None]
    return statistics.median(got) if got else None


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    duration = 10.0 if quick else 60.0
    reps = 1 if quick else 3
    results: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    for k in range(reps):
        for mode in MODES:
            progress(f"augv run {duration:.0f} s, {mode} ({k + 1}/{reps})")
            results[mode].append(measure(duration, mode))
    core: dict[str, float] = {}
    for mode in MODES:
        rs = results[mode]
        share = _median([float(r["cpu_s"]) / duration for r in rs])
        assert share is not None
        core[mode] = share
        row: dict[str, object] = {
            "name": f"augv run, {mode}", "runs": len(rs), "seconds": duration,
            "cpu_share_of_a_core": share,
            "cpu_shares": [round(float(r["cpu_s"]) / duration, 4) for r in rs],
            "lateness_median_ms": _median([_timing(r, "lateness_ms", "median") for r in rs]),
            "lateness_p99_ms": _median([_timing(r, "lateness_ms", "p99") for r in rs]),
            "compute_median_ms": _median([_timing(r, "compute_ms", "median") for r in rs]),
            "overruns": [(r.get("frame") or {}).get("timings", {}).get("overruns") for r in rs],
            "recorder_thread_share": _median([
                r.get("thread_cpu_s", {}).get("augv-recorder", 0.0) / duration for r in rs]),
            "threads": rs[-1].get("thread_cpu_s"),
        }
        if mode != "none":
            per_min = [float(r["file_bytes"]) / float(r["recorded_s"]) * 60.0 / 1e6 for r in rs
                       if r.get("file_bytes") and r.get("recorded_s")]
            row["file_mb_per_min"] = _median(list(per_min))
        yield row
    for mode in MODES[1:]:
        yield {"name": f"cost of {mode} over none", "percent_of_a_core":
               100.0 * (core[mode] - core["none"])}
