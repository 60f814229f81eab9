"""A campaign's run: its tasks on a Dask cluster, a row for each, kept in ``runs.parquet``.

Tasks are submitted a few at a time (as many as the cluster has worker threads) and taken as
they complete (``distributed.as_completed``), so a campaign of any size holds little
in the scheduler and a finished row is never waiting behind a slow one. Every task ends as a
row: a run that failed in the worker carries its error; a task whose worker died under it
(``KilledWorker``) or that the cluster lost carries that. A run judged a failure
(:func:`augv.app.campaign.rows.verdict`) is run once more with the recorder on, and its run
directory (``runs/<run>/``: ``summary.json``, ``run.mcap``, the pictures) is written here; the
two summaries must agree (the runs are deterministic in scenario, seed and configuration), and
a disagreement is reported as non-determinism in the row.

Ctrl-C cancels what is in flight, writes the rows so far and closes the client and the cluster
(:func:`augv.app.campaign.cluster.connect`): nothing keeps running. The command's signal handler
only sets :attr:`Campaign.stop_requested`; the loop looks at it every turn and stops there. A
``KeyboardInterrupt`` raised wherever the main thread happens to be can be lost: in a
``__del__`` (a released Dask future's) Python prints it as ignored and goes on, and on a loaded
machine a campaign so interrupted ran to its end.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from augv.app.campaign import cluster, runner
from augv.app.campaign.plan import Task
from augv.app.campaign.rows import differences, flatten, verdict
from augv.app.campaign.store import RUNS_FILE, read_rows, write_rows
from augv.app.campaign.worlds import World
from augv.core.errors import AugvError

RUNS_FOLDER = "runs"
FLUSH_ROWS = 16
FLUSH_S = 10.0
POLL_S = 0.02  # a worker's idle time between its task's end and the next one's arrival
LIMIT_EVERY_S = 5.0


@dataclass
class Progress:
    """What the campaign has done so far, for the progress display."""

    total: int
    done: int = 0
    failed: int = 0  # judged a failure
    errors: int = 0  # no result: the run's error, a dead worker
    started_s: float = field(default_factory=time.monotonic)
    resumed: int = 0  # rows already done when the campaign started

    def runs_per_minute(self) -> float:
        elapsed = time.monotonic() - self.started_s
        return 60.0 * (self.done - self.resumed) / elapsed if elapsed > 0 else 0.0


Display = Callable[[Progress], None]


def _sha256(path: str | None) -> str | None:
    if path is None:
        return None
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def make_row(task: Task, world: World, result: Mapping[str, object]) -> dict[str, object]:
    """The row of ``task``: what ran, where, with what outcome; every summary key a column."""
    summary = result.get("summary")
    row: dict[str, object] = {
        "row": task.row, "run": task.run, **world.columns(), "seed": task.seed,
        "config_path": task.config_path, "config_sha256": _sha256(task.config_path),
        "time_limit_s": result.get("time_limit_s", task.time_limit_s or world.time_limit_s),
        "run_timeout_s": task.timeout_s, "lateral_margin_m": result.get("lateral_margin_m"),
        "augv_version": result.get("augv_version"), "git_commit": result.get("git_commit"),
        "worker": result.get("worker"), "wall_s": result.get("wall_s"),
        "cpu_s": result.get("cpu_s"),
        "error": result.get("error"),
    }
    if isinstance(summary, Mapping):
        for key, value in flatten(summary).items():
            row.setdefault(key, value)  # the campaign's own columns win (the JSON keeps all)
        row["summary_json"] = json.dumps(summary, sort_keys=True)
    row["verdict"], row["verdict_reason"] = verdict(row)
    return row


def failed_result(exc: BaseException) -> dict[str, object]:
    """The result of a task the cluster could not bring back."""
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        return {"error": f"worker died running it (KilledWorker): {exc}"}
    return {"error": f"{type(exc).__name__}: {exc}"}


def write_run_dir(out: Path, row: dict[str, object], got: Mapping[str, Any]) -> None:
    """Write a recorded rerun's files into ``runs/<run>/`` and compare it with the row."""
    folder = out / RUNS_FOLDER / str(row["run"])
    if got.get("error"):
        row["run_dir_error"] = got["error"]
        return
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in got["files"].items():
        (folder / name).write_bytes(data)
    row["run_dir"] = f"{RUNS_FOLDER}/{row['run']}"
    if got.get("note"):
        row["run_dir_note"] = got["note"]
    diffs = differences(json.loads(str(row["summary_json"])), got["summary"])
    row["rerun_matches"] = not diffs
    row["rerun_differences"] = "; ".join(diffs) if diffs else None


