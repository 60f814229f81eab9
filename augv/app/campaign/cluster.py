"""Where a campaign's runs go: a Dask cluster.

By default a :class:`distributed.LocalCluster` of worker processes on this machine, one thread
each (the fast loop holds the interpreter: threads would only take turns), sharing one Numba
cache (``NUMBA_CACHE_DIR``: a kernel compiled by one worker is loaded by the others), with no
dashboard and nothing for the user to start. With a scheduler's address the campaign runs on
that cluster (``dask scheduler``, ``dask worker``; ``docs/campaigns.md``).

Either way the scheduler is set so that a task whose worker died twice while running it is given
up on (``allowed_failures = 1``: a killed run is reported as ``KilledWorker``, not retried three
times; a task that merely shared the dead worker runs again elsewhere), and a worker is given
no more tasks than it has threads (``worker-saturation = 1``, for the scheduler's queue).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from augv.core.errors import AugvError, InputError

ALLOWED_FAILURES = 1
CONNECT_TIMEOUT_S = 20.0


def numba_cache_dir() -> str:
    """The Numba cache the workers share: ``NUMBA_CACHE_DIR`` as set, else the user's cache."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return given
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return str(base / "augv" / "numba")


def _tune_scheduler(dask_scheduler: Any, allowed_failures: int) -> None:
    dask_scheduler.allowed_failures = allowed_failures
    dask_scheduler.WORKER_SATURATION = 1.0


def _worker_facts(paths: list[str]) -> dict[str, object]:
    """Run on each worker before the campaign: what it is and which files it cannot see."""
    from augv.app.campaign.runner import project_version

    version, commit = project_version()
    return {"augv_version": version, "git_commit": commit,
            "missing": [p for p in paths if not os.path.exists(p)],
            "numba_cache_dir": os.environ.get("NUMBA_CACHE_DIR")}


@contextlib.contextmanager
def connect(workers: int, scheduler: str | None) -> Iterator[Any]:
    """A ``distributed.Client`` on a new local cluster of ``workers`` processes, or on the
    cluster at ``scheduler``; the client and the local cluster are closed on the way out,
    however it is left (Ctrl-C included), and no worker process outlives it."""
    import dask
    from distributed import Client, LocalCluster

    cluster = None
    try:
        if scheduler is None:
            cache = numba_cache_dir()
            os.environ["NUMBA_CACHE_DIR"] = cache  # the spawned workers inherit it
            with dask.config.set({"distributed.scheduler.worker-saturation": 1.0,
                                  "distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None,
                                       # the scheduler's HTTP server (health, metrics) is
                                       # always started: on loopback, on a free port
                                       scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                       silence_logs=logging.ERROR,
                                       env={"NUMBA_CACHE_DIR": cache},
                                       preload=["augv.app.campaign.worker_setup"])
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as exc:
                raise AugvError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        try:
            client.run_on_scheduler(_tune_scheduler, allowed_failures=ALLOWED_FAILURES)
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def preflight(client: Any, paths: list[str], version: tuple[str, str | None]) -> list[str]:
    """Check every worker sees the campaign's files; raise naming the first that does not.
    Returns notes: workers whose augv differs from this process's."""
    facts = client.run(_worker_facts, paths)
    if not facts:
        raise AugvError("the cluster has no workers")
    notes = []
    for worker, f in sorted(facts.items()):
        if f["missing"]:
            raise InputError(
                f"worker {worker} cannot see {f['missing'][0]} ({len(f['missing'])} of the "
                "campaign's files missing): every worker needs the scenario and configuration "
                "files at the same paths (a shared file system)")
        if (f["augv_version"], f["git_commit"]) != version:
            notes.append(f"worker {worker} runs augv {f['augv_version']} at {f['git_commit']}, "
                         f"this process {version[0]} at {version[1]}")
    return notes
