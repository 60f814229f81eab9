"""One run of a campaign, in whatever process runs it (a Dask worker, or this one for a
rerun): the fast closed loop (:class:`augv.world.fast.FastRun`) on the task's scenario, seed
and configuration, and what came of it as a plain dict.

:func:`execute` never raises for anything the run does: a bad file, a failure in the loop or a
run past its wall-clock cap becomes the result's ``error``. The cap is checked after every
frame (the run ends at the first frame past it); a run stuck inside one frame step is ended by
a watchdog that ends the worker process itself at the task's hard cap (twice the cap and a
minute more), which the scheduler then reports as the worker's death (``KilledWorker``).

:func:`record` runs a task again with the recorder on and gives back the run directory's files
(``summary.json``, ``run.mcap``, the two pictures) as bytes, so that the process that asked for
them writes them where its campaign is, whichever machine the worker is on.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import augv
from augv.app import log as log_setup
from augv.app.campaign.plan import Task
from augv.app.campaign.worlds import load_world
from augv.app.config import AugvConfig
from augv.core.errors import AugvError
from augv.core.frame import FrameRecord
from augv.world.fast import Devices
from augv.world.runlog import FrameEntry, RunLog, summarise
from augv.world.scenario import Scenario

WATCHDOG_EXIT = 70  # the worker's exit status when its watchdog ends it
WARM_TIME_LIMIT_S = 2.0  # the simulated length of a worker's warm-up run
# the warm-up's own watchdog: compiling every kernel on a cold cache took minutes on a loaded
# two-core machine; one that has not ended in half an hour is stuck
WARM_CAP_S = 1800.0
_warmed = False


class RunTimeout(Exception):
    """The run went past its wall-clock cap."""


@functools.cache
def project_version() -> tuple[str, str | None]:
    """``augv.__version__`` and the git commit of the checkout it runs from (``-dirty`` with
    uncommitted changes to tracked files), None outside a checkout."""
    root = Path(augv.__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return augv.__version__, None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return augv.__version__, None
    return augv.__version__, head + ("-dirty" if dirty else "")


def worker_name() -> str:
    """The Dask worker's address, or ``host:pid`` outside a worker."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


@functools.cache
def _quiet() -> None:
    # a campaign's thousands of runs would bury the terminal in the navigation's warnings (a
    # failed world's NO_PATH stops): what a run did is in its row
    log_setup.configure(level=logging.ERROR)


def prepare(task: Task) -> tuple[Scenario, AugvConfig, Devices]:
    """The task's scenario (its time limit overridden if the task says so), configuration
    and devices."""
    from augv.app.sim.setup import configure

    scenario = load_world(Path(task.scenario_path))
    if task.time_limit_s is not None:
        scenario = dataclasses.replace(
            scenario, spec=dataclasses.replace(scenario.spec, time_limit_s=task.time_limit_s))
    cfg, devices = configure(scenario, task.config_path)
    return scenario, cfg, devices


def simulate(task: Task, deadline: float | None = None,
             mcap: Path | None = None) -> tuple[RunLog, Scenario, AugvConfig]:
    """Run the task to its end (or its deadline on ``time.perf_counter``), recording into
    ``mcap`` if given."""
    from augv.world.fast import FastRun

    _quiet()
    scenario, cfg, devices = prepare(task)
    limit = scenario.spec.time_limit_s

    def check(_record: FrameRecord, entry: FrameEntry) -> None:
        if deadline is not None and time.perf_counter() > deadline:
            raise RunTimeout(f"past its wall-clock cap of {task.timeout_s:g} s at simulated "
                             f"t = {entry.t_s:.1f} s of {limit:g} s")

    fr = FastRun(scenario, cfg.nav, devices, task.seed, on_frame=check)
    rec = None
    if mcap is not None:
        from augv.app.sim.setup import recorder_for_run

        rec = recorder_for_run(fr, scenario, cfg, task.seed, mcap)
        fr.recording = rec
        rec.start()
    try:
        return fr.run(), scenario, cfg
    finally:
        if rec is not None:
            rec.close()