@dataclass
class Campaign:
    """The tasks of one campaign folder and where they run."""

    out: Path
    tasks: Sequence[Task]
    worlds: Mapping[str, World]  # by the scenario file's path
    workers: int = 2
    scheduler: str | None = None
    record_failed: bool = True
    run: runner.RunFn = runner.summary_of  # what a worker runs (tests put faults in here)
    submit_until: float | None = None  # time.monotonic() after which nothing new is sent
    rows: dict[int, dict[str, object]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    stop_requested: str | None = None  # the signal's name, set by the command's handler
    _in_flight: dict[Any, tuple[str, Task]] = field(default_factory=dict, init=False)

    @property
    def runs_file(self) -> Path:
        return self.out / RUNS_FILE

    def done_rows(self) -> dict[tuple[str, int], dict[str, object]]:
        """Rows of an earlier run of this folder without an error, by (scenario file, seed)."""
        if not self.runs_file.exists():
            return {}
        return {(str(r["scenario_path"]), int(r["seed"])): r  # type: ignore[call-overload]
                for r in read_rows(self.runs_file) if not r.get("error")}

    def save(self) -> None:
        write_rows(self.runs_file, [self.rows[k] for k in sorted(self.rows)])

    def to_do(self) -> list[Task]:
        """The tasks not done yet; the rows of those done (of the same scenario file, by its
        hash) are taken into :attr:`rows`."""
        done = self.done_rows()
        todo = []
        for task in self.tasks:
            old = done.get(task.key)
            world = self.worlds[task.scenario_path]
            if old is not None and old.get("scenario_sha256") == world.sha256:
                self.rows[task.row] = {**old, "row": task.row, "run": task.run}
            else:
                todo.append(task)
        return todo

    def run_all(self, display: Display, todo: list[Task] | None = None) -> Progress:
        """Run every task not already done (``todo``, default :meth:`to_do`); the rows are in
        ``runs.parquet`` after."""
        if todo is None:
            todo = self.to_do()
        progress = Progress(total=len(self.tasks), done=len(self.rows), resumed=len(self.rows))
        for r in self.rows.values():
            progress.failed += r.get("verdict") == "fail"
        if not todo:
            self.save()
            return progress
        with cluster.connect(self.workers, self.scheduler) as client:
            return self.run_on(client, display, todo, progress)

    def run_on(self, client: Any, display: Display, todo: list[Task],
               progress: Progress | None = None) -> Progress:
        """Run ``todo`` on the cluster of ``client``."""
        if progress is None:
            progress = Progress(total=len(todo))
        paths = sorted({t.scenario_path for t in todo} | {t.config_path for t in todo
                                                          if t.config_path})
        self.notes += cluster.preflight(client, paths, runner.project_version())
        try:
            self._loop(client, todo, progress, display)
        except BaseException:
            with contextlib.suppress(Exception):
                client.cancel(list(self._in_flight), force=True)
            raise
        finally:
            self.save()
        return progress

    def _loop(self, client: Any, todo: list[Task], progress: Progress, display: Display) -> None:
        from distributed import as_completed

        # one task a worker thread: a task waiting on a worker would share that worker's fate
        # if the task it waits behind ends the worker (a second death gives it up too)
        limit = max(1, sum(client.nthreads().values()))
        limit_at = time.monotonic()
        queue = list(reversed(todo))
        completed = as_completed()
        saved_at, unsaved = time.monotonic(), 0
        tag = uuid.uuid4().hex[:8]

        def submit(kind: str, task: Task) -> None:
            fn, args = (runner.execute, (task, self.run)) if kind == "run" else \
                (runner.record, (task,))
            fut = client.submit(fn, *args, key=f"augv-{kind}-{task.row}-{tag}", pure=False)
            self._in_flight[fut] = (kind, task)
            completed.add(fut)

        def open_() -> bool:
            return self.submit_until is None or time.monotonic() < self.submit_until

        while (queue and open_()) or self._in_flight:
            if self.stop_requested:
                raise KeyboardInterrupt(self.stop_requested)
            if time.monotonic() - limit_at > LIMIT_EVERY_S:  # workers come and go
                limit = max(1, sum(client.nthreads().values()))
                limit_at = time.monotonic()
            while queue and open_() and \
                    sum(k == "run" for k, _ in self._in_flight.values()) < limit:
                submit("run", queue.pop())
            batch = completed.next_batch(block=False) if completed.has_ready() else []
            if not batch:
                display(progress)
                time.sleep(POLL_S)
                continue
            for fut in batch:
                kind, task = self._in_flight.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:
                    if client.status != "running":
                        raise AugvError(f"lost the cluster: {exc}") from None
                    result = failed_result(exc)
                if kind == "record":
                    write_run_dir(self.out, self.rows[task.row], result)
                    unsaved += 1
                    continue
                row = make_row(task, self.worlds[task.scenario_path], result)
                self.rows[task.row] = row
                progress.done += 1
                unsaved += 1
                if row["verdict"] == "fail":
                    progress.failed += 1
                    if self.record_failed:
                        submit("record", task)
                elif row["verdict"] == "error":
                    progress.errors += 1
            if unsaved >= FLUSH_ROWS or (unsaved and time.monotonic() - saved_at > FLUSH_S):
                self.save()
                saved_at, unsaved = time.monotonic(), 0
            display(progress)
