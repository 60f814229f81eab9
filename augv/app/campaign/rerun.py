"""``augv campaign rerun DIR ROW``: one row of a campaign run again, in this process.

The task is rebuilt from the row alone (the scenario file, the seed, the configuration file, the
simulated time limit), run with the recorder into ``DIR/runs/<run>/`` and its summary compared
with the row's, key by key, leaving out what measures wall time (``frame_ms``). A scenario or
configuration file that has changed since the campaign is said first: the rerun is then of
something else.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from augv.app.campaign import runner
from augv.app.campaign.driver import RUNS_FOLDER, write_run_dir
from augv.app.campaign.plan import Task
from augv.app.campaign.store import RUNS_FILE, read_rows
from augv.core.errors import InputError

Row = Mapping[str, object]


def find_row(rows: Sequence[Row], which: str) -> Row:
    """The row numbered ``which``, or the one whose run is named ``which``."""
    for r in rows:
        if str(r.get("row")) == which or r.get("run") == which:
            return r
    numbers = sorted(int(r["row"]) for r in rows if isinstance(r.get("row"), int))  # type: ignore[call-overload]
    span = f"{numbers[0]}..{numbers[-1]}" if numbers else "none"
    raise InputError(f"ROW {which}: no such row: allowed is a row number ({span}) or a run's "
                     "name (the 'run' column)")


def task_of(row: Row) -> Task:
    config = row.get("config_path")
    limit = row.get("time_limit_s")
    return Task(row=int(row["row"]), run=str(row["run"]),  # type: ignore[call-overload]
                scenario_path=str(row["scenario_path"]), seed=int(row["seed"]),  # type: ignore[call-overload]
                config_path=str(config) if config else None,
                time_limit_s=float(limit) if isinstance(limit, int | float) else None,
                timeout_s=float("inf"))


def _changed(path: object, sha: object) -> bool:
    if not path or not sha:
        return False
    try:
        return hashlib.sha256(Path(str(path)).read_bytes()).hexdigest() != sha
    except OSError:
        return True


def rerun(folder: Path, which: str) -> int:
    """Run the row again; 0 when its summary is the row's, 1 otherwise."""
    row = dict(find_row(read_rows(folder / RUNS_FILE), which))
    for what, path, sha in (("scenario", row.get("scenario_path"), row.get("scenario_sha256")),
                            ("configuration", row.get("config_path"),
                             row.get("config_sha256"))):
        if _changed(path, sha):
            print(f"augv campaign: note: the {what} file {path} has changed since the campaign",
                  file=sys.stderr)
    task = task_of(row)
    print(f"augv campaign: rerunning row {task.row} ({task.run}): {task.scenario_path} seed "
          f"{task.seed}", file=sys.stderr, flush=True)
    got = runner.record(task)
    if got.get("error"):
        print(f"augv campaign: row {task.row}: the rerun failed: {got['error']}")
        return 1
    if not row.get("summary_json"):
        write_run_dir(folder, {**row, "summary_json": json.dumps(got["summary"])}, got)
        print(f"augv campaign: row {task.row} had no result ({row.get('error')}); the rerun "
              f"gives one: {folder / RUNS_FOLDER / task.run}")
        return 1
    write_run_dir(folder, row, got)
    where = folder / RUNS_FOLDER / task.run
    if row["rerun_matches"]:
        print(f"augv campaign: row {task.row} reproduced: the same summary; run directory "
              f"{where}")
        return 0
    print(f"augv campaign: row {task.row} NOT reproduced: {row['rerun_differences']}; run "
          f"directory {where}")
    return 1