def summary_of(task: Task, deadline: float | None) -> tuple[dict[str, object], dict[str, object]]:
    """The run's summary, and the columns the campaign adds from its configuration."""
    log, scenario, cfg = simulate(task, deadline)
    return summarise(log), {"time_limit_s": scenario.spec.time_limit_s,
                            "lateral_margin_m": cfg.nav.cspace.lateral_margin_m}


RunFn = Callable[[Task, float | None], tuple[dict[str, object], dict[str, object]]]


def _watchdog(what: str, cap_s: float) -> None:
    print(f"augv campaign: {what} is past its hard cap of {cap_s:g} s (stuck inside one frame "
          "step?): ending this worker", file=sys.stderr, flush=True)
    os._exit(WATCHDOG_EXIT)


def warm(task: Task) -> None:
    """Once a worker process, before its first run's clock starts: every kernel a run can need
    compiled, or loaded from Numba's cache (the frame's warm-up, then a short run of the
    task's world for the world's own kernels). A cold cache's compiling is the worker's, not
    the run's: inside the run it took over the 132 s cap of a 12 s world on a loaded two-core
    machine. Whatever goes wrong here is left to the run itself to report."""
    global _warmed
    if _warmed:
        return
    from augv.core.frame import warm_up
    from augv.world.fast import FastRun

    dog = threading.Timer(WARM_CAP_S, _watchdog, args=("the warm-up", WARM_CAP_S))
    dog.daemon = True
    dog.start()
    try:
        _quiet()
        scenario, cfg, devices = prepare(dataclasses.replace(task,
                                                             time_limit_s=WARM_TIME_LIMIT_S))
        fr = FastRun(scenario, cfg.nav, devices, task.seed)
        warm_up(fr.cfg, fr.route)
        fr.run()
        _warmed = True
    except Exception:
        pass  # the run that follows meets it again and says so in its row
    finally:
        dog.cancel()


def execute(task: Task, run: RunFn = summary_of) -> dict[str, object]:
    """Run ``task``: its summary or its error, the wall time and the worker process's CPU time
    over it, the worker, the version. The worker's warm-up (:func:`warm`) comes first, outside
    the run's cap and its figures."""
    warm(task)
    t0, c0 = time.perf_counter(), time.process_time()
    dog = None
    if math.isfinite(task.hard_cap_s):
        dog = threading.Timer(task.hard_cap_s, _watchdog, args=(task.run, task.hard_cap_s))
        dog.daemon = True
        dog.start()
    summary: dict[str, object] | None = None
    extra: dict[str, object] = {}
    error = None
    try:
        summary, extra = run(task, t0 + task.timeout_s)
    except RunTimeout as exc:
        error = f"timeout: {exc}"
    except AugvError as exc:
        error = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a bug in the loop: the row keeps where it was
        frames = traceback.format_exception(exc, limit=-4)
        error = f"{type(exc).__name__}: {exc}\n{''.join(frames)}"
    finally:
        if dog is not None:
            dog.cancel()
    version, commit = project_version()
    return {"summary": summary, "error": error, "wall_s": round(time.perf_counter() - t0, 3),
            "cpu_s": round(time.process_time() - c0, 3), "worker": worker_name(),
            "augv_version": version, "git_commit": commit, **extra}


def record(task: Task) -> dict[str, object]:
    """Run ``task`` again with the recorder: the summary and the run directory's files as
    bytes (``summary.json``, ``run.mcap``, the pictures when matplotlib is there), or the
    error."""
    files: dict[str, bytes] = {}
    try:
        with tempfile.TemporaryDirectory(prefix="augv-run-") as tmp:
            folder = Path(tmp)
            log, scenario, cfg = simulate(task, None, folder / "run.mcap")
            summary = summarise(log)
            (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
            note = None
            try:
                from augv.app.sim.pictures import draw_run

                draw_run(scenario, log, folder, cfg.nav.vehicle.crossable_trench_width_m,
                         cfg.nav.cspace.lateral_margin_m)
            except AugvError as exc:  # no matplotlib on this worker
                note = str(exc)
            files = {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}
    except Exception as exc:
        return {"summary": None, "files": files, "error": f"{type(exc).__name__}: {exc}"}
    return {"summary": summary, "files": files, "error": None, "note": note}
